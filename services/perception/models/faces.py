"""Face detection: mediapipe's BlazeFace (default) or OpenCV's Haar cascade (fallback).

Both ship inside their wheels; nothing is downloaded. Models load on first use.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from typing import Protocol

import numpy as np

from common.optional import load_mediapipe
from services.perception.models.base import FaceDetection, clip_box

log = logging.getLogger(__name__)


class FaceDetector(Protocol):
    name: str

    def detect(self, rgb: np.ndarray) -> list[FaceDetection]:
        """Faces in an RGB frame, boxes in pixels."""
        ...


class MediapipeFaceDetector:
    """BlazeFace through mediapipe's legacy solutions API.

    ``model_selection`` 0 is the short-range model (faces within ~2 m), 1 the full-range one
    (~5 m), which suits a robot looking at people across a room or a table.
    """

    name = "mediapipe"

    def __init__(self, min_score: float = 0.5, model_selection: int = 1):
        self.min_score = min_score
        self.model_selection = model_selection
        self._model = None

    def _load(self):
        if self._model is None:
            mp = load_mediapipe()
            self._model = mp.solutions.face_detection.FaceDetection(
                model_selection=self.model_selection, min_detection_confidence=self.min_score
            )
        return self._model

    def detect(self, rgb: np.ndarray) -> list[FaceDetection]:
        h, w = rgb.shape[:2]
        result = self._load().process(np.ascontiguousarray(rgb))
        faces = []
        for det in result.detections or []:
            rel = det.location_data.relative_bounding_box
            box = clip_box((rel.xmin * w, rel.ymin * h, (rel.xmin + rel.width) * w, (rel.ymin + rel.height) * h), w, h)
            if box[2] - box[0] < 2 or box[3] - box[1] < 2:
                continue
            kps = np.array([(k.x * w, k.y * h) for k in det.location_data.relative_keypoints], dtype=np.float64)
            faces.append(FaceDetection(box=box, score=float(det.score[0]), keypoints=kps))
        return faces

    def close(self) -> None:
        if self._model is not None:
            self._model.close()
            self._model = None


class HaarFaceDetector:
    """OpenCV's frontal-face Haar cascade: slower and less accurate, but needs only OpenCV."""

    name = "haar"

    def __init__(self, min_score: float = 0.5, min_size_px: int = 30, **_: object):
        self.min_size_px = min_size_px
        self.min_score = min_score
        self._cascade = None

    def _load(self):
        if self._cascade is None:
            import cv2

            self._cascade = cv2.CascadeClassifier(cv2.data.haarcascades + "haarcascade_frontalface_default.xml")
            if self._cascade.empty():
                from common.errors import ModelError

                raise ModelError("OpenCV's haarcascade_frontalface_default.xml could not be loaded")
        return self._cascade

    def detect(self, rgb: np.ndarray) -> list[FaceDetection]:
        import cv2

        gray = cv2.equalizeHist(cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY))
        boxes, _, weights = self._load().detectMultiScale3(
            gray,
            scaleFactor=1.15,
            minNeighbors=5,
            minSize=(self.min_size_px, self.min_size_px),
            outputRejectLevels=True,
        )
        faces = []
        for (x, y, bw, bh), weight in zip(np.asarray(boxes).reshape(-1, 4), np.asarray(weights).reshape(-1)):
            score = float(1.0 / (1.0 + np.exp(-float(weight))))  # the cascade's margin squashed to (0, 1)
            if score >= self.min_score:
                faces.append(FaceDetection(box=(float(x), float(y), float(x + bw), float(y + bh)), score=score))
        return faces

    def close(self) -> None:
        self._cascade = None


FACE_DETECTORS: dict[str, Callable[..., FaceDetector]] = {
    "mediapipe": MediapipeFaceDetector,
    "haar": HaarFaceDetector,
}
