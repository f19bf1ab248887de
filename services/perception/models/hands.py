"""Hand shape (mediapipe Hands, 21 landmarks) on a crop around the wrist of an arm that may be pointing.

Only arms that look like pointing are read, so the model costs nothing while people's arms
hang, rest, wave or hold something: arms straight out in the image (``Arm.extended``, not
low), as each frame is analysed, and arms short in the image (``Arm.foreshortened``) once the
frame's depth shows them pointing in 3-D. The crop is a square around the hand as the body pose sees
it (wrist, index and pinky landmarks), 2.6 hand lengths wide and at least 24 pixels, scaled
to ``CROP_PX`` so that the palm detector sees a hand of the size it was trained on. The
model runs in static mode (each crop on its own) with one hand per crop; a hand whose wrist
is more than a hand length from the pose's wrist is someone else's and is dropped.

Fingers are read from mediapipe's world landmarks (metres, centred on the hand), so a finger
pointing at the camera is not mistaken for a curled one: a finger is *extended* when its
joints bend less than ``STRAIGHT_DEG`` in all and its tip is farther from the wrist than its
middle joint; *curled* when they bend more than ``CURLED_DEG`` or the tip is nearer the wrist
than the middle joint. ``model_complexity`` 0 (lite) is used: both weights ship in the wheel;
the lite one is about half the cost and reads finger states as well on hand crops.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Protocol

import cv2
import numpy as np

from common.optional import load_mediapipe
from services.perception.models.base import Arm, HandShape

# mediapipe Pose hand landmarks per side: (wrist, pinky, index, thumb)
POSE_HAND = {"left": (15, 17, 19, 21), "right": (16, 18, 20, 22)}
# mediapipe Hands: (MCP, PIP, DIP, TIP) of index, middle, ring, pinky
FINGERS = ((5, 6, 7, 8), (9, 10, 11, 12), (13, 14, 15, 16), (17, 18, 19, 20))
CROP_PX = 224
STRAIGHT_DEG = 50.0  # total bend at a finger's two inner joints below which it is extended
CURLED_DEG = 100.0  # total bend above which it is curled


class HandModel(Protocol):
    name: str

    def read(self, rgb: np.ndarray, arm: Arm, points: np.ndarray, visibility: np.ndarray) -> HandShape | None:
        """The shape of the hand at the end of ``arm`` (``points``/``visibility``: the body pose's landmarks)."""
        ...


def _bend(a: np.ndarray, b: np.ndarray) -> float:
    return math.degrees(math.atan2(float(np.linalg.norm(np.cross(a, b))), float(np.dot(a, b))))


def finger_states(world: np.ndarray) -> tuple[tuple[bool, ...], tuple[bool, ...]]:
    """(extended, curled) of index, middle, ring and pinky from 21 hand landmarks in 3-D (any unit)."""
    wrist = world[0]
    extended, curled = [], []
    for mcp, pip, dip, tip in FINGERS:
        bend = _bend(world[pip] - world[mcp], world[dip] - world[pip]) + _bend(
            world[dip] - world[pip], world[tip] - world[dip]
        )
        tip_out = float(np.linalg.norm(world[tip] - wrist)) > float(np.linalg.norm(world[pip] - wrist))
        extended.append(bend < STRAIGHT_DEG and tip_out)
        curled.append(bend > CURLED_DEG or not tip_out)
    return tuple(extended), tuple(curled)


def read_hand(pixels: np.ndarray, world: np.ndarray, score: float = 1.0) -> HandShape:
    """A ``HandShape`` from 21 landmarks: ``pixels`` (21, 2) in the frame, ``world`` (21, 3)."""
    extended, curled = finger_states(np.asarray(world, dtype=np.float64))
    return HandShape(
        index_tip=np.asarray(pixels[8], dtype=np.float64).copy(),
        index_base=np.asarray(pixels[5], dtype=np.float64).copy(),
        extended=extended,  # type: ignore[arg-type]
        curled=curled,  # type: ignore[arg-type]
        score=float(score),
    )


def hand_crop(arm: Arm, points: np.ndarray, visibility: np.ndarray, width: int, height: int) -> tuple[int, int, int]:
    """(x0, y0, side) of a square crop around the hand at the end of ``arm``."""
    wrist, pinky, index, _ = POSE_HAND[arm.side]
    ends = [points[k] for k in (pinky, index) if visibility[k] >= 0.3]
    centre = np.mean([points[wrist], *ends], axis=0) if ends else points[wrist] + 0.15 * (arm.wrist - arm.elbow)
    hand_len = max(
        [0.45 * arm.shoulder_width_px]
        + [2.0 * float(np.linalg.norm(points[k] - points[wrist])) for k in (pinky, index)]
    )
    side = int(max(24.0, 2.6 * hand_len))
    x0 = int(round(centre[0] - side / 2))
    y0 = int(round(centre[1] - side / 2))
    return x0, y0, side


def _square(rgb: np.ndarray, x0: int, y0: int, side: int) -> np.ndarray:
    """The square crop, padded with edge pixels where it leaves the frame."""
    h, w = rgb.shape[:2]
    pad = max(0, -x0, -y0, x0 + side - w, y0 + side - h)
    if pad:
        rgb = cv2.copyMakeBorder(rgb, pad, pad, pad, pad, cv2.BORDER_REPLICATE)
    return rgb[y0 + pad : y0 + pad + side, x0 + pad : x0 + pad + side]


class MediapipeHands:
    """mediapipe Hands (lite) on a crop around one arm's hand."""

    name = "mediapipe"

    def __init__(self, min_score: float = 0.5, model_complexity: int = 0):
        self.min_score = min_score
        self.model_complexity = model_complexity
        self._model = None

    def _get(self):
        if self._model is None:
            self._model = load_mediapipe().solutions.hands.Hands(
                static_image_mode=True,
                max_num_hands=1,
                model_complexity=self.model_complexity,
                min_detection_confidence=self.min_score,
            )
        return self._model

    def read(self, rgb: np.ndarray, arm: Arm, points: np.ndarray, visibility: np.ndarray) -> HandShape | None:
        h, w = rgb.shape[:2]
        x0, y0, side = hand_crop(arm, points, visibility, w, h)
        crop = _square(rgb, x0, y0, side)
        scale = CROP_PX / side
        big = np.ascontiguousarray(cv2.resize(crop, (CROP_PX, CROP_PX), interpolation=cv2.INTER_LINEAR))
        result = self._get().process(big)
        if not result.multi_hand_landmarks or not result.multi_hand_world_landmarks:
            return None
        lms = result.multi_hand_landmarks[0].landmark
        pixels = np.array([(p.x * CROP_PX / scale + x0, p.y * CROP_PX / scale + y0) for p in lms], dtype=np.float64)
        world = np.array([(p.x, p.y, p.z) for p in result.multi_hand_world_landmarks[0].landmark], dtype=np.float64)
        hand_len = float(np.linalg.norm(pixels[9] - pixels[0]))
        if float(np.linalg.norm(pixels[0] - arm.wrist)) > max(2.0 * hand_len, 0.5 * arm.shoulder_width_px):
            return None  # not the hand at the end of this arm
        score = result.multi_handedness[0].classification[0].score if result.multi_handedness else 1.0
        return read_hand(pixels, world, score)

    def close(self) -> None:
        if self._model is not None:
            self._model.close()
            self._model = None


HAND_MODELS: dict[str, Callable[..., HandModel]] = {"mediapipe": MediapipeHands}
