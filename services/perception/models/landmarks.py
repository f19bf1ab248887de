"""Face landmarks (mediapipe Face Mesh, 468 points): mouth opening and head orientation.

Head orientation is read from the mesh's 3-D points (u, v in pixels, z relative depth in the
same scale): the face's right axis runs from the person's right eye corner to the left one,
its down axis from forehead to chin, and the facing direction is down × right (out of the
face). Under weak perspective this is the head's facing direction in the camera optical frame.
It is a proxy for gaze: eyes can deviate from the head by up to ~15° without a head turn.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Protocol

import numpy as np

from common.facemesh import facing_direction, head_angles, mouth_openness
from common.optional import load_mediapipe
from services.perception.models.base import Box, FaceLandmarks, ModelPool


class LandmarkModel(Protocol):
    name: str

    def landmarks(self, rgb: np.ndarray, key: str, face_box: Box) -> FaceLandmarks | None:
        """Landmarks of the face in ``face_box``; ``key`` (a track id) selects its tracker."""
        ...

    def forget(self, keep: set[str]) -> None:
        """Release the per-face state of keys not in ``keep``."""
        ...


def face_crop(face_box: Box, width: int, height: int, scale: float = 2.2) -> tuple[int, int, int, int]:
    """Square region around a face, ``scale`` times its larger side (the mesh wants a close-up)."""
    cx, cy = (face_box[0] + face_box[2]) / 2, (face_box[1] + face_box[3]) / 2
    half = scale * max(face_box[2] - face_box[0], face_box[3] - face_box[1]) / 2
    return int(max(0, cx - half)), int(max(0, cy - half)), int(min(width, cx + half)), int(min(height, cy + half))


class MediapipeFaceMesh:
    """mediapipe Face Mesh in tracking mode, one instance per face, each on a close-up crop.

    The mesh's own face finder is a short-range model: on a whole 640×480 frame it misses
    faces farther than about a metre, so each detected face is cropped first.
    """

    name = "mediapipe"

    def __init__(self, max_faces: int = 4, min_score: float = 0.5):
        self.max_faces = max_faces
        self.min_score = min_score
        self._models = ModelPool(self._new_model, max_faces)

    def _new_model(self):
        return load_mediapipe().solutions.face_mesh.FaceMesh(
            static_image_mode=False,
            max_num_faces=1,
            refine_landmarks=False,
            min_detection_confidence=self.min_score,
            min_tracking_confidence=self.min_score,
        )

    def landmarks(self, rgb: np.ndarray, key: str, face_box: Box) -> FaceLandmarks | None:
        h, w = rgb.shape[:2]
        x0, y0, x1, y1 = face_crop(face_box, w, h)
        if x1 - x0 < 16 or y1 - y0 < 16:
            return None
        result = self._models.get(key).process(np.ascontiguousarray(rgb[y0:y1, x0:x1]))
        if not result.multi_face_landmarks:
            return None
        cw, ch = x1 - x0, y1 - y0
        lms = result.multi_face_landmarks[0].landmark
        pts = np.array([(p.x * cw + x0, p.y * ch + y0, p.z * cw) for p in lms], dtype=np.float64)
        facing = facing_direction(pts)
        yaw, pitch = head_angles(facing)
        box = (float(pts[:, 0].min()), float(pts[:, 1].min()), float(pts[:, 0].max()), float(pts[:, 1].max()))
        return FaceLandmarks(pts, box, mouth_openness(pts), facing, yaw, pitch)

    def forget(self, keep: set[str]) -> None:
        self._models.forget(keep)

    def prime(self, count: int, rgb: np.ndarray) -> None:
        """Make ``count`` instances ahead, each run once on ``rgb`` (``ModelPool.prime``)."""
        crop = np.ascontiguousarray(rgb)
        self._models.prime(count, lambda model: model.process(crop))

    def close(self) -> None:
        self._models.close()


LANDMARK_MODELS: dict[str, Callable[..., LandmarkModel]] = {"mediapipe": MediapipeFaceMesh}
