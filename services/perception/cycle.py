"""One SceneObservation per cycle: collect a window of frames and audio, run the models on
frames sampled inside it, and build the scene at the window's end.

Perception owns the clock, in sensor time (``window.py``): the first colour frame opens window
0 at its stamp; window t covers [start + t·cycle_s, start + (t+1)·cycle_s). A window ends when
a colour frame stamped at or after its end arrives, or when ``tick`` is told that sensor time
has passed its end plus ``grace_s`` (the node converts its own clock to sensor time); its
scene is built as soon as the depth frame of its final colour frame is in (the two streams
travel separately), at the latest at that deadline. Models
run on frames as they arrive (at most ``sample_hz``), so little is left when a window
closes: the final frame's masks, objects, anchors, the marked image and the description
(``compose.py``: candidates, events, speakers; ``labels.py``: people's colour labels;
``camera.py``: intrinsics and depth).

A window with no colour frame publishes nothing and stops the clock; the next frame starts
it again (cycle numbers continue). A colour frame stamped before the open window's start came
after its own window was closed on sensor time (a camera delivering late): it is dropped
(``late_frames``), not counted into the next window. A frame that cannot be decoded, or depth that does not
match the colour frame, is logged and skipped; the cycle goes on.
"""

from __future__ import annotations

import logging
import time
from collections import deque

import numpy as np

from common.errors import RejectedInput
from common.frames import decode_color
from common.geometry import PinholeCamera
from common.messages import AudioChunk, CameraInfo, ColorFrame, DepthFrame, SceneEvent, SceneObservation
from common.scene import describe
from services.perception.camera import (
    check_frame_size,
    depth_for_color,
    depth_near,
    fit_camera,
    intrinsics_from_info,
)
from services.perception.compose import SceneComposer
from services.perception.events import lift_arms
from services.perception.marks import MarkInstance, PlacedMark, draw_marks
from services.perception.models.base import Timings
from services.perception.models.pipeline import FramePipeline
from services.perception.settings import Settings
from services.perception.speech import SpeechTracker
from services.perception.window import CostEstimate, Prepared, Sampled, Window, WindowClock

log = logging.getLogger(__name__)


class CycleBuilder:
    """Collects frames and audio by sensor stamp and turns each closed window into a scene."""

    def __init__(
        self,
        settings: Settings | None = None,
        camera: PinholeCamera | None = None,
        pipeline: FramePipeline | None = None,
        speech: SpeechTracker | None = None,
    ):
        self.settings = s = settings or Settings()
        self.pipeline = pipeline or FramePipeline(s.models)
        self.speech = speech or SpeechTracker(s.speech)
        self.camera = camera  # as CameraInfo (or the caller) gave it; never resized by a frame
        self.camera_from_info = camera is not None
        self._fitted: PinholeCamera | None = None  # ``camera`` fitted to the last frame size asked for
        self.clock = WindowClock(
            s.cycle_s, s.grace_s, s.sample_hz, self._final, self._depth_ready, self._finish, self.speech.heard_to
        )
        self.composer = SceneComposer(s, self.pipeline)
        self.published = 0
        self.late_frames = 0  # colour frames that came after their window had closed (dropped)
        self.depth: deque[DepthFrame] = deque(maxlen=8)
        self.mouths: dict[str, deque[tuple[int, float]]] = {}
        self.last_marks: list[tuple[MarkInstance, PlacedMark]] = []
        self._last_sample_ns: int | None = None
        self._last_good: Sampled | None = None
        self._unlifted: deque[Sampled] = deque(maxlen=16)  # samples whose depth frame has not come yet

    @property
    def window(self) -> Window | None:
        """The window taking frames."""
        return self.clock.window

    @property
    def closing(self) -> Window | None:
        """An ended window waiting for its final depth frame."""
        return self.clock.closing

    @property
    def sample_cost(self) -> CostEstimate:
        """The people models on one frame (a sample period until measured; see ``add_color``)."""
        return self.clock.sample_cost

    @sample_cost.setter
    def sample_cost(self, cost: CostEstimate) -> None:
        self.clock.sample_cost = cost

    @property
    def prepare_cost(self) -> CostEstimate:
        """The image side of a scene (``window.PREPARE_PRIOR_S`` until measured)."""
        return self.clock.prepare_cost

    @prepare_cost.setter
    def prepare_cost(self, cost: CostEstimate) -> None:
        self.clock.prepare_cost = cost

    # ------------------------------------------------------------------ inputs
    def set_camera(self, info: CameraInfo) -> None:
        self.camera = intrinsics_from_info(info)
        self.camera_from_info = True
        self._fitted = None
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
        return self.clock.advance(stamp_ns)

    def add_color(self, frame: ColorFrame, now_ns: int | None = None) -> list[SceneObservation]:
        """A colour frame: closes windows it is past, then is sampled into the current one.

        A frame is sampled when ``sample_hz`` allows, and also when the next frame (one frame
        period on, the shortest stamp step of recent frames) would fall past the window's end:
        the window's final frame is then analysed as it arrives, not when the window closes.

        ``now_ns`` (the live service: sensor time as the frame is taken) lets the window's end
        come first: when analysing this frame and then preparing the scene's image side would
        run past the window's end (at the longest recent cost of each; on a starved machine
        only in the window's last ``FINAL_LEAD``, a third), the frame is not sampled and
        the window's last sampled frame becomes its final frame, prepared now; later frames of
        the window are only counted, and the scene is ready soon after the window's end."""
        scenes = self.clock.advance(frame.stamp_ns)
        w = self.clock.open(frame.stamp_ns)
        if frame.stamp_ns < w.start_ns:  # its window was closed on sensor time before it came
            self.late_frames += 1
            log.debug("colour frame %d came after its window closed: dropped", frame.index)
            return scenes
        w.frames += 1
        step_ns = self.clock.frame_step(frame.stamp_ns)
        final = step_ns is not None and frame.stamp_ns + step_ns >= w.end_ns
        w.last_due = w.last_due or final
        if w.prepared is not None:
            return scenes
        if now_ns is not None and w.samples and self.clock.no_time_for_a_sample(w, now_ns):
            self._prepare_early(w)
            return scenes
        period_ns = 1e9 / self.settings.sample_hz
        due = self._last_sample_ns is None or frame.stamp_ns - self._last_sample_ns >= 0.9 * period_ns
        if due or final:
            if self._sample(frame, w) is None:
                w.bad_frames += 1
                return scenes
        w.last_frame = frame
        return scenes

    def _prepare_early(self, w: Window) -> None:
        final = w.samples[-1]
        w.last_frame, w.final = final.frame, final
        w.prepared, w.prepared_early = self._prepare(w), True

    def add_depth(self, frame: DepthFrame) -> list[SceneObservation]:
        """A depth frame; it may complete a window that waits for its final frame's depth."""
        self.depth.append(frame)
        for sampled in list(self._unlifted):
            self._lift(sampled)
        return self.clock.try_finish()

    def add_audio(self, chunk: AudioChunk) -> None:
        self.speech.add(chunk)

    def tick(self, sensor_now_ns: int) -> list[SceneObservation]:
        """Close windows whose end plus the grace period sensor time has passed (``WindowClock.tick``)."""
        return self.clock.tick(sensor_now_ns)

    def deadline_ns(self) -> int | None:
        """Sensor time at which ``tick`` will close a window (None: no window open)."""
        return self.clock.deadline_ns()

    def reanchor(self) -> list[SceneObservation]:
        """Sensor time was wrong (``stamps.StampGuard``): the scene of an ended window is built,
        the open window is dropped, and the next colour frame opens a window at its own stamp."""
        scenes = self.clock.finish()
        dropped = self.clock.window
        self.clock.reanchor()
        self._last_sample_ns = None
        if dropped is not None:
            log.warning("cycle %d dropped (%d frames): the window clock restarts", dropped.cycle, dropped.frames)
        return scenes

    # ------------------------------------------------------------------ sampling
    def _sample(self, frame: ColorFrame, window: Window) -> Sampled | None:
        try:
            check_frame_size(frame, self.camera if self.camera_from_info else None)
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
        lift_arms(sampled.analysis, depth_m, self.camera_for(w, h), hands, plane)

    def _depth_ready(self, w: Window) -> bool:
        """Whether the depth of the final frame has arrived (a colour-only stream never waits)."""
        if not self.depth:
            return True
        f = w.final.frame
        return any(d.index == f.index or d.stamp_ns >= f.stamp_ns for d in self.depth)

    def _finish(self, w: Window) -> SceneObservation:
        """The scene of an ended window (``WindowClock`` asks once its final depth is in)."""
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
        return scene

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

    def camera_for(self, width: int, height: int) -> PinholeCamera:
        """The camera for a frame of ``width``×``height``. The fit is kept apart from ``camera``:
        one odd-sized frame must not shrink the camera that later frames are checked against."""
        fitted = self._fitted
        if fitted is None or (fitted.width, fitted.height) != (width, height):
            fitted = self._fitted = fit_camera(self.camera, width, height)
        return fitted

    def _depth_for(self, frame: ColorFrame, width: int, height: int) -> np.ndarray | None:
        return depth_near(self.depth, frame, width, height, self.settings.depth_match_s)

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
        camera = self.camera_for(wd, h)
        depth_m = self._depth_for(final.frame, wd, h)
        analysis = self.pipeline.finish(final.analysis, rgb, depth_m, camera)
        timings.merge(analysis.timings)
        self.pipeline.people_tracker.expire(final.frame.stamp_ns)
        left = [t for t in self.pipeline.people_tracker.pop_removed() if t.reported]
        self.composer.labels.forget(set(self.pipeline.people_tracker.tracks))
        with timings.measure("anchors"):
            candidates, anchors = self.composer.candidates(w, analysis, rgb, depth_m, camera)
        with timings.measure("events"):
            for sampled in w.samples:
                self._lift(sampled, final=True)
            events = self.composer.events_of(w, analysis, candidates, anchors, camera, self.published)
            events += [
                SceneEvent(type="left", actor=t.id, onset_s=self.composer.onset(w, t.last_seen_ns)) for t in left
            ]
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
            w.start_ns, w.end_ns, {k: list(v) for k, v in self.mouths.items()}, self.composer.vocabulary(candidates)
        )
        timings.ms.update({f"speech_{k}": v for k, v in speech.timings_ms.items()})
        events = p.events + self.composer.speaking(w, speech, candidates)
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
            sampled_frames=[s.frame.index for s in w.samples],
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

    def close(self) -> None:
        self.speech.close()
        self.pipeline.close()


def encode_jpeg(rgb: np.ndarray, quality: int) -> bytes:
    import cv2

    ok, buf = cv2.imencode(".jpg", cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_JPEG_QUALITY, quality])
    if not ok:
        raise RejectedInput("the marked image could not be encoded as JPEG")
    return buf.tobytes()
