"""Window timing of the cycles, in sensor time: the windows, what is sampled in them, the
running cost estimates that decide when a window's final frame is chosen early, and the clock
that closes windows (``WindowClock``: ``advance`` on a colour frame's stamp, ``tick`` on
sensor time).

The first colour frame opens window 0 at its stamp; window t covers
[start + t·cycle_s, start + (t+1)·cycle_s). A window ends when a colour frame stamped at or
after its end arrives, or when ``tick`` is told that sensor time has passed its end plus
``grace_s`` — or its end alone once its last frame is in (the camera's next frame falls past
its end) and its audio too (``audio_in``): nothing is left to wait for. Its scene is built as
soon as the depth frame of its final colour frame is in, at the latest at that deadline. A window with no colour frame publishes nothing and stops the
clock; the next frame starts it again (cycle numbers continue).
"""

from __future__ import annotations

import logging
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from common.messages import Candidate, ColorFrame, SceneEvent, SceneObservation
from services.perception.models.base import Timings
from services.perception.models.pipeline import FrameAnalysis

log = logging.getLogger(__name__)
PREPARE_PRIOR_S = 0.25  # the image side of a scene until one has been measured (about that on 2 cores)
FINAL_LEAD = 1 / 3  # a scene's image side is prepared early only in this last part of its window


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
    last_due: bool = False  # its last frame is in: the camera's next one falls past its end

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
    """A running estimate of how long a step takes, in s (``prior`` until measured): ``s`` the
    exponential average, ``high`` the longest of the recent ``keep`` (what a deadline plans for:
    on shared cores one step in a few takes twice the average)."""

    def __init__(self, prior: float, weight: float = 0.3, keep: int = 6):
        self.weight = weight
        self.s = prior
        self.measured = False
        self._recent: deque[float] = deque(maxlen=keep)

    def add(self, seconds: float) -> None:
        self.s = (1 - self.weight) * self.s + self.weight * seconds if self.measured else seconds
        self.measured = True
        self._recent.append(seconds)

    @property
    def high(self) -> float:
        return max(self._recent) if self._recent else self.s


class WindowClock:
    """The window taking frames and the ended one waiting for its final depth frame.

    What a window's end needs from the frames is asked of the owner: ``final(w)`` the window's
    analysed final frame (None: no usable frame), ``depth_ready(w)`` whether that frame's depth
    is in, ``build(w)`` its scene, ``audio_in(end_ns)`` whether the audio up to ``end_ns`` is in
    (or none is coming).
    """

    def __init__(
        self,
        cycle_s: float,
        grace_s: float,
        sample_hz: float,
        final: Callable[[Window], Sampled | None],
        depth_ready: Callable[[Window], bool],
        build: Callable[[Window], SceneObservation],
        audio_in: Callable[[int], bool],
    ):
        self.cycle_s = cycle_s
        self.grace_s = grace_s
        self._final, self._depth_ready, self._build, self._audio_in = final, depth_ready, build, audio_in
        self.window: Window | None = None  # the window taking frames
        self.closing: Window | None = None  # an ended window waiting for its final depth frame
        self.next_cycle = 0
        self._stamps: deque[int] = deque(maxlen=1)  # the latest colour frame's stamp
        self._steps: deque[int] = deque(maxlen=8)  # stamp steps between the recent colour frames
        # live timing: the people models on one frame (a sample period until measured), the
        # image side of a scene (PREPARE_PRIOR_S until measured)
        self.sample_cost = CostEstimate(1.0 / sample_hz)
        self.prepare_cost = CostEstimate(PREPARE_PRIOR_S)

    def open(self, stamp_ns: int) -> Window:
        """The window taking frames, opened at ``stamp_ns`` when none is."""
        if self.window is None:
            self.window = Window(self.next_cycle, stamp_ns, stamp_ns + int(self.cycle_s * 1e9))
        return self.window

    def frame_step(self, stamp_ns: int) -> int | None:
        """The shortest stamp step between the recent colour frames (the camera's frame period
        when any two came in a row), None until there are two."""
        if self._stamps and stamp_ns > self._stamps[-1]:
            self._steps.append(stamp_ns - self._stamps[-1])
        self._stamps.append(stamp_ns)
        return min(self._steps) if self._steps else None

    def no_time_for_a_sample(self, w: Window, now_ns: int) -> bool:
        """Whether a sample now and the scene's image side after it would end past the window's
        end (at the longest recent cost of each), in the window's last part: the two costs when
        they fit in half the window (a sample begun before that part would leave the image side
        no room), else the last ``FINAL_LEAD`` (a starved machine does not give up on a window
        after its first sample: the final frame stays within the last part of the window)."""
        need_s = self.sample_cost.high + self.prepare_cost.high
        length_s = (w.end_ns - w.start_ns) / 1e9
        lead_s = need_s if need_s <= length_s / 2 else FINAL_LEAD * length_s
        return w.end_ns - now_ns < lead_s * 1e9

    def advance(self, stamp_ns: int) -> list[SceneObservation]:
        """Close the windows a colour frame stamped ``stamp_ns`` is past."""
        scenes = []
        while self.window is not None and stamp_ns >= self.window.end_ns:
            scenes += self.finish()  # an older window still waiting for depth closes now
            # a frame that skips a window (the newest frame is taken; a sensor stalled) keeps the
            # clock's phase when it falls within two windows of that one's end
            self.end_window(keep_phase=stamp_ns < self.window.end_ns + int(2 * self.cycle_s * 1e9))
        return scenes + self.try_finish()

    def tick(self, sensor_now_ns: int) -> list[SceneObservation]:
        """Close windows whose end plus the grace period sensor time has passed (a window that
        has no usable frame yet waits a whole cycle more: it publishes nothing either way, and a
        stalled sensor's late frames still find it)."""
        grace = int(self.grace_s * 1e9)
        scenes = []
        if self.closing is not None and sensor_now_ns >= self.closing.end_ns + grace:
            scenes += self.finish()
        if self.window is not None and sensor_now_ns >= self.deadline(self.window):
            end_ns = self.window.end_ns
            self.end_window()
            # closed at its end (nothing left to come): its final frame's depth may still be on its way
            scenes += self.finish() if sensor_now_ns >= end_ns + grace else self.try_finish()
        return scenes

    def deadline(self, w: Window) -> int:
        if w.last_frame is None:
            grace = self.cycle_s
        elif w.last_due and self._audio_in(w.end_ns):
            grace = 0.0  # no frame and no audio is still to come for it
        else:
            grace = self.grace_s
        return w.end_ns + int(grace * 1e9)

    def deadline_ns(self) -> int | None:
        """Sensor time at which ``tick`` will close a window (None: no window open)."""
        ends = [self.deadline(self.window)] if self.window is not None else []
        if self.closing is not None:
            ends.append(self.closing.end_ns + int(self.grace_s * 1e9))
        return min(ends) if ends else None

    def end_window(self, keep_phase: bool = False) -> None:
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
                self.window = Window(w.cycle, w.end_ns, w.end_ns + int(self.cycle_s * 1e9))
            return
        self.closing = w
        self.next_cycle = w.cycle + 1
        self.window = Window(self.next_cycle, w.end_ns, w.end_ns + int(self.cycle_s * 1e9))

    def reanchor(self) -> None:
        """Drop the open window and forget the frame steps: the next frame opens a window at its stamp."""
        self.window = None
        self._stamps.clear()
        self._steps.clear()

    def try_finish(self) -> list[SceneObservation]:
        if self.closing is not None and self._depth_ready(self.closing):
            return self.finish()
        return []

    def finish(self) -> list[SceneObservation]:
        w = self.closing
        if w is None:
            return []
        self.closing = None
        return [self._build(w)]
