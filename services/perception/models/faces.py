"""Face detection: mediapipe's BlazeFace (default) or OpenCV's Haar cascade (fallback).

Both ship inside their wheels; nothing is downloaded. Models load on first use.

BlazeFace sees the whole frame at 192×192 (full range), so a 640×480 frame is shrunk 3.3
times and faces under about 30 px (a person beyond 3 m) are lost. ``face_tiles`` cuts the
frame into overlapping square tiles (256 px: shrunk 1.3 times, faces down to ~15 px, a
person at 5 m; the faintest of those get a closer look, ``confirm_small``); ``detect_in_tiles`` runs a detector on some of them and ``merge_faces``
joins those faces with the whole-frame ones by non-maximum suppression. The tiles sit
symmetrically, so a mirrored frame gets mirrored tiles.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable, Sequence
from typing import Protocol

import numpy as np

from common.optional import load_mediapipe
from services.perception.models.base import Box, FaceDetection, clip_box

log = logging.getLogger(__name__)
Tile = tuple[int, int, int, int]  # x0, y0, x1, y1 in frame pixels


class FaceDetector(Protocol):
    name: str

    def detect(self, rgb: np.ndarray) -> list[FaceDetection]:
        """Faces in an RGB frame, boxes in pixels."""
        ...


class TiledSearch:
    """``detect_tiles``: the detector run on tiles of a frame (see ``detect_in_tiles``)."""

    def detect_tiles(self, rgb: np.ndarray, tiles: Sequence[Tile]) -> list[FaceDetection]:
        return detect_in_tiles(self, rgb, tiles)  # type: ignore[arg-type]


class MediapipeFaceDetector(TiledSearch):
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


class HaarFaceDetector(TiledSearch):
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


TILE_EDGE_PX = 2  # a face this close to a tile's inner edge is cut by it (the whole face is in a neighbour)
MIN_FACE_PX = 8  # smaller boxes are noise


def face_tiles(width: int, height: int, tile_px: int, min_overlap: float = 0.25) -> list[Tile]:
    """Square tiles of ``tile_px`` covering the frame, neighbours overlapping by at least
    ``min_overlap`` of a tile, spread evenly so the layout is the same mirrored; [] when the
    frame is no larger than one tile or ``tile_px`` is 0."""
    if tile_px <= 0 or (width <= tile_px and height <= tile_px):
        return []

    def starts(n: int) -> list[int]:
        if n <= tile_px:
            return [0]
        k = math.ceil((n - tile_px) / (tile_px * (1.0 - min_overlap))) + 1
        return [round(i * (n - tile_px) / (k - 1)) for i in range(k)]

    return [(x, y, min(width, x + tile_px), min(height, y + tile_px)) for y in starts(height) for x in starts(width)]


def detect_in_tiles(detector: FaceDetector, rgb: np.ndarray, tiles: Sequence[Tile]) -> list[FaceDetection]:
    """Faces found in each tile, in frame pixels; a face touching a tile's inner edge is
    dropped (it is cut there, and whole in the overlapping neighbour or the whole frame)."""
    h, w = rgb.shape[:2]
    out = []
    for x0, y0, x1, y1 in tiles:
        for face in detector.detect(np.ascontiguousarray(rgb[y0:y1, x0:x1])):
            bx0, by0, bx1, by1 = face.box
            if (
                (x0 > 0 and bx0 <= TILE_EDGE_PX)
                or (y0 > 0 and by0 <= TILE_EDGE_PX)
                or (x1 < w and bx1 >= x1 - x0 - TILE_EDGE_PX)
                or (y1 < h and by1 >= y1 - y0 - TILE_EDGE_PX)
            ):
                continue
            kps = face.keypoints + (x0, y0) if face.keypoints is not None else None
            out.append(FaceDetection((bx0 + x0, by0 + y0, bx1 + x0, by1 + y0), face.score, kps))
    return out


SMALL_FACE_PX = 24  # tile faces narrower than this may be taken below the detector's score, after a closer look
SMALL_FACE_MIN_SCORE = 0.3  # the lowest score of such a face (the closer look must then reach the usual one)
CLOSE_LOOK_FACES = 6  # the crop of that closer look is this many face widths wide (at least half a tile)


def confirm_small(
    detector: FaceDetector, rgb: np.ndarray, faces: list[FaceDetection], tile_px: int
) -> list[FaceDetection]:
    """Small faces (under ``SMALL_FACE_PX``) that scored under the detector's own threshold in
    their tile, kept only when ``detector`` finds them again on a crop around them
    (``CLOSE_LOOK_FACES`` face widths, at least half a tile, so the face reaches the model at
    least twice as large as in its tile): a face at the limit of the tile's resolution (a
    person 4–5 m away) is found at the closer scale, the texture that looked a little like
    one (brick, foliage, a window pane) mostly is not. The closer look's box and score stand."""
    h, w = rgb.shape[:2]
    out = []
    for face in faces:
        x0, y0, x1, y1 = face.box
        fw = x1 - x0
        side = int(round(max(CLOSE_LOOK_FACES * fw, tile_px / 2)))
        cx, cy = (x0 + x1) / 2, (y0 + y1) / 2
        cx0 = int(min(max(0, round(cx - side / 2)), max(0, w - side)))
        cy0 = int(min(max(0, round(cy - side / 2)), max(0, h - side)))
        crop = np.ascontiguousarray(rgb[cy0 : cy0 + side, cx0 : cx0 + side])
        for again in detector.detect(crop):
            box = (again.box[0] + cx0, again.box[1] + cy0, again.box[2] + cx0, again.box[3] + cy0)
            if _overlap(face.box, box)[0] > 0.3:
                kps = again.keypoints + (cx0, cy0) if again.keypoints is not None else None
                out.append(FaceDetection(box, again.score, kps))
                break
    return out


def _overlap(a: Box, b: Box) -> tuple[float, float]:
    """(intersection over union, intersection over the smaller box)."""
    ix = max(0.0, min(a[2], b[2]) - max(a[0], b[0]))
    iy = max(0.0, min(a[3], b[3]) - max(a[1], b[1]))
    inter = ix * iy
    area_a, area_b = (a[2] - a[0]) * (a[3] - a[1]), (b[2] - b[0]) * (b[3] - b[1])
    union = area_a + area_b - inter
    return (inter / union if union > 0 else 0.0), (inter / min(area_a, area_b) if min(area_a, area_b) > 0 else 0.0)


def merge_faces(faces: list[FaceDetection], max_iou: float = 0.3, max_inside: float = 0.6) -> list[FaceDetection]:
    """Non-maximum suppression: best score first; a face overlapping a kept one by more
    than ``max_iou`` (or lying mostly inside it, or it inside the face) is the same face.
    Ties in score are broken by position, so the result does not depend on input order."""
    kept: list[FaceDetection] = []
    for face in sorted(faces, key=lambda f: (-round(f.score, 3), f.box[1], f.box[0])):
        if min(face.box[2] - face.box[0], face.box[3] - face.box[1]) < MIN_FACE_PX:
            continue
        if all(iou <= max_iou and inside <= max_inside for iou, inside in (_overlap(face.box, k.box) for k in kept)):
            kept.append(face)
    return kept


FACE_DETECTORS: dict[str, Callable[..., FaceDetector]] = {
    "mediapipe": MediapipeFaceDetector,
    "haar": HaarFaceDetector,
}
