"""What every perception model returns, and the timing every model reports.

Images are RGB uint8 arrays of shape (H, W, 3); boxes are (x0, y0, x1, y1) in pixels of the
full frame; 2-D points are (u, v) pixels; 3-D vectors are in the camera optical frame
(x right, y down, z forward) unless a name says otherwise.
"""

from __future__ import annotations

import time
from collections import OrderedDict, defaultdict
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Any

import numpy as np

Box = tuple[float, float, float, float]


class ModelPool:
    """One model instance per key (a tracked face or person), at most ``capacity`` of them;
    the least recently used is closed first. ``factory()`` makes a new instance.

    A new instance's first run is several times slower than the next (a mediapipe graph sets
    itself up: about 100 ms for a pose, 20 ms for a face mesh on 2 cores), which a scene's
    first window would pay for every person in it at once. ``prime`` makes fresh instances
    ahead (at warm-up), each run once, and new keys take those first."""

    def __init__(self, factory: Callable[[], Any], capacity: int):
        self._factory = factory
        self._capacity = capacity
        self._models: OrderedDict[str, Any] = OrderedDict()
        self._spares: list[Any] = []  # primed instances no key has used

    def get(self, key: str) -> Any:
        if key in self._models:
            self._models.move_to_end(key)
            return self._models[key]
        while len(self._models) >= self._capacity:
            self._models.popitem(last=False)[1].close()
        model = self._models[key] = self._spares.pop() if self._spares else self._factory()
        return model

    def prime(self, count: int, run: Callable[[Any], object]) -> None:
        """Keep up to ``count`` (at most ``capacity``) fresh instances, each after one ``run``."""
        while len(self._spares) < min(count, self._capacity):
            model = self._factory()
            run(model)
            self._spares.append(model)

    @property
    def spares(self) -> int:
        return len(self._spares)

    def forget(self, keep: set[str]) -> None:
        """Close the instances of keys not in ``keep``."""
        for key in [k for k in self._models if k not in keep]:
            self._models.pop(key).close()

    def close(self) -> None:
        """Close every instance, the primed ones too."""
        self.forget(set())
        while self._spares:
            self._spares.pop().close()


@dataclass
class FaceDetection:
    """One face: its box, detector score and (optionally) 2-D keypoints (pixels)."""

    box: Box
    score: float
    keypoints: np.ndarray | None = None


@dataclass
class FaceLandmarks:
    """Dense landmarks of one face and what is read from them.

    ``points``: (N, 3) with u, v in pixels and z in pixels of image width (mediapipe's
    relative depth, smaller = nearer). ``facing_cam``: unit vector out of the face in the
    optical frame ((0, 0, -1) faces the camera). ``mouth_openness``: inner-lip gap over mouth
    width (≈0 closed, 0.3+ wide open).
    """

    points: np.ndarray
    box: Box
    mouth_openness: float
    facing_cam: np.ndarray
    yaw_rad: float
    pitch_rad: float


@dataclass
class HandShape:
    """What a hand model read from one hand: which fingers are out, and where the index points.

    ``index_tip`` and ``index_base`` are pixels of the full frame; ``pointing``: the index
    finger extended while none of the other three is and at least two are curled (two fingers
    out, a 'V', is not a point); ``open``: at
    least three of the four fingers extended (an open palm: reaching, waving, presenting).
    """

    index_tip: np.ndarray
    index_base: np.ndarray
    extended: tuple[bool, bool, bool, bool]  # index, middle, ring, pinky
    curled: tuple[bool, bool, bool, bool]
    score: float = 1.0

    @property
    def pointing(self) -> bool:
        return self.extended[0] and not any(self.extended[1:]) and sum(self.curled[1:]) >= 2

    @property
    def open(self) -> bool:
        return sum(self.extended) >= 3

    @property
    def index_direction(self) -> np.ndarray:
        d = self.index_tip - self.index_base
        n = float(np.linalg.norm(d))
        return d / n if n > 0 else d


@dataclass
class Arm:
    """One arm from body landmarks (pixels): a ray in the image from the shoulder through the wrist.

    ``extended``: straight in the image and away from the torso axis (not hanging, not straight
    up). ``low``: the wrist at or below the hip (hanging, resting on a knee or a table top):
    never pointing. ``foreshortened``: short in the image with the wrist above the hip and not
    a raised hand, so it may point towards or away from the camera (decided in 3-D, from
    depth). ``hand``: the hand model's reading (only for arms that look like pointing). ``shoulder_cam`` /
    ``hand_cam``: the shoulder and the hand (index fingertip where the hand was read, else the
    wrist) back-projected with the frame's depth, optical frame, metres; ``posture_3d`` what
    the 3-D posture says (None: no valid depth at the hand).
    """

    side: str  # "left" | "right" (the person's own side)
    shoulder: np.ndarray
    elbow: np.ndarray
    wrist: np.ndarray
    extended: bool
    raised: bool
    shoulder_width_px: float
    low: bool = False
    foreshortened: bool = False
    hand: HandShape | None = None
    shoulder_cam: np.ndarray | None = None
    hand_cam: np.ndarray | None = None
    posture_3d: bool | None = None

    @property
    def candidate(self) -> bool:
        """Whether the arm may be pointing: worth looking up its depth."""
        return not self.low and (self.extended or self.foreshortened)

    @property
    def tip(self) -> np.ndarray:
        """Where the pointing ray ends in the image: the index fingertip if read, else the wrist."""
        return self.hand.index_tip if self.hand is not None and self.hand.pointing else self.wrist

    @property
    def direction(self) -> np.ndarray:
        d = self.wrist - self.shoulder
        n = float(np.linalg.norm(d))
        return d / n if n > 0 else d

    @property
    def ray_cam(self) -> np.ndarray | None:
        """Unit 3-D direction shoulder → hand (optical frame), None without valid depth."""
        if self.shoulder_cam is None or self.hand_cam is None:
            return None
        d = self.hand_cam - self.shoulder_cam
        n = float(np.linalg.norm(d))
        return d / n if n > 0 else None


@dataclass
class BodyPose:
    """Body landmarks of one person: (33, 2) pixels, (33,) visibility, and the arms read from them."""

    points: np.ndarray
    visibility: np.ndarray
    arms: list[Arm]

    def box(self, min_visibility: float = 0.5) -> Box | None:
        seen = self.points[self.visibility >= min_visibility]
        if len(seen) < 3:
            return None
        x0, y0 = seen.min(axis=0)
        x1, y1 = seen.max(axis=0)
        return float(x0), float(y0), float(x1), float(y1)


@dataclass
class ObjectDetection:
    """One object instance: a full-frame boolean mask, its box, a label (colour + size)."""

    box: Box
    mask: np.ndarray
    label: str
    score: float = 1.0
    colour: str = ""
    size_m: float | None = None


class Timings:
    """Milliseconds spent per model name (summed while a frame or a cycle is processed)."""

    def __init__(self) -> None:
        self.ms: dict[str, float] = defaultdict(float)

    @contextmanager
    def measure(self, name: str) -> Iterator[None]:
        start = time.perf_counter()
        try:
            yield
        finally:
            self.ms[name] += (time.perf_counter() - start) * 1e3

    def merge(self, other: Timings) -> None:
        for name, ms in other.ms.items():
            self.ms[name] += ms

    def as_dict(self) -> dict[str, float]:
        return {name: round(ms, 3) for name, ms in self.ms.items()}


def box_iou(a: Box, b: Box) -> float:
    """Intersection over union of two boxes."""
    ix = max(0.0, min(a[2], b[2]) - max(a[0], b[0]))
    iy = max(0.0, min(a[3], b[3]) - max(a[1], b[1]))
    inter = ix * iy
    union = (a[2] - a[0]) * (a[3] - a[1]) + (b[2] - b[0]) * (b[3] - b[1]) - inter
    return inter / union if union > 0 else 0.0


def box_centre(box: Box) -> tuple[float, float]:
    return (box[0] + box[2]) / 2.0, (box[1] + box[3]) / 2.0


def clip_box(box: Box, width: int, height: int) -> Box:
    return (
        float(min(max(box[0], 0), width)),
        float(min(max(box[1], 0), height)),
        float(min(max(box[2], 0), width)),
        float(min(max(box[3], 0), height)),
    )


def mask_box(mask: np.ndarray) -> Box | None:
    """Tight box (x0, y0, x1, y1) of a boolean mask, x1/y1 exclusive; None when empty."""
    ys, xs = np.nonzero(mask)
    if len(xs) == 0:
        return None
    return float(xs.min()), float(ys.min()), float(xs.max() + 1), float(ys.max() + 1)
