"""Person masks: mediapipe Selfie Segmentation (one mask for everyone), split per person.

The model gives one soft mask of all people. It is thresholded and split into instances by
its connected components; a component holding several faces is divided between them by the
nearest face centre (horizontally weighted, since people stand side by side). A person whose
face lies on no mask pixel gets the face box as mask.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Protocol

import numpy as np

from common.optional import require
from services.perception.models.base import Box


class PersonSegmenter(Protocol):
    name: str

    def mask(self, rgb: np.ndarray) -> np.ndarray:
        """Boolean (H, W) mask of all people."""
        ...


class MediapipeSelfieSegmenter:
    """mediapipe Selfie Segmentation; ``model_selection`` 1 is the faster landscape model."""

    name = "mediapipe"

    def __init__(self, threshold: float = 0.5, model_selection: int = 1):
        self.threshold = threshold
        self.model_selection = model_selection
        self._model = None

    def _load(self):
        if self._model is None:
            mp = require("mediapipe", "pip install mediapipe==0.10.21 --no-deps")
            self._model = mp.solutions.selfie_segmentation.SelfieSegmentation(model_selection=self.model_selection)
        return self._model

    def mask(self, rgb: np.ndarray) -> np.ndarray:
        result = self._load().process(np.ascontiguousarray(rgb))
        return np.asarray(result.segmentation_mask) >= self.threshold

    def close(self) -> None:
        if self._model is not None:
            self._model.close()
            self._model = None


class BoxSegmenter:
    """No segmentation model: people are their body boxes (the caller fills them in)."""

    name = "none"

    def __init__(self, **_: object):
        pass

    def mask(self, rgb: np.ndarray) -> np.ndarray:
        return np.zeros(rgb.shape[:2], dtype=bool)

    def close(self) -> None:
        pass


def _face_centre(box: Box) -> tuple[int, int]:
    return int((box[0] + box[2]) / 2), int((box[1] + box[3]) / 2)


def _box_mask(shape: tuple[int, int], box: Box) -> np.ndarray:
    m = np.zeros(shape, dtype=bool)
    x0, y0, x1, y1 = (int(round(v)) for v in box)
    m[max(0, y0) : max(0, y1), max(0, x0) : max(0, x1)] = True
    return m


def split_person_mask(people_mask: np.ndarray, face_boxes: list[Box], body_boxes: list[Box | None]) -> list[np.ndarray]:
    """One boolean mask per face: the component of ``people_mask`` under it, split by nearest face.

    Where a face sits on no mask pixel (model missed), its body box (or face box) is used.
    """
    import cv2

    h, w = people_mask.shape
    n_labels, labels = cv2.connectedComponents(people_mask.astype(np.uint8), connectivity=8)
    masks: list[np.ndarray] = []
    owners: dict[int, list[int]] = {}
    for i, box in enumerate(face_boxes):
        u, v = _face_centre(box)
        patch = labels[max(0, int(box[1])) : int(box[3]) + 1, max(0, int(box[0])) : int(box[2]) + 1]
        values, counts = np.unique(patch[patch > 0], return_counts=True)
        label = int(values[np.argmax(counts)]) if len(values) else 0
        owners.setdefault(label, []).append(i)
    result: list[np.ndarray | None] = [None] * len(face_boxes)
    ys, xs = np.mgrid[0:h, 0:w]
    for label, idx in owners.items():
        if label == 0:
            for i in idx:
                result[i] = _box_mask((h, w), body_boxes[i] or face_boxes[i])
            continue
        component = labels == label
        if len(idx) == 1:
            result[idx[0]] = component
            continue
        centres = np.array([_face_centre(face_boxes[i]) for i in idx], dtype=np.float64)
        d = (xs[..., None] - centres[:, 0]) ** 2 + 0.25 * (ys[..., None] - centres[:, 1]) ** 2
        nearest = np.argmin(d, axis=-1)
        for k, i in enumerate(idx):
            result[i] = component & (nearest == k)
    masks = [m if m is not None else _box_mask((h, w), face_boxes[i]) for i, m in enumerate(result)]
    return masks


SEGMENTERS: dict[str, Callable[..., PersonSegmenter]] = {
    "mediapipe": MediapipeSelfieSegmenter,
    "none": BoxSegmenter,
}
