"""Optional object detector from a user-supplied ONNX file (onnxruntime, the ``onnx`` extra).

Two output layouts are read:

* YOLOv8/v11 export ``(1, 4 + C, N)``: centre x, centre y, width, height in input pixels,
  then C class scores (non-maximum suppression is done here);
* end-to-end export ``(1, N, 6)``: x0, y0, x1, y1, score, class (already suppressed).

The input is the RGB frame letterboxed to the model's square input, scaled to 0..1, NCHW.
Class names come from ``labels`` (a text file, one name per line) or the model's metadata
``names``; otherwise "class N". Each box's mask is the box minus people's masks, so the
3-D anchor is the median depth inside the box.
"""

from __future__ import annotations

import ast
import logging
from pathlib import Path

import numpy as np

from common.errors import ModelError
from common.optional import require
from services.perception.models.base import Intrinsics, ObjectDetection, clip_box

log = logging.getLogger(__name__)


def letterbox(rgb: np.ndarray, size: int) -> tuple[np.ndarray, float, tuple[int, int]]:
    """Resize keeping aspect into a size×size grey canvas: (image, scale, (pad_x, pad_y))."""
    import cv2

    h, w = rgb.shape[:2]
    scale = size / max(h, w)
    nw, nh = int(round(w * scale)), int(round(h * scale))
    canvas = np.full((size, size, 3), 114, dtype=np.uint8)
    px, py = (size - nw) // 2, (size - nh) // 2
    canvas[py : py + nh, px : px + nw] = cv2.resize(rgb, (nw, nh), interpolation=cv2.INTER_LINEAR)
    return canvas, scale, (px, py)


def decode_yolo(output: np.ndarray, min_score: float, iou: float) -> list[tuple[tuple[float, float, float, float], float, int]]:
    """Boxes (x0, y0, x1, y1) in input pixels, scores and classes from a (4 + C, N) array."""
    import cv2

    scores_all = output[4:]
    classes = scores_all.argmax(axis=0)
    scores = scores_all[classes, np.arange(output.shape[1])]
    keep = scores >= min_score
    cx, cy, bw, bh = output[:4, keep]
    boxes_xywh = np.stack([cx - bw / 2, cy - bh / 2, bw, bh], axis=1)
    idx = cv2.dnn.NMSBoxes(boxes_xywh.tolist(), scores[keep].tolist(), min_score, iou)
    out = []
    for i in np.asarray(idx).reshape(-1):
        x, y, w_, h_ = boxes_xywh[i]
        out.append(((float(x), float(y), float(x + w_), float(y + h_)), float(scores[keep][i]), int(classes[keep][i])))
    return out


def decode_end_to_end(output: np.ndarray, min_score: float) -> list[tuple[tuple[float, float, float, float], float, int]]:
    return [((float(r[0]), float(r[1]), float(r[2]), float(r[3])), float(r[4]), int(r[5])) for r in output if r[4] >= min_score]


class OnnxDetector:
    """A user's ONNX detector (YOLO-style); people's classes are skipped (faces handle people)."""

    name = "onnx"

    def __init__(
        self,
        model_path: str | None = None,
        labels: str | None = None,
        min_score: float = 0.4,
        iou: float = 0.5,
        skip_classes: tuple[str, ...] = ("person",),
        **_: object,
    ):
        if not model_path:
            raise ModelError("the onnx object detector needs a model file (perception.object_model)")
        if not Path(model_path).exists():
            raise ModelError(f"ONNX model {model_path} does not exist")
        self.model_path = model_path
        self.labels_path = labels
        self.min_score = min_score
        self.iou = iou
        self.skip_classes = set(skip_classes)
        self._session = None
        self._names: list[str] = []

    def _load(self):
        if self._session is None:
            ort = require("onnxruntime", "pip install 'rgs[onnx]' (onnxruntime)")
            try:
                self._session = ort.InferenceSession(self.model_path, providers=["CPUExecutionProvider"])
            except Exception as exc:  # onnxruntime raises its own untyped errors
                raise ModelError(f"cannot load ONNX model {self.model_path}: {exc}") from None
            self._names = self._read_names()
        return self._session

    def _read_names(self) -> list[str]:
        if self.labels_path:
            return [line.strip() for line in Path(self.labels_path).read_text().splitlines() if line.strip()]
        meta = self._session.get_modelmeta().custom_metadata_map.get("names")
        if meta:
            try:
                names = ast.literal_eval(meta)
                return [names[k] for k in sorted(names)] if isinstance(names, dict) else list(names)
            except (ValueError, SyntaxError):
                log.warning("ONNX metadata 'names' is not a literal; classes will be numbered")
        return []

    def class_name(self, cls: int) -> str:
        return self._names[cls] if 0 <= cls < len(self._names) else f"class {cls}"

    def detect(
        self, rgb: np.ndarray, depth_m: np.ndarray | None, camera: Intrinsics, exclude: np.ndarray | None
    ) -> list[ObjectDetection]:
        session = self._load()
        inp = session.get_inputs()[0]
        size = int(inp.shape[2]) if isinstance(inp.shape[2], int) else 640
        image, scale, (px, py) = letterbox(rgb, size)
        tensor = (image.astype(np.float32) / 255.0).transpose(2, 0, 1)[None]
        output = np.asarray(session.run(None, {inp.name: tensor})[0])[0]
        end_to_end = output.ndim == 2 and output.shape[1] == 6
        rows = decode_end_to_end(output, self.min_score) if end_to_end else decode_yolo(output, self.min_score, self.iou)
        return self._to_objects(rows, scale, (px, py), rgb.shape[:2], exclude)

    def _to_objects(self, rows, scale, pad, shape, exclude) -> list[ObjectDetection]:
        h, w = shape
        found = []
        for box, score, cls in rows:
            name = self.class_name(cls)
            if name in self.skip_classes:
                continue
            x0, y0, x1, y1 = ((box[0] - pad[0]) / scale, (box[1] - pad[1]) / scale, (box[2] - pad[0]) / scale, (box[3] - pad[1]) / scale)
            b = clip_box((x0, y0, x1, y1), w, h)
            if b[2] - b[0] < 2 or b[3] - b[1] < 2:
                continue
            mask = np.zeros((h, w), dtype=bool)
            mask[int(b[1]) : int(np.ceil(b[3])), int(b[0]) : int(np.ceil(b[2]))] = True
            if exclude is not None:
                mask &= ~exclude
            found.append(ObjectDetection(box=b, mask=mask, label=name, score=score))
        return found

    def close(self) -> None:
        self._session = None
