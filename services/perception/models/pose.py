"""Body pose (mediapipe Pose, 33 landmarks, model_complexity=1) and the arms read from it.

mediapipe Pose finds one person, so each tracked person gets its own Pose instance run on a
crop around that person: ±5.5 face widths sideways (an adult's outstretched arm reaches about
4–5 face widths from the face centre) and from 1.5 face heights above the face (a raised
hand) to 7 below; instances of tracks that are gone are closed. Other people's faces inside
the crop are greyed out first, so the pose detector (which starts from a face) finds this
person. Each frame is detected afresh (``static_image_mode``): in tracking mode mediapipe
crops the next frame around the last landmarks, so an arm that rises quickly stays outside
that region and is never seen. ``model_complexity`` 0 and 2 are not offered: their weights
are not in the wheel and mediapipe would try to download them.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Protocol

import numpy as np

from common.optional import load_mediapipe
from services.perception.models.base import Arm, BodyPose, Box, ModelPool

# mediapipe Pose indices: (shoulder, elbow, wrist) per side of the person
ARMS = {"left": (11, 13, 15), "right": (12, 14, 16)}
HIPS = {"left": 23, "right": 24}
MIN_VISIBILITY = 0.5
EXTENDED_ELBOW_DEG = 150.0  # elbow angle above which the arm counts as straight
HANGING_DEG = 35.0  # an arm within this angle of the torso axis (down) is hanging, not pointing
RAISED_UP_DEG = 25.0  # an arm within this angle of straight up is a raised hand, not pointing
LOW_HIP_FRACTION = 0.2  # a wrist this fraction of the torso below the hip is low (resting on a knee, hanging);
# not at the hip itself: behind a table mediapipe puts the hips where the body is cut, often at the hand's height
LOW_NO_HIP_SW = 1.6  # without a visible hip: a wrist this many shoulder widths below the shoulder is low
FORESHORTENED_SW = 1.2  # an arm shorter than this many shoulder widths in the image may point along the view


class PoseModel(Protocol):
    name: str

    def estimate(self, rgb: np.ndarray, key: str, face_box: Box, others: list[Box] | None = None) -> BodyPose | None:
        """Pose of the person whose face is ``face_box`` (``others``: the other faces in the
        frame); ``key`` (a track id) selects its model instance."""
        ...

    def forget(self, keep: set[str]) -> None:
        """Release the per-person state of keys not in ``keep``."""
        ...


def person_crop(face_box: Box, width: int, height: int) -> tuple[int, int, int, int]:
    """Region (x0, y0, x1, y1) that holds a person's upper body and arms given the face box."""
    fw, fh = face_box[2] - face_box[0], face_box[3] - face_box[1]
    cx = (face_box[0] + face_box[2]) / 2
    x0 = int(max(0, cx - 5.5 * fw))
    x1 = int(min(width, cx + 5.5 * fw))
    y0 = int(max(0, face_box[1] - 1.5 * fh))
    y1 = int(min(height, face_box[3] + 7.0 * fh))
    return x0, y0, x1, y1


def hide_faces(crop: np.ndarray, origin: tuple[int, int], others: list[Box]) -> np.ndarray:
    """The crop with other people's faces (boxes in frame pixels) filled with the crop's mean colour."""
    if not others:
        return crop
    out = crop.copy()
    fill = crop.reshape(-1, 3).mean(axis=0).astype(np.uint8)
    h, w = crop.shape[:2]
    for b in others:
        bw, bh = b[2] - b[0], b[3] - b[1]
        x0, y0 = int(b[0] - 0.15 * bw) - origin[0], int(b[1] - 0.3 * bh) - origin[1]
        x1, y1 = int(b[2] + 0.15 * bw) - origin[0], int(b[3] + 0.15 * bh) - origin[1]
        out[max(0, y0) : max(0, min(h, y1)), max(0, x0) : max(0, min(w, x1))] = fill
    return out


def _angle_deg(a: np.ndarray, b: np.ndarray) -> float:
    return math.degrees(math.atan2(abs(float(np.cross(a, b))), float(np.dot(a, b))))


def torso_down(points: np.ndarray, visibility: np.ndarray) -> np.ndarray:
    """Unit image direction from the shoulders' midpoint to the hips' midpoint, when both hips
    are seen well below the shoulders; else straight down the image."""
    shoulder_width = float(np.linalg.norm(points[11] - points[12]))
    if min(visibility[23], visibility[24]) >= MIN_VISIBILITY:
        axis = (points[23] + points[24]) / 2 - (points[11] + points[12]) / 2
        if axis[1] > 0.5 * shoulder_width:  # hips below the shoulders: an upright torso
            return axis / float(np.linalg.norm(axis))
    return np.array([0.0, 1.0])


def read_arm(side: str, points: np.ndarray, visibility: np.ndarray) -> Arm | None:
    """The arm of ``side`` if shoulder, elbow and wrist are visible; pixels, image y down.

    ``extended``: elbow straighter than ``EXTENDED_ELBOW_DEG``, the shoulder→wrist direction
    at least ``HANGING_DEG`` from the torso axis and ``RAISED_UP_DEG`` from straight up, and
    at least 0.6 shoulder widths long. ``low``: the wrist below the hip (with the hip seen;
    else far below the shoulder). ``foreshortened``: shorter than ``FORESHORTENED_SW``
    shoulder widths, not low and not a raised hand: in the image such an arm may be
    pointing at the camera, which only depth can tell.
    """
    s, e, w = ARMS[side]
    if min(visibility[s], visibility[e], visibility[w]) < MIN_VISIBILITY:
        return None
    shoulder, elbow, wrist = points[s], points[e], points[w]
    shoulder_width = float(np.linalg.norm(points[11] - points[12]))
    elbow_angle = _angle_deg(shoulder - elbow, wrist - elbow)
    arm_dir = wrist - shoulder
    from_down = _angle_deg(arm_dir, torso_down(points, visibility))
    from_up = 180.0 - _angle_deg(arm_dir, np.array([0.0, 1.0]))
    reach = float(np.linalg.norm(arm_dir))
    extended = (
        elbow_angle >= EXTENDED_ELBOW_DEG
        and from_down >= HANGING_DEG
        and from_up >= RAISED_UP_DEG
        and reach >= 0.6 * shoulder_width
    )
    raised = bool(wrist[1] < elbow[1] and wrist[1] < shoulder[1])
    hip = points[HIPS[side]]
    if visibility[HIPS[side]] >= MIN_VISIBILITY and hip[1] > shoulder[1] + 0.5 * shoulder_width:
        low = wrist[1] >= hip[1] + LOW_HIP_FRACTION * (hip[1] - shoulder[1])
    else:
        low = wrist[1] >= shoulder[1] + LOW_NO_HIP_SW * shoulder_width
    foreshortened = not extended and not low and not raised and reach < FORESHORTENED_SW * shoulder_width
    return Arm(
        side,
        shoulder.copy(),
        elbow.copy(),
        wrist.copy(),
        bool(extended),
        raised,
        shoulder_width,
        low=bool(low),
        foreshortened=bool(foreshortened),
    )


def read_pose(points: np.ndarray, visibility: np.ndarray) -> BodyPose:
    arms = [arm for side in ARMS if (arm := read_arm(side, points, visibility)) is not None]
    return BodyPose(points, visibility, arms)


class MediapipePose:
    """One mediapipe Pose tracker per person key, each on that person's crop."""

    name = "mediapipe"

    def __init__(self, max_people: int = 4, min_score: float = 0.5):
        self.max_people = max_people
        self.min_score = min_score
        self._models = ModelPool(self._new_model, max_people)

    def _new_model(self):
        return load_mediapipe().solutions.pose.Pose(
            static_image_mode=True,
            model_complexity=1,
            smooth_landmarks=False,
            enable_segmentation=False,
            min_detection_confidence=self.min_score,
            min_tracking_confidence=self.min_score,
        )

    def estimate(self, rgb: np.ndarray, key: str, face_box: Box, others: list[Box] | None = None) -> BodyPose | None:
        h, w = rgb.shape[:2]
        x0, y0, x1, y1 = person_crop(face_box, w, h)
        if x1 - x0 < 16 or y1 - y0 < 16:
            return None
        near = [b for b in (others or []) if b[2] > x0 and b[0] < x1 and b[3] > y0 and b[1] < y1]
        crop = np.ascontiguousarray(hide_faces(rgb[y0:y1, x0:x1], (x0, y0), near))
        result = self._models.get(key).process(crop)
        if result.pose_landmarks is None:
            return None
        cw, ch = x1 - x0, y1 - y0
        lms = result.pose_landmarks.landmark
        points = np.array([(p.x * cw + x0, p.y * ch + y0) for p in lms], dtype=np.float64)
        visibility = np.array([p.visibility for p in lms], dtype=np.float64)
        outside = (points[:, 0] < 0) | (points[:, 0] >= w) | (points[:, 1] < 0) | (points[:, 1] >= h)
        visibility[outside] = 0.0  # guessed beyond the frame's edge, not seen
        fw = face_box[2] - face_box[0]
        if not face_box[0] - 0.5 * fw <= points[0, 0] <= face_box[2] + 0.5 * fw:
            return None  # the nose is not on this face: the model found someone else
        return read_pose(points, visibility)

    def forget(self, keep: set[str]) -> None:
        self._models.forget(keep)

    def prime(self, count: int, rgb: np.ndarray) -> None:
        """Make ``count`` instances ahead, each run once on ``rgb`` (``ModelPool.prime``)."""
        crop = np.ascontiguousarray(rgb)
        self._models.prime(count, lambda model: model.process(crop))

    def close(self) -> None:
        self._models.close()


POSE_MODELS: dict[str, Callable[..., PoseModel]] = {"mediapipe": MediapipePose}
