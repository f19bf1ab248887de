"""``rgs replay FILE.mcap``: a recording's raw RGS samples back on the bus, with their timing.

Samples go out in the order and at the spacing the recorder received them (``rate`` scales the
pacing), on the publishers of the topics they came from, so a service cannot tell a replay from
the robot. Every absolute stamp (``stamp_ns``, ``window_start_ns``, ... any ``*_ns`` field) is
shifted by one constant offset — the replay's start minus the recording's — so the stamps keep
their spacing and read as now to a receiver that checks them against its clock. The recorded
camera calibration is served on sensor/info while the replay runs. A recording of one robot can
be replayed onto another (``--robot``): keys are mapped by their path below ``rgs/<robot>/``.

``--frames sampled`` replays only the colour and depth frames perception's models ran on in the
recorded session (its scenes' ``sampled_frames``), and the frame that opens the replay's first
window: perception samples whatever frame is newest when it is free, so given every frame it
samples other frames than it did, and a person who enters may be found in other windows;
given only the recorded ones it analyses the same frames (``rgs eval replay`` does this).
Where the recording lacks a sampled frame's depth frame (a recorder under load may miss one that
perception got), the first recorded depth frame after it (within ``STAND_IN_STEPS``) is sent in
its place.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Collection, Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from common.codec import decode, from_plain
from common.errors import ConfigError, DecodeError
from common.keys import TOPICS
from common.messages import CameraInfo, Message, SceneObservation, to_plain
from services.recorder import mcap_file
from services.recorder.channels import TOPIC_OF_PATH

log = logging.getLogger(__name__)
SENSOR = ("color", "depth", "audio")
FRAMES = ("all", "sampled")  # --frames: every recorded frame, or those perception sampled
STAND_IN_STEPS = 2  # a sampled frame's missing depth frame is stood in for by one this many frames away at most
REPLAYABLE = ("color", "depth", "audio", "scene", "target", "shift", "joint_state", "estop")


def topic_of_key(key: str) -> str | None:
    """The RGS topic name of a recorded key of any robot (``rgs/<robot>/sensor/color`` -> ``color``)."""
    parts = key.split("/", 2)
    return TOPIC_OF_PATH.get(parts[2]) if len(parts) == 3 and parts[0] == "rgs" else None


def parse_topics(text: str | Iterable[str] | None) -> tuple[str, ...]:
    """Topic names from ``color,depth`` (``sensor`` stands for colour, depth and audio)."""
    if text is None:
        return SENSOR
    items = [t.strip() for t in (text.split(",") if isinstance(text, str) else text) if t.strip()]
    names: list[str] = []
    for item in items:
        for name in SENSOR if item == "sensor" else (item,):
            if name not in REPLAYABLE:
                raise ConfigError(f"cannot replay topic {name!r}; replayable: sensor, {', '.join(REPLAYABLE)}")
            if name not in names:
                names.append(name)
    if not names:
        raise ConfigError("no topic to replay")
    return tuple(names)


def shift_stamps(data: Any, offset_ns: int) -> Any:
    """``data`` (a plain message) with every positive integer ``*_ns`` field moved by ``offset_ns``."""
    if isinstance(data, dict):
        return {
            k: (v + offset_ns if k.endswith("_ns") and isinstance(v, int) and v > 0 else shift_stamps(v, offset_ns))
            for k, v in data.items()
        }
    if isinstance(data, list):
        return [shift_stamps(v, offset_ns) for v in data]
    return data


def restamp(message: Message, offset_ns: int) -> Message:
    """A copy of ``message`` with its stamps shifted (see ``shift_stamps``)."""
    return from_plain(shift_stamps(to_plain(message), offset_ns))


def recorded_info(path: str | Path) -> CameraInfo | None:
    """The first camera calibration of a recording, if it has one."""
    keys = {c["topic"] for c in mcap_file.channels(path) if topic_of_key(c["topic"]) == "info"}
    for sample in mcap_file.raw_samples(path, keys):
        try:
            return decode(sample.payload, CameraInfo, sample.key)
        except DecodeError as exc:
            log.warning("recorded calibration unreadable: %s", exc)
    return None


def sampled_frames(scenes: Iterable[SceneObservation]) -> set[int] | None:
    """The colour frames perception sampled in recorded ``scenes`` (their ``sampled_frames``);
    None when none names them (a recording made before scenes carried them)."""
    scenes = list(scenes)
    if not any(scene.sampled_frames for scene in scenes):
        return None
    return {index for scene in scenes for index in scene.sampled_frames}


@dataclass
class ReplayResult:
    published: dict[str, int] = field(default_factory=dict)
    skipped: int = 0
    before_start: int = 0
    not_sampled: int = 0  # colour and depth frames left out by ``frames`` (perception did not sample them)
    seconds: float = 0.0
    recorded_seconds: float = 0.0
    offset_ns: int = 0

    def summary(self) -> dict[str, Any]:
        return {
            "published": sum(self.published.values()),
            "per_topic": dict(sorted(self.published.items())),
            "skipped": self.skipped,
            "before_start": self.before_start,
            "not_sampled": self.not_sampled,
            "seconds": round(self.seconds, 3),
            "recorded_seconds": round(self.recorded_seconds, 3),
            "offset_ns": self.offset_ns,
        }


class Replayer:
    """Replays ``topics`` of ``path`` on an open Node (``run`` blocks until done or ``stop``);
    ``frames``: only the colour and depth frames of these indices (and the first window's
    opening frame; see the module doc), None: every frame."""

    def __init__(
        self,
        node: Any,
        path: str | Path,
        topics: Iterable[str] = SENSOR,
        rate: float = 1.0,
        frames: Collection[int] | None = None,
    ):
        if rate <= 0:
            raise ConfigError(f"--rate must be positive, got {rate}")
        self.node, self.path, self.rate = node, Path(path), rate
        self.topics = tuple(topics)
        self.frames = None if frames is None else set(frames)
        channels = mcap_file.channels(self.path)  # ConfigError for a missing or broken file
        self.keys = {c["topic"] for c in channels if topic_of_key(c["topic"]) in self.topics}
        if not self.keys:
            have = sorted({t for c in channels if (t := topic_of_key(c["topic"]))})
            raise ConfigError(
                f"{self.path} holds none of {', '.join(self.topics)} (it has: {', '.join(have) or 'none'})"
            )
        self.info = recorded_info(self.path)
        self._info_now: CameraInfo | None = None
        self._pubs: dict[str, Any] = {}
        if self.info is not None:
            node.queryable("info", lambda _query: self._info_now or self.info)

    def _publisher(self, topic: str, message: Message) -> Any:
        pub = self._pubs.get(topic)
        if pub is None:
            pub = self._pubs[topic] = self.node.publisher(topic, type(message))
        return pub

    def wait_for_subscribers(self, topics: Iterable[str], timeout_s: float) -> bool:
        """Until each of ``topics`` has a subscriber (declares their publishers now)."""
        from common.messages import BY_KIND

        kinds = {"color": "ColorFrame", "depth": "DepthFrame", "audio": "AudioChunk", "scene": "SceneObservation"}
        ok = True
        for topic in topics:
            if topic not in self._pubs and topic in kinds:
                self._pubs[topic] = self.node.publisher(topic, BY_KIND[kinds[topic]])
            if topic in self._pubs:
                ok &= self._pubs[topic].wait_for_subscribers(timeout_s)
        return ok

    def run(
        self, stop: threading.Event | None = None, lead_s: float = 0.2, from_stamp_ns: int | None = None
    ) -> ReplayResult:
        """Replay until the end or ``stop``; ``from_stamp_ns``: leave out the samples stamped before
        it (recorded stamps), so that the replay starts where a recorded window did."""
        result = ReplayResult()
        frames: set[int] | None = None
        depth_for: set[int] = set()  # sampled frames whose depth (or a stand-in) has gone out
        if self.frames is not None:
            opening = first_color_frame(self.path, from_stamp_ns)
            frames = self.frames | ({opening.index} if opening is not None else set())
        start_mono = time.monotonic() + lead_s
        start_ns = time.time_ns() + int(lead_s * 1e9)
        first: int | None = None
        last = 0
        for sample in mcap_file.raw_samples(self.path, self.keys):
            if stop is not None and stop.is_set():
                break
            try:
                message = decode(sample.payload, None, sample.key)
            except DecodeError as exc:
                result.skipped += 1
                log.warning("not replayed: %s", exc)
                continue
            topic = topic_of_key(sample.key)
            if topic is None or topic not in TOPICS:
                result.skipped += 1
                continue
            if from_stamp_ns is not None and 0 < getattr(message, "stamp_ns", from_stamp_ns) < from_stamp_ns:
                result.before_start += 1
                continue
            if frames is not None and not _wanted(topic, message, frames, depth_for):
                result.not_sampled += 1
                continue
            if first is None:
                first = sample.log_time_ns
                result.offset_ns = start_ns - first
                if self.info is not None:
                    self._info_now = restamp(self.info, result.offset_ns)  # type: ignore[assignment]
            last = sample.log_time_ns
            due = start_mono + (sample.log_time_ns - first) / 1e9 / self.rate
            wait = due - time.monotonic()
            if wait > 0 and (stop.wait(wait) if stop is not None else time.sleep(wait)):
                break
            self._publisher(topic, message).put(restamp(message, result.offset_ns))
            result.published[topic] = result.published.get(topic, 0) + 1
        result.seconds = max(0.0, time.monotonic() - start_mono)
        if frames is not None:
            log.info("replayed the sampled frames only: %d colour and depth frames left out", result.not_sampled)
        result.recorded_seconds = 0.0 if first is None else (last - first) / 1e9
        return result


def _wanted(topic: str, message: Any, frames: set[int], depth_for: set[int]) -> bool:
    """Whether a sampled-frame replay sends this sample: every non-frame sample; a colour frame
    perception sampled; a depth frame of one, or, for a sampled frame whose own depth frame the
    recording lacks, the first recorded depth frame after it within ``STAND_IN_STEPS`` (live,
    perception took the depth nearest in time). ``depth_for`` records the frames served."""
    if topic == "color":
        return message.index in frames
    if topic != "depth":
        return True
    served = {message.index - k for k in range(STAND_IN_STEPS + 1)} & (frames - depth_for)
    depth_for |= served
    return bool(served)


def first_color_frame(path: str | Path, from_stamp_ns: int | None = None) -> Message | None:
    """The first colour frame of a recording (stamped at or after ``from_stamp_ns`` when given)."""
    keys = {c["topic"] for c in mcap_file.channels(path) if topic_of_key(c["topic"]) == "color"}
    for sample in mcap_file.raw_samples(path, keys):
        try:
            frame = decode(sample.payload, None, sample.key)
        except DecodeError:
            continue
        if from_stamp_ns is None or frame.stamp_ns >= from_stamp_ns:
            return frame
    return None
