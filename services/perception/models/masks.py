"""Person masks: mediapipe Selfie Segmentation (one mask for everyone), split per person.

The model gives one soft mask of all people (by default two models joined: the landscape one
holds faces near the camera best, the general one whole bodies and people turned away). It is thresholded at ``threshold`` (0.6), opened
and closed (5-pixel ellipse: specks and pinholes go) and split into instances by its
connected components; a component holding several faces is divided between them by the
nearest face centre (horizontally weighted, since people stand side by side). A person
takes only pixels within their reach: up to ``REACH_FACE_WIDTHS`` face widths either side of
the face (or their body box, which holds stretched arms), from just above the face down: the
body of someone whose face was not found does not join a neighbour's mask, it stays
unclaimed (``unclaimed`` gives it; the pipeline makes body-only people of large pieces).
Each person keeps only the connected piece under their face (else their largest piece): the
scattered low-confidence dots the model leaves on a table or wall never join a person. A
person whose face lies on no mask pixel gets the face box as mask.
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
    """mediapipe Selfie Segmentation. ``model_selection`` 0 is the general model (256×256: whole
    bodies, people turned away or a few metres off), 1 the faster landscape one (144×256, made
    for faces near the camera: it misses most of a body seen from behind), 2 both, joined (a
    pixel is a person's if either model says so)."""

    name = "mediapipe"

    def __init__(self, threshold: float = 0.6, model_selection: int = 2, open_px: int = 5):
        self.threshold = threshold
        self.model_selection = model_selection
        self.open_px = open_px
        self._models: list = []

    def _load(self) -> list:
        if not self._models:
            mp = load_mediapipe()
            selections = (1, 0) if self.model_selection == 2 else (self.model_selection,)
            self._models = [mp.solutions.selfie_segmentation.SelfieSegmentation(model_selection=k) for k in selections]
        return self._models

    def mask(self, rgb: np.ndarray) -> np.ndarray:
        frame = np.ascontiguousarray(rgb)
        out = np.zeros(rgb.shape[:2], dtype=bool)
        for model in self._load():
            out |= np.asarray(model.process(frame).segmentation_mask) >= self.threshold
        return clean(out, self.open_px)

    def close(self) -> None:
        for model in self._models:
            model.close()
        self._models = []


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


REACH_FACE_WIDTHS = 2.5  # a person's mask reaches this many face widths either side of the face centre
REACH_ABOVE_FACE = 0.5  # ... and from this many face heights above the face top down to the frame's bottom


def reach(shape: tuple[int, int], face: Box, body: Box | None = None) -> np.ndarray:
    """Pixels a person's mask may take: a band ``REACH_FACE_WIDTHS`` face widths either side
    of the face centre (widened to the body box), from just above the face to the bottom."""
    h, w = shape
    fw, fh = face[2] - face[0], face[3] - face[1]
    cx = (face[0] + face[2]) / 2
    x0, x1 = cx - REACH_FACE_WIDTHS * fw, cx + REACH_FACE_WIDTHS * fw
    y0 = face[1] - REACH_ABOVE_FACE * fh
    if body is not None:
        x0, x1, y0 = min(x0, body[0]), max(x1, body[2]), min(y0, body[1])
    m = np.zeros((h, w), dtype=bool)
    m[max(0, int(y0)) :, max(0, int(x0)) : max(0, int(np.ceil(x1)))] = True
    return m


def split_person_mask(people_mask: np.ndarray, face_boxes: list[Box], body_boxes: list[Box | None]) -> list[np.ndarray]:
    """One boolean mask per face: the component of ``people_mask`` under it, within the
    person's ``reach``, split between faces by the nearest face centre.

    Where a face sits on no mask pixel (model missed), its body box (or face box) is used.
    """
    import cv2

    h, w = people_mask.shape
    n_labels, labels = cv2.connectedComponents(people_mask.astype(np.uint8), connectivity=8)
    owners: dict[int, list[int]] = {}
    for i, box in enumerate(face_boxes):
        patch = labels[max(0, int(box[1])) : int(box[3]) + 1, max(0, int(box[0])) : int(box[2]) + 1]
        values, counts = np.unique(patch[patch > 0], return_counts=True)
        label = int(values[np.argmax(counts)]) if len(values) else 0
        owners.setdefault(label, []).append(i)
    result: list[np.ndarray | None] = [None] * len(face_boxes)
    for label, idx in owners.items():
        if label == 0:
            for i in idx:
                result[i] = _box_mask((h, w), body_boxes[i] or face_boxes[i])
            continue
        component = labels == label
        ys, xs = np.nonzero(component)
        far = np.full((len(idx), len(xs)), np.inf)
        for k, i in enumerate(idx):
            u, v = _face_centre(face_boxes[i])
            within = reach((h, w), face_boxes[i], body_boxes[i])[ys, xs]
            far[k, within] = ((xs[within] - u) ** 2 + 0.25 * (ys[within] - v) ** 2).astype(np.float64)
        nearest = np.argmin(far, axis=0)
        claimed = np.isfinite(far.min(axis=0))
        for k, i in enumerate(idx):
            m = np.zeros((h, w), dtype=bool)
            take = claimed & (nearest == k)
            m[ys[take], xs[take]] = True
            result[i] = m
    return [
        main_piece(m, face_boxes[i]) if m is not None and m.any() else _box_mask((h, w), face_boxes[i])
        for i, m in enumerate(result)
    ]


def unclaimed(people_mask: np.ndarray, masks: list[np.ndarray]) -> np.ndarray:
    """Pixels of ``people_mask`` that no person's mask took."""
    out = people_mask.copy()
    for m in masks:
        out &= ~m
    return out


HEAD_ROWS = 0.15  # the top rows of a body piece, as a fraction of its height, where the head is
HEAD_MAX_WIDTH = 0.7  # ... narrower there than this fraction of the piece's width (a table edge is not)


def body_pieces(mask: np.ndarray, min_area_px: int, min_height_px: int) -> list[np.ndarray]:
    """Connected pieces of ``mask`` shaped like a person, largest first: at least
    ``min_area_px`` and ``min_height_px``, taller than 0.6 of their width, and with a head: the
    top ``HEAD_ROWS`` of the piece narrower than ``HEAD_MAX_WIDTH`` of its width (a table top or
    a wall strip the segmenter takes for a person is as wide at its top as below)."""
    import cv2

    n, labels, stats, _ = cv2.connectedComponentsWithStats(mask.astype(np.uint8), connectivity=8)
    keep = []
    for k in range(1, n):
        x, y, w, h, area = (int(v) for v in stats[k, :5])
        if area < min_area_px or h < min_height_px or h < 0.6 * w:
            continue
        top = labels[y : y + max(1, int(HEAD_ROWS * h)), x : x + w] == k
        cols = np.nonzero(top.any(axis=0))[0]
        if len(cols) == 0 or cols[-1] + 1 - cols[0] >= HEAD_MAX_WIDTH * w:
            continue
        keep.append(k)
    keep.sort(key=lambda k: (-stats[k, cv2.CC_STAT_AREA], stats[k, cv2.CC_STAT_LEFT]))
    return [labels == k for k in keep]


def head_of(piece: np.ndarray) -> Box:
    """A head box estimated from a body piece: a square at its top, sized by the piece (a
    quarter of its height, at most 0.4 of its width), centred over the piece's top rows."""
    ys, xs = np.nonzero(piece)
    top, bottom = int(ys.min()), int(ys.max()) + 1
    width = int(xs.max()) + 1 - int(xs.min())
    size = max(4.0, min(0.4 * width, 0.25 * (bottom - top)))
    upper = ys < top + size
    cx = float(xs[upper].mean())
    return cx - size / 2, float(top), cx + size / 2, top + size


SEGMENTERS: dict[str, Callable[..., PersonSegmenter]] = {
    "mediapipe": MediapipeSelfieSegmenter,
    "none": BoxSegmenter,
}
