"""Person masks: mediapipe Selfie Segmentation (one mask for everyone), split per person.

The model gives one soft mask of all people. It is thresholded at ``threshold`` (0.6), opened
and closed (5-pixel ellipse: specks and pinholes go) and split into instances by its
connected components; a component holding several faces is divided between them by the
nearest face centre (horizontally weighted, since people stand side by side). Each person
keeps only the connected piece under their face (else their largest piece): the scattered
low-confidence dots the model leaves on a table or wall never join a person. A person whose
face lies on no mask pixel gets the face box as mask.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Protocol

import numpy as np

from common.optional import load_mediapipe
from services.perception.models.base import Box


class PersonSegmenter(Protocol):
    name: str

    def mask(self, rgb: np.ndarray) -> np.ndarray:
        """Boolean (H, W) mask of all people."""
        ...


class MediapipeSelfieSegmenter:
    """mediapipe Selfie Segmentation; ``model_selection`` 1 is the faster landscape model."""

    name = "mediapipe"

    def __init__(self, threshold: float = 0.6, model_selection: int = 1, open_px: int = 5):
        self.threshold = threshold
        self.model_selection = model_selection
        self.open_px = open_px
        self._model = None

    def _load(self):
        if self._model is None:
            mp = load_mediapipe()
            self._model = mp.solutions.selfie_segmentation.SelfieSegmentation(model_selection=self.model_selection)
        return self._model

    def mask(self, rgb: np.ndarray) -> np.ndarray:
        result = self._load().process(np.ascontiguousarray(rgb))
        return clean(np.asarray(result.segmentation_mask) >= self.threshold, self.open_px)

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


def clean(mask: np.ndarray, size_px: int = 5) -> np.ndarray:
    """Morphological opening then closing with an ellipse of ``size_px`` (0: unchanged)."""
    import cv2

    if size_px <= 1 or not mask.any():
        return mask
    kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (size_px, size_px))
    m = cv2.morphologyEx(mask.astype(np.uint8), cv2.MORPH_OPEN, kernel)
    return cv2.morphologyEx(m, cv2.MORPH_CLOSE, kernel).astype(bool)


def main_piece(mask: np.ndarray, face: Box) -> np.ndarray:
    """The connected piece of ``mask`` with most pixels inside the face box, else its largest piece."""
    import cv2

    n, labels, stats, _ = cv2.connectedComponentsWithStats(mask.astype(np.uint8), connectivity=8)
    if n <= 2:
        return mask
    x0, y0, x1, y1 = (int(round(v)) for v in face)
    patch = labels[max(0, y0) : max(0, y1), max(0, x0) : max(0, x1)]
    values, counts = np.unique(patch[patch > 0], return_counts=True)
    keep = int(values[np.argmax(counts)]) if len(values) else 1 + int(np.argmax(stats[1:, cv2.CC_STAT_AREA]))
    return labels == keep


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
    return [
        main_piece(m, face_boxes[i]) if m is not None else _box_mask((h, w), face_boxes[i])
        for i, m in enumerate(result)
    ]


SEGMENTERS: dict[str, Callable[..., PersonSegmenter]] = {
    "mediapipe": MediapipeSelfieSegmenter,
    "none": BoxSegmenter,
}
