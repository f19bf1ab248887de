"""The perception service (``rgs run perception``): sensor/* in, one perception/scene per cycle out.

Perception samples, it never queues: the Zenoh callbacks only drop what arrives into a
``SamplingInbox`` — one latest-value slot each for colour and depth (a frame that arrives
before the worker took the one in its slot replaces it and is counted as skipped), every audio
chunk in order (speech needs each one; bounded, the oldest dropped and counted), one slot for
CameraInfo. One worker thread owns the models and the CycleBuilder, so no model is ever called
from two threads; whenever it is free it takes everything pending — CameraInfo, the audio in
order, the newest depth, then the newest colour frame — so the people models run (at most at
``sample_hz``) on the newest frame and a window closes on sensor time, never behind a backlog.
The worker converts its monotonic clock to sensor time from the stamps of arriving frames
(their least delayed arrivals of the last ``SensorClock.keep_s``), and closes a window on time
even when frames stop. No single message moves that clock (``stamps.StampGuard``): a colour
frame, depth frame or audio chunk stamped more than 2 s ahead of sensor time, or far behind it
(the stale backlog a stall leaves), is dropped, counted (``rejected_<stream>_<why>`` in the next
scene's ``timings_ms``) and logged once per stream and reason every few seconds; when every
colour frame has been off for a few seconds the clock restarts on them. Each scene's ``timings_ms`` gets ``window_to_scene`` (window end to publication,
in sensor time) and the inputs skipped or dropped since the previous scene (``skipped_color``,
``skipped_depth``, ``dropped_audio``). sensor/info (CameraInfo) is fetched with retries on its
own thread; until it answers, the robot model's camera is used.

With ``every_frame`` (a replay of the frames a recorded perception sampled: each is to be
analysed) the inbox queues colour and depth frames instead (bounded), the worker hands them
over in stamp order, windows close on the frames' own stamps (sensor time only once nothing
is pending) and no image side is prepared early.
"""

from __future__ import annotations

import argparse
import logging
import threading
import time
from collections import deque
from dataclasses import dataclass, field
from typing import Any

from common.bus import Node, open_node
from common.messages import AudioChunk, CameraInfo, ColorFrame, DepthFrame, PeopleTracks, SceneObservation
from services.perception.settings import Settings
from services.perception.stamps import StampGuard
from services.perception.tracks import TrackPublisher

log = logging.getLogger(__name__)
SERVICE = "perception"
STREAMS = ("color", "depth", "audio", "info")
Arrival = tuple[Any, int]  # (message, local monotonic ns at arrival)
EVERY_FRAME_KEEP = 300  # colour and depth frames queued each with every_frame (20 s at 15 fps)


@dataclass
class Pending:
    """What the worker takes from the inbox at once, in the order it hands it to the builder."""

    info: Arrival | None = None
    audio: list[Arrival] = field(default_factory=list)
    depth: list[Arrival] = field(default_factory=list)
    color: list[Arrival] = field(default_factory=list)

    def items(self) -> list[Arrival]:
        # frames in stamp order, a depth frame before the colour frame of its stamp
        frames = sorted(
            [(a[0].stamp_ns, 0, i, a) for i, a in enumerate(self.depth)]
            + [(a[0].stamp_ns, 1, i, a) for i, a in enumerate(self.color)]
        )
        return ([self.info] if self.info is not None else []) + self.audio + [f[-1] for f in frames]

    def __len__(self) -> int:
        return len(self.items())


class SamplingInbox:
    """Bounded hand-over from the bus threads to the worker (see the module doc).

    ``received`` counts what arrived per stream, ``skipped`` what was replaced or dropped
    before the worker took it; memory stays bounded however fast frames come.
    """

    def __init__(self, audio_keep: int = 750, frames_keep: int = 1):
        self.audio_keep = audio_keep  # 30 s of 40 ms chunks
        self.frames_keep = frames_keep  # colour and depth frames held each (1: the newest only)
        self._cond = threading.Condition()
        self._slots: dict[str, Arrival | None] = {"info": None}
        self._frames: dict[str, deque[Arrival]] = {"color": deque(), "depth": deque()}
        self._audio: deque[Arrival] = deque()
        self.received = dict.fromkeys(STREAMS, 0)
        self.skipped = dict.fromkeys(STREAMS, 0)
        self._color_seen: deque[tuple[int, int]] = deque(maxlen=600)  # (stamp, arrival) of every colour frame

    def color_seen(self) -> list[tuple[int, int]]:
        """(stamp, arrival) of the colour frames that arrived since the last call, taken or not."""
        with self._cond:
            out = list(self._color_seen)
            self._color_seen.clear()
            return out

    @staticmethod
    def stream_of(message: Any) -> str | None:
        for kind, name in ((ColorFrame, "color"), (DepthFrame, "depth"), (AudioChunk, "audio"), (CameraInfo, "info")):
            if isinstance(message, kind):
                return name
        return None

    def put(self, message: Any, arrived_ns: int | None = None) -> bool:
        """Hand over one input; True when it replaced or pushed out one the worker never took."""
        stream = self.stream_of(message)
        if stream is None:
            raise TypeError(f"perception takes no {type(message).__name__}")
        arrival = (message, time.monotonic_ns() if arrived_ns is None else arrived_ns)
        with self._cond:
            self.received[stream] += 1
            if stream == "info":
                lost = self._slots["info"] is not None
                self._slots["info"] = arrival
            else:
                held, keep = (
                    (self._audio, self.audio_keep) if stream == "audio" else (self._frames[stream], self.frames_keep)
                )
                lost = len(held) >= keep
                if lost:
                    held.popleft()
                held.append(arrival)
                if stream == "color":
                    self._color_seen.append((message.stamp_ns, arrival[1]))
            if lost:
                self.skipped[stream] += 1
            self._cond.notify()
        return lost

    def _held(self) -> int:
        """Inputs waiting (the caller holds the lock)."""
        frames = len(self._frames["color"]) + len(self._frames["depth"])
        return len(self._audio) + frames + (self._slots["info"] is not None)

    def take(self, timeout_s: float | None = None) -> Pending:
        """Everything pending (waiting up to ``timeout_s`` for something to come), the inbox emptied."""
        with self._cond:
            if not self._held() and timeout_s != 0:
                self._cond.wait_for(self._held, timeout_s)
            color, depth = self._frames["color"], self._frames["depth"]
            pending = Pending(self._slots["info"], list(self._audio), list(depth), list(color))
            for held in (self._audio, color, depth):
                held.clear()
            self._slots["info"] = None
            return pending

    def __len__(self) -> int:
        with self._cond:
            return self._held()

    def counts(self) -> dict[str, dict[str, int]]:
        with self._cond:
            return {"received": dict(self.received), "skipped": dict(self.skipped)}


class SensorClock:
    """Sensor time from the local monotonic clock: the offset (stamp minus arrival) of the least
    delayed frame among those of the last ``keep_s`` (a frame delivered late never pulls it back,
    nor does a backlog delivered after a stall of less than ``keep_s``).

    A camera that runs late steadily is followed: when every colour frame seen (``saw``) for
    ``steady_s`` came at least ``follow_s`` later than the clock's offset says, arriving without a
    pause longer than ``max_gap_s`` between them, the clock takes the least delayed of them as
    its offset (``follow``). A backlog after a stall arrives in a burst after a pause, so it is
    never steady and the clock keeps its offset."""

    def __init__(self, keep_s: float = 10.0, steady_s: float = 1.0, follow_s: float = 0.5, max_gap_s: float = 1.0):
        self.keep_ns = int(keep_s * 1e9)
        self.steady_ns, self.follow_ns, self.max_gap_ns = int(steady_s * 1e9), int(follow_s * 1e9), int(max_gap_s * 1e9)
        self._offsets: deque[tuple[int, int]] = deque()  # (arrival, offset)
        self._seen: deque[tuple[int, int]] = deque()  # (arrival, offset) of every colour frame lately
        self.followed = 0  # times the clock followed a steadily later camera

    def observe(self, stamp_ns: int, arrived_ns: int) -> None:
        self._offsets.append((arrived_ns, stamp_ns - arrived_ns))
        while self._offsets and self._offsets[0][0] < arrived_ns - self.keep_ns:
            self._offsets.popleft()

    def saw(self, stamp_ns: int, arrived_ns: int) -> None:
        """A colour frame arrived (taken or not): the record ``steady_offset_ns`` reads."""
        self._seen.append((arrived_ns, stamp_ns - arrived_ns))
        while len(self._seen) > 1 and self._seen[1][0] < arrived_ns - self.steady_ns:
            self._seen.popleft()  # the one just before the span stays: the pause before it counts

    def steady_offset_ns(self, within_ns: int | None = None) -> int | None:
        """The least delayed offset of the colour frames of the last ``steady_s`` when they came
        steadily (no pause over ``max_gap_s``, the span covered) and all of them later than the
        clock's offset by ``follow_s`` or more, and (``within_ns``) less than that much later;
        None otherwise."""
        offset = self.offset_ns
        if offset is None or len(self._seen) < 2:
            return None
        arrivals = [a for a, _ in self._seen]
        if arrivals[-1] - arrivals[0] < self.steady_ns:
            return None  # not seen for long enough
        if any(b - a > self.max_gap_ns for a, b in zip(arrivals, arrivals[1:], strict=False)):
            return None  # a pause: what came after it may be a backlog
        steady = max(o for _, o in self._seen)
        if within_ns is not None and steady < offset - within_ns:
            return None  # a jump, not a drift: the stamp guard decides
        return steady if steady <= offset - self.follow_ns else None

    def follow(self, offset_ns: int) -> None:
        """Take ``offset_ns`` (a steady offset) as the clock's: the earlier, less delayed offsets are forgotten."""
        self._offsets = deque((a, min(o, offset_ns)) for a, o in self._seen)
        self.followed += 1

    @property
    def offset_ns(self) -> int | None:
        return max(o for _, o in self._offsets) if self._offsets else None

    def now_ns(self) -> int | None:
        return self.at(time.monotonic_ns())

    def at(self, local_ns: int) -> int | None:
        """Sensor time at local monotonic ``local_ns`` (None until a frame came)."""
        offset = self.offset_ns
        return None if offset is None else local_ns + offset

    def reset(self) -> None:
        self._offsets.clear()
        self._seen.clear()


class PerceptionService:
    """Wires a CycleBuilder to the bus (see module doc)."""

    def __init__(self, node: Node, builder: Any, settings: Any, audio_keep: int = 750):
        self.node = node
        self.builder = builder
        self.settings = settings
        self.inbox = SamplingInbox(audio_keep, frames_keep=EVERY_FRAME_KEEP if settings.every_frame else 1)
        self.clock = SensorClock()
        self.stamps = StampGuard(behind_s=max(3.0, 2 * settings.cycle_s))
        self._rejected_reported: dict[str, int] = {}
        self.publisher = node.publisher("scene", SceneObservation)
        self.tracks = TrackPublisher(builder, settings.depth_match_s)  # perception/tracks per sampled frame
        self.track_publisher = node.publisher("tracks", PeopleTracks)
        self._threads: list[threading.Thread] = []
        self._reported = dict.fromkeys(STREAMS, 0)  # skipped counts up to the last scene
        self.published = 0
        self.handled = 0  # inputs dealt with: processed by the worker, or skipped in the inbox
        self._progress = threading.Condition()

    # ------------------------------------------------------------------ bus side (Zenoh threads)
    def start(self) -> None:
        for topic, kind in (("color", ColorFrame), ("depth", DepthFrame), ("audio", AudioChunk)):
            self.node.subscribe(topic, kind, self._arrived)
        for target, name in ((self._fetch_info, "perception-info"), (self._work, "perception-cycle")):
            thread = threading.Thread(target=target, name=name, daemon=True)
            thread.start()
            self._threads.append(thread)

    def _arrived(self, message: Any, key: str) -> None:
        if self.inbox.put(message):
            stream = self.inbox.stream_of(message)
            if stream == "audio" and self.inbox.skipped["audio"] % 50 == 1:
                log.warning("perception is behind: dropped %d audio chunks so far", self.inbox.skipped["audio"])
            self._count(1)

    def _fetch_info(self) -> None:
        tries = 0
        while not self.node.stopped:
            info = self.node.get("info", CameraInfo, timeout_s=self.settings.info_timeout_s)
            if info is not None:
                self.inbox.put(info)
                return
            tries += 1
            level = logging.INFO if tries % 30 == 1 else logging.DEBUG
            log.log(
                level, "sensor/info did not answer (%d tries); retrying every %.1f s", tries, self.settings.info_retry_s
            )
            self.node.wait_until_stopped(self.settings.info_retry_s)

    # ------------------------------------------------------------------ worker side
    def _work(self) -> None:
        while not self.node.stopped:
            pending = self.inbox.take(timeout_s=self._wait_s())
            for message, arrived_ns in pending.items():
                try:
                    self._handle(message, arrived_ns)
                except Exception:  # the cycle goes on whatever one input does
                    log.exception("perception failed on %s; input dropped", type(message).__name__)
            try:
                now = self.clock.now_ns()
                if now is not None and not (self.settings.every_frame and len(self.inbox)):
                    self._publish(self.builder.tick(now))
            except Exception:
                log.exception("perception failed on a tick")
            self._count(len(pending))

    def _count(self, n: int) -> None:
        if n:
            with self._progress:
                self.handled += n
                self._progress.notify_all()

    def wait_handled(self, count: int, timeout_s: float = 5.0) -> bool:
        """Block until ``count`` inputs in all have been dealt with (processed or skipped; event-driven)."""
        with self._progress:
            return self._progress.wait_for(lambda: self.handled >= count, timeout_s)

    def _wait_s(self) -> float:
        deadline, now = self.builder.deadline_ns(), self.clock.now_ns()
        if deadline is None or now is None:
            return 0.1
        return min(0.1, max(0.0, (deadline - now) / 1e9))

    def _handle(self, message: Any, arrived_ns: int) -> None:
        stream = self.inbox.stream_of(message)
        if stream == "color":
            self._follow()
        if stream in ("color", "depth", "audio"):
            verdict = self.stamps.check(stream, message.stamp_ns, self.clock.at(arrived_ns), arrived_ns)
            if verdict == "reanchor":
                self.clock.reset()
                self.node.health.note("clock_reanchored")
                self._publish(self.builder.reanchor())
            elif verdict is not None:
                self.node.health.note(f"rejected_{stream}_{verdict}")
                return
        if isinstance(message, ColorFrame):
            self.clock.observe(message.stamp_ns, arrived_ns)
            self._publish(self.builder.advance(message.stamp_ns))  # before the frame is analysed
            now = None if self.settings.every_frame else self.clock.now_ns()  # None: nothing prepared early
            self._publish(self.builder.add_color(message, now_ns=now))
            self._publish_tracks()
        elif isinstance(message, DepthFrame):
            self._publish(self.builder.add_depth(message))
        elif isinstance(message, AudioChunk):
            self.builder.add_audio(message)
        elif isinstance(message, CameraInfo):
            self.builder.set_camera(message)

    def _publish_tracks(self) -> None:
        """The people of the frame just sampled, if it was (``tracks.TrackPublisher``)."""
        try:
            tracks = self.tracks.message()
        except Exception:  # the tracks are a side output: the cycle goes on without them
            log.exception("perception could not build the tracks of a frame")
            return
        if tracks is not None:
            self.track_publisher.put(tracks)

    def _follow(self) -> None:
        """A camera running late steadily moves sensor time with it (``SensorClock``): every colour
        frame that arrived counts, also those replaced in the inbox while the worker was busy; only
        a drift counts, never frames already far behind (those are the stamp guard's)."""
        for stamp_ns, arrived_ns in self.inbox.color_seen():
            self.clock.saw(stamp_ns, arrived_ns)
        steady, offset = self.clock.steady_offset_ns(within_ns=self.stamps.behind_ns), self.clock.offset_ns
        if steady is not None and offset is not None:
            self.clock.follow(steady)
            self.node.health.note("clock_followed_camera")
            log.info(
                "colour frames have come %.2f s later than before for %.1f s, steadily: sensor time follows them",
                (offset - steady) / 1e9,
                self.clock.steady_ns / 1e9,
            )

    def _publish(self, scenes: list[SceneObservation]) -> None:
        for scene in scenes:
            skipped = self.inbox.counts()["skipped"]
            for stream, name in (("color", "skipped_color"), ("depth", "skipped_depth"), ("audio", "dropped_audio")):
                scene.timings_ms[name] = float(skipped[stream] - self._reported[stream])
            self._reported = skipped
            rejected = dict(self.stamps.rejected)
            for name, n in rejected.items():
                scene.timings_ms[f"rejected_{name}"] = float(n - self._rejected_reported.get(name, 0))
            self._rejected_reported = rejected
            now = self.clock.now_ns()
            if now is not None:
                scene.timings_ms["window_to_scene"] = round((now - scene.window_end_ns) / 1e6, 3)
            self.publisher.put(scene)
            self.published += 1

    def join(self, timeout_s: float = 5.0) -> None:
        for thread in self._threads:
            thread.join(timeout_s)


# --------------------------------------------------------------------------- rgs run perception


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from common.cli import add_settings_arguments
    from services.perception.models import pipeline

    def role(registry: dict) -> list[str]:
        return sorted(set(registry) | {"none"})

    choices = {
        "models.faces": sorted(pipeline.FACE_DETECTORS),
        "models.landmarks": role(pipeline.LANDMARK_MODELS),
        "models.pose": role(pipeline.POSE_MODELS),
        "models.hands": role(pipeline.HAND_MODELS),
        "models.masks": role(pipeline.SEGMENTERS),
        "models.objects": role(pipeline.OBJECT_DETECTORS),
    }
    add_settings_arguments(parser, Settings, title="perception", choices=choices)


def serve(node: Node, settings: Settings, *, builder: Any = None) -> PerceptionService:
    """Wire a CycleBuilder (``builder``, or one made from ``settings``) to an open Node and start
    the worker; returns the PerceptionService (``join`` it, then close the builder, once the node stops)."""
    if builder is None:
        from services.perception.cycle import CycleBuilder

        builder = CycleBuilder(settings)
    service = PerceptionService(node, builder, settings)
    # a scene is owed every cycle while colour frames come: two cycles and a grace without one is a stall
    node.health.expect_output("scene", within_s=scene_due_s(settings), inputs=("color",))
    service.start()
    return service


def scene_due_s(settings: Settings) -> float:
    """Longest time without a scene while colour frames come before perception counts as stalled:
    two cycles, and a grace for the window's close and a busy cycle (a cycle, at least 1 s)."""
    return 2 * settings.cycle_s + max(1.0, settings.cycle_s)


def main(args: argparse.Namespace) -> int:
    from common.cli import bus_config, settings_from_args
    from services.perception.cycle import CycleBuilder

    settings = settings_from_args(Settings, SERVICE, args)
    builder = CycleBuilder(settings)
    log.info("loading perception models")
    builder.pipeline.warm_up()
    builder.speech.warm_up()
    with open_node(bus_config(args), SERVICE) as node:
        service = serve(node, settings, builder=builder)
        log.info("perception running: cycle %.2f s, people models at %.1f Hz", settings.cycle_s, settings.sample_hz)
        node.wait_until_stopped()
        service.join()
    builder.close()
    return 0
