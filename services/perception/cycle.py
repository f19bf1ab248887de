"""One SceneObservation per cycle: collect a window of frames and audio, run the models on
frames sampled inside it, and build the scene at the window's end.

Perception owns the clock, in sensor time: the first colour frame opens window 0 at its
stamp; window t covers [start + t·cycle_s, start + (t+1)·cycle_s). A window ends when a
colour frame stamped at or after its end arrives, or when ``tick`` is told that sensor time
has passed its end plus ``grace_s`` (the node converts its own clock to sensor time); its
scene is built as soon as the depth frame of its final colour frame is in (the two streams
travel separately), at the latest at that deadline. Models
run on frames as they arrive (at most ``sample_hz``), so little is left when a window
closes: the final frame's masks, objects, anchors, the marked image and the description.

A window with no colour frame publishes nothing and stops the clock; the next frame starts
it again (cycle numbers continue). A frame that cannot be decoded, or depth that does not
match the colour frame, is logged and skipped; the cycle goes on.
"""

from __future__ import annotations

import logging
import time
from collections import Counter, deque
from dataclasses import dataclass, field

import numpy as np

from common.errors import RejectedInput
from common.frames import decode_color, decode_depth, depth_to_metres
from common.geometry import PinholeCamera
from common.messages import AudioChunk, CameraInfo, Candidate, ColorFrame, DepthFrame, SceneEvent, SceneObservation
from common.scene import describe
from services.perception.anchors import Anchor, anchor, box_region, face_region, upper_body_region
from services.perception.events import EventSettings, Target, find_events, lift_arms
from services.perception.marks import MarkInstance, PlacedMark, draw_marks
from services.perception.models.base import Timings
from services.perception.models.objects import colour_name
from services.perception.models.pipeline import FrameAnalysis, FramePipeline, PersonObs
from services.perception.settings import Settings as PerceptionSettings
from services.perception.speech import SpeechTracker

log = logging.getLogger(__name__)
PREPARE_PRIOR_S = 0.25  # the image side of a scene until one has been measured (about that on 2 cores)
FINAL_LEAD = 1 / 3  # a scene's image side is prepared early only in this last part of its window


# --------------------------------------------------------------------------- decoding


def depth_for_color(frame: DepthFrame, width: int, height: int) -> np.ndarray:
    """Depth in metres (NaN invalid) for a colour frame of ``width``×``height``; RejectedInput if it does not fit."""
    if not frame.aligned_to_color:
        raise RejectedInput(f"depth frame {frame.index} is not aligned to colour")
    if (frame.width, frame.height) != (width, height):
        raise RejectedInput(f"depth frame {frame.index} is {frame.width}x{frame.height}, colour is {width}x{height}")
    return depth_to_metres(decode_depth(frame), frame.depth_scale)


def intrinsics_from_info(info: CameraInfo) -> PinholeCamera:
    return PinholeCamera(
        info.width,
        info.height,
        info.fx,
        info.fy,
        info.cx,
        info.cy,
        np.asarray(info.T_base_cam, dtype=np.float64),
        info.depth_scale,
    )


def robot_camera() -> PinholeCamera:
    """The robot model's camera, used until sensor/info answers."""
    from common.robot import load_robot

    return load_robot("head").camera.pinhole()


# --------------------------------------------------------------------------- the window


@dataclass
class Sampled:
    frame: ColorFrame
    rgb: np.ndarray
    analysis: FrameAnalysis
    lifted: bool = False  # arms that may be pointing have had their depth looked up (or have none)


@dataclass
class Window:
    cycle: int
    start_ns: int
    end_ns: int
    samples: list[Sampled] = field(default_factory=list)
    last_frame: ColorFrame | None = None
    frames: int = 0
    bad_frames: int = 0
    final: Sampled | None = None  # the analysed final frame, once the window has ended
    final_ms: float = 0.0  # time to analyse the final frame when it had not been sampled
    prepared: Prepared | None = None  # the image side of its scene, once its final frame is chosen
    prepared_early: bool = False  # prepared before the window's end (live: the scene is then ready sooner)

    def contains(self, stamp_ns: int) -> bool:
        return self.start_ns <= stamp_ns < self.end_ns


@dataclass
class Prepared:
    """The image side of a window's scene, from its final frame: candidates, their events, the
    marked image (what does not need the window's end; speech does)."""

    final: Sampled
    timings: Timings
    candidates: list[Candidate]
    events: list[SceneEvent]
    image: bytes
    width: int
    height: int
    ms: float = 0.0


class CostEstimate:
    """A running estimate (exponential average) of how long a step takes, in s (``prior`` until measured)."""

    def __init__(self, prior: float, weight: float = 0.3):
        self.weight = weight
        self.s = prior
        self.measured = False

    def add(self, seconds: float) -> None:
        self.s = (1 - self.weight) * self.s + self.weight * seconds if self.measured else seconds
        self.measured = True


class MarkBook:
    """Marks that stay with their track from cycle to cycle; a new track takes the lowest free one."""

    def __init__(self) -> None:
        self.marks: dict[str, int] = {}

    def assign(self, track_ids: list[str]) -> dict[str, int]:
        previous = self.marks
        kept = {t: previous[t] for t in track_ids if t in previous}
        freed = set(previous.values()) - set(kept.values())  # not reused in the cycle they are freed
        taken = set(kept.values()) | freed
        out = dict(kept)
        n = 1
        for t in track_ids:
            if t in out:
                continue
            while n in taken:
                n += 1
            out[t] = n
            taken.add(n)
        self.marks = out
        return out


class CycleBuilder:
    """Collects frames and audio by sensor stamp and turns each closed window into a scene."""

    def __init__(
        self,
        settings: PerceptionSettings | None = None,
        camera: PinholeCamera | None = None,
        pipeline: FramePipeline | None = None,
        speech: SpeechTracker | None = None,
    ):
        self.settings = s = settings or PerceptionSettings()
        self.pipeline = pipeline or FramePipeline(s.models)
        self.speech = speech or SpeechTracker(s.speech)
        self.camera = camera
        self.camera_from_info = camera is not None
        self.window: Window | None = None  # the window taking frames
        self.closing: Window | None = None  # an ended window waiting for its final depth frame
        self.next_cycle = 0
        self.published = 0
        self.depth: deque[DepthFrame] = deque(maxlen=8)
        self.mouths: dict[str, deque[tuple[int, float]]] = {}
        self.marks = MarkBook()
        self.labels = LabelBook()
        self.last_marks: list[tuple[MarkInstance, PlacedMark]] = []
        self.events = EventSettings(
            s.look_max_deg,
            s.point_max_deg,
            s.min_event_fraction,
            s.wave_min_amplitude,
            point_min_samples=s.point_min_samples,
            point_min_hold_s=s.point_min_hold_s,
        )
        self._last_sample_ns: int | None = None
        self._last_good: Sampled | None = None
        self._stamps: deque[int] = deque(maxlen=1)  # the latest colour frame's stamp
        # live timing (see add_color): the people models on one frame (a sample period until
        # measured), the image side of a scene (PREPARE_PRIOR_S until measured)
        self.sample_cost = CostEstimate(1.0 / s.sample_hz)
        self.prepare_cost = CostEstimate(PREPARE_PRIOR_S)
        self._steps: deque[int] = deque(maxlen=8)  # stamp steps between the recent colour frames
        self._unlifted: deque[Sampled] = deque(maxlen=16)  # samples whose depth frame has not come yet

    # ------------------------------------------------------------------ inputs
    def set_camera(self, info: CameraInfo) -> None:
        self.camera = intrinsics_from_info(info)
        self.camera_from_info = True
        log.info(
            "camera %dx%d fx=%.1f fy=%.1f from %s",
            info.width,
            info.height,
            info.fx,
            info.fy,
            info.source or "sensor/info",
        )

    def advance(self, stamp_ns: int) -> list[SceneObservation]:
        """Close the windows a colour frame stamped ``stamp_ns`` is past (what ``add_color`` does
        first): call it before ``add_color`` to publish their scenes before the frame is analysed."""
        return self._advance(stamp_ns)

    def add_color(self, frame: ColorFrame, now_ns: int | None = None) -> list[SceneObservation]:
        """A colour frame: closes windows it is past, then is sampled into the current one.

        A frame is sampled when ``sample_hz`` allows, and also when the next frame (one frame
        period on, the shortest stamp step of recent frames) would fall past the window's end:
        the window's final frame is then analysed as it arrives, not when the window closes.

        ``now_ns`` (the live service: sensor time as the frame is taken) lets the window's end
        come first: when analysing this frame and then preparing the scene's image side would
        run past the window's end (at the running cost of each) and the window is in its last
        ``FINAL_LEAD`` (a third), the frame is not sampled and
        the window's last sampled frame becomes its final frame, prepared now; later frames of
        the window are only counted, and the scene is ready soon after the window's end."""
        scenes = self._advance(frame.stamp_ns)
        if self.window is None:
            self.window = Window(self.next_cycle, frame.stamp_ns, frame.stamp_ns + int(self.settings.cycle_s * 1e9))
        w = self.window
        w.frames += 1
        step_ns = self._frame_step(frame.stamp_ns)
        if w.prepared is not None:
            return scenes
        if now_ns is not None and w.samples and self._no_time_for_a_sample(w, now_ns):
            self._prepare_early(w)
            return scenes
        period_ns = 1e9 / self.settings.sample_hz
        due = self._last_sample_ns is None or frame.stamp_ns - self._last_sample_ns >= 0.9 * period_ns
        final = step_ns is not None and frame.stamp_ns + step_ns >= w.end_ns
        if due or final:
            if self._sample(frame, w) is None:
                w.bad_frames += 1
                return scenes
        w.last_frame = frame
        return scenes

    def _frame_step(self, stamp_ns: int) -> int | None:
        """The shortest stamp step between the recent colour frames (the camera's frame period
        when any two came in a row), None until there are two."""
        if self._stamps and stamp_ns > self._stamps[-1]:
            self._steps.append(stamp_ns - self._stamps[-1])
        self._stamps.append(stamp_ns)
        return min(self._steps) if self._steps else None

    def _no_time_for_a_sample(self, w: Window, now_ns: int) -> bool:
        """Whether a sample now and the scene's image side after it would end past the window's
        end, in the window's last ``FINAL_LEAD`` (a starved machine does not give up on a window
        after its first sample: the final frame stays within the last part of the window)."""
        if w.end_ns - now_ns > FINAL_LEAD * (w.end_ns - w.start_ns):
            return False
        return now_ns + int((self.sample_cost.s + self.prepare_cost.s) * 1e9) > w.end_ns

    def _prepare_early(self, w: Window) -> None:
        final = w.samples[-1]
        w.last_frame, w.final = final.frame, final
        w.prepared, w.prepared_early = self._prepare(w), True

    def add_depth(self, frame: DepthFrame) -> list[SceneObservation]:
        """A depth frame; it may complete a window that waits for its final frame's depth."""
        self.depth.append(frame)
        for sampled in list(self._unlifted):
            self._lift(sampled)
        return self._try_finish()

    def add_audio(self, chunk: AudioChunk) -> None:
        self.speech.add(chunk)

    def tick(self, sensor_now_ns: int) -> list[SceneObservation]:
        """Close windows whose end plus the grace period sensor time has passed (a window that
        has no usable frame yet waits a whole cycle more: it publishes nothing either way, and a
        stalled sensor's late frames still find it)."""
        grace = int(self.settings.grace_s * 1e9)
        scenes = []
        if self.closing is not None and sensor_now_ns >= self.closing.end_ns + grace:
            scenes += self._finish()
        if self.window is not None and sensor_now_ns >= self._deadline(self.window):
            self._end_window()
            scenes += self._finish()
        return scenes

    def _deadline(self, w: Window) -> int:
        grace = self.settings.grace_s if w.last_frame is not None else self.settings.cycle_s
        return w.end_ns + int(grace * 1e9)

    def deadline_ns(self) -> int | None:
        """Sensor time at which ``tick`` will close a window (None: no window open)."""
        ends = [self._deadline(self.window)] if self.window is not None else []
        if self.closing is not None:
            ends.append(self.closing.end_ns + int(self.settings.grace_s * 1e9))
        return min(ends) if ends else None

    # ------------------------------------------------------------------ sampling
    def _sample(self, frame: ColorFrame, window: Window) -> Sampled | None:
        try:
            rgb = decode_color(frame)
        except RejectedInput as exc:
            log.warning("skipped a colour frame: %s", exc)
            return None
        started = time.perf_counter()
        analysis = self.pipeline.people(rgb, frame.stamp_ns, frame.index)
        self.sample_cost.add(time.perf_counter() - started)
        sampled = Sampled(frame, rgb, analysis)
        window.samples.append(sampled)
        self._lift(sampled)
        self._last_sample_ns = frame.stamp_ns
        self._last_good = sampled
        for person in analysis.people:
            if person.landmarks is not None:
                series = self.mouths.setdefault(person.track_id, deque(maxlen=400))
                series.append((frame.stamp_ns, person.landmarks.mouth_openness))
        return sampled

    def _lift(self, sampled: Sampled, final: bool = False) -> None:
        """3-D shoulder and hand of the arms that may be pointing in a sample, from its own depth
        frame (same index, else within ``depth_match_s``); a sample whose depth has not come yet
        waits for it (``final``: the window is closing, the nearest depth frame in time is taken)."""
        if sampled.lifted:
            return
        people = sampled.analysis.people
        if not any(a.candidate for p in people if p.pose is not None for a in p.pose.arms):
            sampled.lifted = True
            return
        f = sampled.frame
        near = [
            d
            for d in self.depth
            if d.index == f.index or abs(d.stamp_ns - f.stamp_ns) <= self.settings.depth_match_s * 1e9
        ]
        same = [d for d in near if d.index == f.index]
        if not same and not final and not any(d.stamp_ns >= f.stamp_ns for d in near):
            if not any(x is sampled for x in self._unlifted):
                self._unlifted.append(sampled)  # its depth frame may still come
            return
        sampled.lifted = True
        self._unlifted = deque((x for x in self._unlifted if x is not sampled), maxlen=self._unlifted.maxlen)
        if not near:
            return
        best = (same or sorted(near, key=lambda d: abs(d.stamp_ns - f.stamp_ns)))[0]
        h, w = sampled.rgb.shape[:2]
        try:
            depth_m = depth_for_color(best, w, h)
        except RejectedInput:
            return  # logged when the scene is built
        hands = lambda which: self.pipeline.hands_for(sampled.rgb, sampled.analysis, which)  # noqa: E731
        plane = getattr(self.pipeline.objects, "last_plane", None)  # the table, from the last cycle
        lift_arms(sampled.analysis, depth_m, self._camera_for(w, h), hands, plane)

    def _advance(self, stamp_ns: int) -> list[SceneObservation]:
        scenes = []
        while self.window is not None and stamp_ns >= self.window.end_ns:
            scenes += self._finish()  # an older window still waiting for depth closes now
            # a frame that skips a window (the newest frame is taken; a sensor stalled) keeps the
            # clock's phase when it falls within two windows of that one's end
            self._end_window(keep_phase=stamp_ns < self.window.end_ns + int(2 * self.settings.cycle_s * 1e9))
        return scenes + self._try_finish()

    def _end_window(self, keep_phase: bool = False) -> None:
        """The current window stops taking frames; the next one opens at its end.

        Its final frame is analysed now, before any later frame reaches the models. The scene
        is built once that frame's depth is in (depth and colour travel separately), or at
        the grace deadline. A window without a usable frame stops the clock instead, or with
        ``keep_phase`` publishes nothing and the next window opens at its end with its number.
        """
        w = self.window
        self.window = None
        w.final = self._final(w) if w.last_frame is not None else None
        if w.final is None:
            log.warning(
                "cycle %d: no usable colour frame in its window (%d received); nothing published, %s",
                w.cycle,
                w.frames,
                "the next window opens at its end" if keep_phase else "clock stopped",
            )
            if keep_phase:
                self.window = Window(w.cycle, w.end_ns, w.end_ns + int(self.settings.cycle_s * 1e9))
            return
        self.closing = w
        self.next_cycle = w.cycle + 1
        self.window = Window(self.next_cycle, w.end_ns, w.end_ns + int(self.settings.cycle_s * 1e9))

    def _depth_ready(self, w: Window) -> bool:
        """Whether the depth of the final frame has arrived (a colour-only stream never waits)."""
        if not self.depth:
            return True
        f = w.final.frame
        return any(d.index == f.index or d.stamp_ns >= f.stamp_ns for d in self.depth)

    def _try_finish(self) -> list[SceneObservation]:
        if self.closing is not None and self._depth_ready(self.closing):
            return self._finish()
        return []

    def _finish(self) -> list[SceneObservation]:
        w = self.closing
        if w is None:
            return []
        self.closing = None
        started = time.perf_counter()
        scene = self._build(w)  # the image side too, unless it was prepared before the window's end
        scene.timings_ms["close"] = round((time.perf_counter() - started) * 1e3 + w.final_ms, 3)
        self.published += 1
        log.info(
            "cycle %d: %d candidates, %d events, %d/%d frames sampled, closed in %.0f ms",
            scene.cycle,
            len(scene.candidates),
            len(scene.events),
            len(w.samples),
            w.frames,
            scene.timings_ms["close"],
        )
        return [scene]

    # ------------------------------------------------------------------ building the scene
    def _final(self, w: Window) -> Sampled | None:
        """The window's last frame, analysed (or the last good sample if it does not decode)."""
        if w.prepared is not None:
            return w.prepared.final
        if w.samples and w.samples[-1].frame is w.last_frame:
            return w.samples[-1]
        started = time.perf_counter()
        sampled = self._sample(w.last_frame, w)
        w.final_ms = (time.perf_counter() - started) * 1e3
        if sampled is None:
            w.bad_frames += 1
            return w.samples[-1] if w.samples else self._last_good
        return sampled

    def _camera_for(self, width: int, height: int) -> PinholeCamera:
        if self.camera is None:
            log.warning("no CameraInfo yet: using the robot model's camera for 3-D anchors")
            self.camera = robot_camera()
        if (self.camera.width, self.camera.height) != (width, height):
            log.warning(
                "colour is %dx%d, CameraInfo %dx%d: intrinsics scaled",
                width,
                height,
                self.camera.width,
                self.camera.height,
            )
            self.camera = self.camera.scaled(width, height)
        return self.camera

    def _depth_for(self, frame: ColorFrame, width: int, height: int) -> np.ndarray | None:
        if not self.depth:
            return None
        best = min(self.depth, key=lambda d: (d.index != frame.index, abs(d.stamp_ns - frame.stamp_ns)))
        if best.index != frame.index and abs(best.stamp_ns - frame.stamp_ns) > self.settings.depth_match_s * 1e9:
            log.warning(
                "no depth within %.0f ms of colour frame %d: anchors missing this cycle",
                self.settings.depth_match_s * 1e3,
                frame.index,
            )
            return None
        try:
            return depth_for_color(best, width, height)
        except RejectedInput as exc:
            log.warning("depth ignored: %s", exc)
            return None

    def _build(self, w: Window) -> SceneObservation:
        if w.prepared is None:
            w.prepared = self._prepare(w)
        return self._conclude(w, w.prepared)

    def _prepare(self, w: Window) -> Prepared:
        """The image side of the scene from the window's final frame (``w.final``)."""
        started = time.perf_counter()
        timings = Timings()
        final = w.final
        rgb = final.rgb
        h, wd = rgb.shape[:2]
        camera = self._camera_for(wd, h)
        depth_m = self._depth_for(final.frame, wd, h)
        analysis = self.pipeline.finish(final.analysis, rgb, depth_m, camera)
        timings.merge(analysis.timings)
        self.pipeline.people_tracker.expire(final.frame.stamp_ns)
        left = [t for t in self.pipeline.people_tracker.pop_removed() if t.reported]
        self.labels.forget(set(self.pipeline.people_tracker.tracks))
        with timings.measure("anchors"):
            candidates, anchors = self._candidates(w, analysis, rgb, depth_m, camera)
        with timings.measure("events"):
            events = self._events(w, analysis, candidates, anchors, camera)
            events += [SceneEvent(type="left", actor=t.id, onset_s=self._onset(w, t.last_seen_ns)) for t in left]
        with timings.measure("marks"):
            instances = [MarkInstance(c.mark, c.box, *anchors[c.mark][1:]) for c in candidates]
            marked, placed = draw_marks(rgb, instances)
            self.last_marks = list(zip(instances, placed))  # what was drawn where (tests, tools)
        with timings.measure("encode"):
            image = encode_jpeg(marked, self.settings.jpeg_quality)
        for c in candidates:
            track = self.pipeline.people_tracker.get(c.track_id) or self.pipeline.object_tracker.get(c.track_id)
            if track is not None:
                track.reported = True
        seconds = time.perf_counter() - started
        self.prepare_cost.add(seconds)
        return Prepared(final, timings, candidates, events, image, wd, h, seconds * 1e3)

    def _conclude(self, w: Window, p: Prepared) -> SceneObservation:
        """The scene: the prepared image side, and what needs the window's end (speech)."""
        timings = Timings()
        timings.merge(p.timings)
        candidates = p.candidates
        speech = self.speech.close_window(
            w.start_ns, w.end_ns, {k: list(v) for k, v in self.mouths.items()}, self._vocabulary(candidates)
        )
        timings.ms.update({f"speech_{k}": v for k, v in speech.timings_ms.items()})
        events = p.events + self._speaking(w, speech, candidates)
        transcript = " ".join(text for text, _, _ in speech.texts)
        scene = SceneObservation(
            cycle=w.cycle,
            window_start_ns=w.start_ns,
            window_end_ns=w.end_ns,
            candidates=candidates,
            events=events,
            transcript=transcript,
            image=p.image,
            image_width=p.width,
            image_height=p.height,
            source=self.settings.source,
            frame_index=p.final.frame.index,
        )
        scene.description = describe(scene)
        scene.timings_ms = timings.as_dict() | self._counts(w)
        scene.timings_ms["prepare"] = round(p.ms, 3)
        scene.timings_ms["prepared_early"] = float(w.prepared_early)
        scene.timings_ms["final_age"] = round((w.end_ns - p.final.frame.stamp_ns) / 1e6, 3)
        return scene

    @staticmethod
    def _counts(w: Window) -> dict[str, float]:
        per_sample = [sum(s.analysis.timings.ms.get(k, 0.0) for k in ("faces", "landmarks", "pose")) for s in w.samples]
        return {
            "frames_received": float(w.frames),
            "frames_sampled": float(len(w.samples)),
            "frames_bad": float(w.bad_frames),
            "sample_mean": round(float(np.mean(per_sample)), 3) if per_sample else 0.0,
        }

    def _onset(self, w: Window, stamp_ns: int) -> float:
        return round(min(max(0.0, (stamp_ns - w.start_ns) / 1e9), self.settings.cycle_s), 3)

    def _candidates(
        self, w, analysis: FrameAnalysis, rgb, depth_m, camera
    ) -> tuple[list[Candidate], dict[int, tuple[Anchor, np.ndarray | None, np.ndarray | None]]]:
        tracker = self.pipeline.people_tracker
        few_samples = len(w.samples) < tracker.min_hits
        people = [p for p in analysis.people if few_samples or tracker.confirmed(p.track_id)]
        objects = analysis.objects
        marks = self.marks.assign([p.track_id for p in people] + [o.track_id for o in objects])
        shape = rgb.shape[:2]
        out: list[Candidate] = []
        anchors: dict[int, tuple[Anchor, np.ndarray | None, np.ndarray | None]] = {}  # mark -> anchor, mask, core
        for p in people:
            head = p.head_box
            point = ((head[0] + head[2]) / 2, (head[1] + head[3]) / 2)
            # a person found by their body alone: the depth of the head and chest on their mask
            region = face_region(shape, head, p.mask) if p.face is not None else upper_body_region(shape, head, p.mask)
            a = anchor(depth_m, region, point, camera)
            mark = marks[p.track_id]
            anchors[mark] = (a, p.mask, upper_body_region(shape, head, p.mask) if p.mask is not None else None)
            out.append(
                Candidate(
                    mark=mark,
                    category="person",
                    track_id=p.track_id,
                    label=self.labels.label(p.track_id, person_colour(rgb, p)),
                    box=p.box,
                    face_box=p.face.box if p.face is not None else None,
                    point_2d=point,
                    point_3d=a.point_base,
                    depth_valid=a.valid,
                    confidence=min(1.0, max(0.0, p.score)),
                )
            )
        for o in objects:
            d = o.detection
            point = ((d.box[0] + d.box[2]) / 2, (d.box[1] + d.box[3]) / 2)
            a = anchor(depth_m, d.mask, point, camera)
            mark = marks[o.track_id]
            anchors[mark] = (a, d.mask, None)
            out.append(
                Candidate(
                    mark=mark,
                    category="object",
                    track_id=o.track_id,
                    label=d.label,
                    box=d.box,
                    point_2d=point,
                    point_3d=a.point_base,
                    depth_valid=a.valid,
                    confidence=min(1.0, max(0.0, d.score)),
                )
            )
        out.sort(key=lambda c: c.mark)
        return out, anchors

    def _events(
        self, w: Window, analysis, candidates: list[Candidate], anchors, camera: PinholeCamera
    ) -> list[SceneEvent]:
        targets = [Target(c.mark, c.track_id, c.point_2d, anchors[c.mark][0].point_cam) for c in candidates]
        robot = Target(
            0, "robot", (camera.cx, camera.cy), tuple(float(v) for v in np.linalg.inv(camera.T_base_cam)[:3, 3])
        )
        face_depths = {c.track_id: anchors[c.mark][0].depth_m for c in candidates if c.category == "person"}
        for sampled in w.samples:
            self._lift(sampled, final=True)
        samples = [s.analysis for s in w.samples]
        if analysis not in samples:
            samples.append(analysis)
        findings = find_events(
            samples,
            targets + [robot],
            face_depths,
            (camera.fx, camera.fy, camera.cx, camera.cy),
            w.start_ns,
            self.events,
        )
        by_track = {c.track_id: c for c in candidates}
        events = []
        for f in findings:
            actor = by_track.get(f.actor)
            if actor is None or (f.target is not None and f.target.track_id == "robot"):
                continue  # not marked in the final frame; looking at the robot has no mark to name
            events.append(
                SceneEvent(
                    type=f.type,
                    actor=f.actor,
                    actor_mark=actor.mark,
                    target_mark=f.target.mark if f.target else None,
                    target_track=f.target.track_id if f.target else None,
                    onset_s=round(f.onset_s, 3),
                    confidence=f.confidence,
                )
            )
        events += self._entered(w, candidates)
        return events

    def _entered(self, w: Window, candidates: list[Candidate]) -> list[SceneEvent]:
        if self.published == 0 and not self.settings.announce_initial:
            return []
        out = []
        for c in candidates:
            track = self.pipeline.people_tracker.get(c.track_id)
            if c.category == "person" and track is not None and not track.reported:
                out.append(
                    SceneEvent(
                        type="entered", actor=c.track_id, actor_mark=c.mark, onset_s=self._onset(w, track.first_seen_ns)
                    )
                )
        return out

    def _speaking(self, w: Window, speech, candidates: list[Candidate]) -> list[SceneEvent]:
        by_track = {c.track_id: c for c in candidates if c.category == "person"}
        texts: dict[str, list[str]] = {}
        for text, speaker, _ in speech.texts:
            if speaker in by_track:
                texts.setdefault(speaker, []).append(text)
        speakers = dict.fromkeys(([speech.speaker] if speech.speaker in by_track else []) + list(texts))
        onset = self._onset(w, speech.voiced[0][0]) if speech.voiced else 0.0
        return [
            SceneEvent(
                type="speaking",
                actor=t,
                actor_mark=by_track[t].mark,
                text=" ".join(texts.get(t, [])) or None,
                onset_s=onset,
            )
            for t in speakers
        ]

    @staticmethod
    def _vocabulary(candidates: list[Candidate]) -> list[str]:
        """Words of this scene worth favouring in recognition: a detector's class names ("cup")
        whole, and the colour and size words of the depth segmenter's descriptions and of the
        people's labels ("small red object", "person in blue" → small, red, blue). The
        configured vocabulary and everyday object names are added by the speech tracker."""
        from services.perception.audio.asr import scene_words

        named = {c.label for c in candidates if c.category == "object" and c.label and not c.label.endswith(" object")}
        return sorted(named | set(scene_words(c.label for c in candidates if c.label)))

    def close(self) -> None:
        self.speech.close()
        self.pipeline.close()


LABEL_HISTORY = 7  # a person's colour label is the most frequent of this many last readings
SKIN_CR = (133, 173)  # YCrCb chroma of skin (Chai and Ngan): the neck and hands, not clothes
SKIN_CB = (77, 127)


class LabelBook:
    """People's colour labels, each the most frequent of the track's last ``history`` readings
    (ties: the latest), so one odd frame or a turn of the body does not rename a person."""

    def __init__(self, history: int = LABEL_HISTORY) -> None:
        self.history = history
        self.readings: dict[str, deque[str]] = {}

    def label(self, track_id: str, colour: str | None) -> str:
        seen = self.readings.setdefault(track_id, deque(maxlen=self.history))
        if colour:
            seen.append(colour)
        if not seen:
            return "person"
        counts = Counter(seen)
        best = max(counts.values())
        return "person in " + next(c for c in reversed(seen) if counts[c] == best)

    def forget(self, keep: set[str]) -> None:
        for track_id in [t for t in self.readings if t not in keep]:
            del self.readings[track_id]


def torso_region(shape: tuple[int, int], person: PersonObs) -> np.ndarray:
    """The chest, below the shoulders: with both shoulders in the pose, the middle half between
    them (long hair falls over the shoulders), from a quarter of the shoulder width under the
    shoulder line down 0.7 shoulder widths (at most 60% of the way to the hips); without, from
    0.3 head heights under the chin (the neck left out), a head width wide and 1.2 head
    heights deep."""
    pose = person.pose
    if pose is not None and min(pose.visibility[11], pose.visibility[12]) >= 0.5:
        left, right = pose.points[11], pose.points[12]
        sw = float(np.linalg.norm(left - right))
        if sw >= 8:
            top = max(left[1], right[1]) + sw / 4
            bottom = top + 0.7 * sw
            if min(pose.visibility[23], pose.visibility[24]) >= 0.5:
                hips = (pose.points[23][1] + pose.points[24][1]) / 2
                if hips > top + sw / 4:
                    bottom = min(bottom, top + 0.6 * (hips - top))
            mid, half = (left[0] + right[0]) / 2, max(abs(left[0] - right[0]), 0.5 * sw) / 4
            return box_region(shape, (mid - half, top, mid + half, bottom))
    x0, y0, x1, y1 = person.head_box
    hw, hh = x1 - x0, y1 - y0
    cx = (x0 + x1) / 2
    return box_region(shape, (cx - 0.5 * hw, y1 + 0.3 * hh, cx + 0.5 * hw, y1 + 1.5 * hh))


def skin(pixels: np.ndarray) -> np.ndarray:
    """Which of (N, 3) RGB pixels are skin-coloured (YCrCb chroma box)."""
    import cv2

    ycc = cv2.cvtColor(pixels.reshape(-1, 1, 3).astype(np.uint8), cv2.COLOR_RGB2YCrCb).reshape(-1, 3)
    cr, cb = ycc[:, 1], ycc[:, 2]
    return (cr >= SKIN_CR[0]) & (cr <= SKIN_CR[1]) & (cb >= SKIN_CB[0]) & (cb <= SKIN_CB[1])


def person_colour(rgb: np.ndarray, person: PersonObs) -> str | None:
    """The colour of a person's clothes: the torso region on their mask, skin-coloured pixels
    left out while enough others remain (a neck or an open collar is no shirt; an orange or
    beige shirt, mostly 'skin', keeps its pixels). None when too little of the torso is seen."""
    region = torso_region(rgb.shape[:2], person)
    if person.mask is not None:
        region &= person.mask
    if np.count_nonzero(region) < 30:
        return None
    pixels = rgb[region]
    clothes = ~skin(pixels)
    if np.count_nonzero(clothes) >= max(30, 0.3 * len(pixels)):
        pixels = pixels[clothes]
    return colour_name(pixels[::3])


def person_label(rgb: np.ndarray, person: PersonObs) -> str:
    """'person in <colour>' from the clothes of the torso (one frame; ``LabelBook`` keeps it steady)."""
    colour = person_colour(rgb, person)
    return f"person in {colour}" if colour else "person"


def encode_jpeg(rgb: np.ndarray, quality: int) -> bytes:
    import cv2

    ok, buf = cv2.imencode(".jpg", cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_JPEG_QUALITY, quality])
    if not ok:
        raise RejectedInput("the marked image could not be encoded as JPEG")
    return buf.tobytes()
