"""Optional object detector from a user-supplied ONNX file (onnxruntime, the ``onnx`` extra).

Two output layouts are read (the first output of the graph):

* YOLOv8/v11 export ``(1, 4 + C, N)``: centre x, centre y, width, height in input pixels,
  then C class scores; non-maximum suppression is done here, per class. When the model's
  metadata ``names`` lists C classes and the output has more rows (segmentation or pose
  exports append mask coefficients or keypoints), only the first 4 + C rows are read;
* end-to-end export ``(1, N, 6)``: x0, y0, x1, y1 (input pixels), score, class (already
  suppressed; rows under the score threshold are padding).

The input (the first input, NCHW, float32 or float16) is the RGB frame letterboxed to the
model's input size (grey 114 borders), scaled to 0..1. The size is the input's static
height and width, else the metadata ``imgsz``, else 640×640. Class names come from
``labels`` (a text file, one name per line, line i = class i) or the model's metadata
``names`` (the dict string Ultralytics writes, ``"{0: 'person', 1: 'bicycle'}"``);
otherwise "class N". Boxes are mapped back through the letterbox to the frame's pixels;
each box's mask is the box minus people's masks, so the 3-D anchor is the median depth
inside the box. A missing, unreadable or wrongly shaped model raises ModelError naming the
file and what is wrong.
"""

from __future__ import annotations

import ast
import logging
from pathlib import Path
from typing import Any

import numpy as np

from common.errors import ModelError
from common.geometry import PinholeCamera
from common.optional import require
from services.perception.models.base import Box, ObjectDetection, clip_box

log = logging.getLogger(__name__)

DEFAULT_SIZE = 640
INSTALL = "pip install 'rgs[onnx]' (onnxruntime)"
INPUT_TYPES = {"tensor(float)": np.float32, "tensor(float16)": np.float16}
Row = tuple[Box, float, int]  # box (x0, y0, x1, y1) in input pixels, score, class


def letterbox(rgb: np.ndarray, size: int | tuple[int, int]) -> tuple[np.ndarray, float, tuple[int, int]]:
    """Resize keeping aspect into a grey canvas of ``size`` (side, or (height, width)):
    (image, scale, (pad_x, pad_y)); a frame pixel p lands at p·scale + pad."""
    import cv2

    out_h, out_w = (size, size) if isinstance(size, int) else size
    h, w = rgb.shape[:2]
    scale = min(out_h / h, out_w / w)
    nw, nh = int(round(w * scale)), int(round(h * scale))
    canvas = np.full((out_h, out_w, 3), 114, dtype=np.uint8)
    px, py = (out_w - nw) // 2, (out_h - nh) // 2
    canvas[py : py + nh, px : px + nw] = cv2.resize(rgb, (nw, nh), interpolation=cv2.INTER_LINEAR)
    return canvas, scale, (px, py)


def decode_yolo(output: np.ndarray, min_score: float, iou: float, num_classes: int | None = None) -> list[Row]:
    """Rows from a (4 + C, N) array: best class per column, score threshold, per-class NMS.
    ``num_classes`` reads only the first 4 + C rows (extra rows are not class scores)."""
    import cv2

    scores_all = output[4 : 4 + num_classes] if num_classes else output[4:]
    classes = scores_all.argmax(axis=0)
    scores = scores_all[classes, np.arange(output.shape[1])]
    keep = np.isfinite(scores) & (scores >= min_score)
    if not keep.any():
        return []
    cx, cy, bw, bh = output[:4, keep].astype(np.float64)
    boxes_xywh = np.stack([cx - bw / 2, cy - bh / 2, bw, bh], axis=1)
    scores, classes = scores[keep], classes[keep]
    idx = cv2.dnn.NMSBoxesBatched(boxes_xywh.tolist(), scores.tolist(), classes.tolist(), min_score, iou)
    out = []
    for i in np.asarray(idx, dtype=int).reshape(-1):
        x, y, w_, h_ = boxes_xywh[i]
        out.append(((float(x), float(y), float(x + w_), float(y + h_)), float(scores[i]), int(classes[i])))
    return out


def decode_end_to_end(output: np.ndarray, min_score: float) -> list[Row]:
    """Rows from an (N, 6) array of x0, y0, x1, y1, score, class."""
    rows = output[np.isfinite(output).all(axis=1) & (output[:, 4] >= min_score)]
    return [((float(r[0]), float(r[1]), float(r[2]), float(r[3])), float(r[4]), int(r[5])) for r in rows]


def output_layout(shape: tuple[Any, ...]) -> str | None:
    """'end_to_end' for (1, N, 6), 'yolo' for (1, 4 + C, N) with C >= 1; None if it is
    neither. Unknown (dynamic) dimensions are strings or None and accepted."""
    if len(shape) != 3 or (shape[0] not in (1, None) and not isinstance(shape[0], str)):
        return None
    if shape[2] == 6:
        return "end_to_end"
    if not isinstance(shape[1], int) or shape[1] >= 5:
        return "yolo"
    return None


def parse_names(text: str) -> dict[int, str]:
    """Class names from a metadata string: a dict ``{0: 'person', ...}`` or a list."""
    names = ast.literal_eval(text)
    if isinstance(names, dict):
        return {int(k): str(v) for k, v in names.items()}
    if isinstance(names, (list, tuple)):
        return dict(enumerate(str(v) for v in names))
    raise ValueError(f"expected a dict or a list, got {type(names).__name__}")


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
            raise ModelError("the onnx object detector needs a model file (perception.object_model, --object-model)")
        if not Path(model_path).is_file():
            raise ModelError(f"ONNX model {model_path} does not exist")
        if labels and not Path(labels).is_file():
            raise ModelError(f"labels file {labels} (class names of ONNX model {model_path}) does not exist")
        self.model_path = model_path
        self.labels_path = labels
        self.min_score = min_score
        self.iou = iou
        self.skip_classes = set(skip_classes)
        self._session = None
        self._names: dict[int, str] = {}
        self._num_classes: int | None = None  # from metadata names: class rows of a YOLO output
        self._size = (DEFAULT_SIZE, DEFAULT_SIZE)
        self._dtype: type = np.float32

    # ------------------------------------------------------------------ loading
    def _load(self):
        """The onnxruntime session, made on first use; checks the input and output shapes."""
        if self._session is None:
            ort = require("onnxruntime", INSTALL)
            options = ort.SessionOptions()
            options.log_severity_level = 3  # errors only; warnings about the graph would flood the log
            try:
                session = ort.InferenceSession(
                    self.model_path, sess_options=options, providers=["CPUExecutionProvider"]
                )
            except Exception as exc:  # onnxruntime raises its own untyped errors
                raise ModelError(f"cannot load ONNX model {self.model_path}: {exc}") from None
            meta = session.get_modelmeta().custom_metadata_map
            self._check_io(session, meta)
            self._names = self._read_names(meta)
            self._session = session
            log.info(
                "ONNX detector %s: input %dx%d, %d class names",
                self.model_path,
                self._size[1],
                self._size[0],
                len(self._names),
            )
        return self._session

    def _check_io(self, session: Any, meta: dict[str, str]) -> None:
        inp, out = session.get_inputs()[0], session.get_outputs()[0]
        shape = list(inp.shape)
        if len(shape) != 4 or isinstance(shape[1], int) and shape[1] != 3:
            raise ModelError(
                f"ONNX model {self.model_path}: input {inp.name!r} has shape {shape}; expected (1, 3, H, W) NCHW RGB"
            )
        if inp.type not in INPUT_TYPES:
            raise ModelError(
                f"ONNX model {self.model_path}: input {inp.name!r} is {inp.type}; expected float or float16"
            )
        self._dtype = INPUT_TYPES[inp.type]
        if output_layout(tuple(out.shape)) is None:
            raise ModelError(self._shape_message(out.name, out.shape))
        self._size = self._input_size(shape, meta)

    def _input_size(self, shape: list[Any], meta: dict[str, str]) -> tuple[int, int]:
        """(height, width): static input dims, else metadata ``imgsz``, else 640×640."""
        if isinstance(shape[2], int) and isinstance(shape[3], int):
            return shape[2], shape[3]
        try:
            imgsz = ast.literal_eval(meta["imgsz"]) if "imgsz" in meta else DEFAULT_SIZE
            h, w = (imgsz, imgsz) if isinstance(imgsz, int) else (int(imgsz[0]), int(imgsz[-1]))
        except (ValueError, SyntaxError, TypeError, IndexError):
            log.warning(
                "ONNX model %s: metadata imgsz %r is not a size; using %d",
                self.model_path,
                meta.get("imgsz"),
                DEFAULT_SIZE,
            )
            h = w = DEFAULT_SIZE
        return h, w

    def _shape_message(self, name: str, shape: Any) -> str:
        return (
            f"ONNX model {self.model_path}: output {name!r} has shape {tuple(shape)}; expected (1, 4 + C, N) "
            "(YOLOv8/v11: box + C class scores per column) or (1, N, 6) (end-to-end: x0, y0, x1, y1, score, class)"
        )

    def _read_names(self, meta: dict[str, str]) -> dict[int, str]:
        if self.labels_path:
            lines = [line.strip() for line in Path(self.labels_path).read_text().splitlines()]
            while lines and not lines[-1]:
                lines.pop()
            return {i: name for i, name in enumerate(lines) if name}
        text = meta.get("names")
        if text:
            try:
                names = parse_names(text)
                self._num_classes = max(names) + 1 if names else None
                return names
            except (ValueError, SyntaxError, TypeError) as exc:
                log.warning(
                    "ONNX model %s: metadata 'names' is not readable (%s); classes will be numbered",
                    self.model_path,
                    exc,
                )
        return {}

    def class_name(self, cls: int) -> str:
        return self._names.get(cls, f"class {cls}")

    # ------------------------------------------------------------------ detection
    def detect(
        self, rgb: np.ndarray, depth_m: np.ndarray | None, camera: PinholeCamera, exclude: np.ndarray | None
    ) -> list[ObjectDetection]:
        session = self._load()
        inp = session.get_inputs()[0]
        image, scale, pad = letterbox(rgb, self._size)
        tensor = (image.astype(np.float32) / 255.0).transpose(2, 0, 1)[None].astype(self._dtype)
        output = np.asarray(session.run(None, {inp.name: tensor})[0], dtype=np.float32)
        layout = output_layout(output.shape)
        if layout is None:
            raise ModelError(self._shape_message(session.get_outputs()[0].name, output.shape))
        if layout == "end_to_end":
            rows = decode_end_to_end(output[0], self.min_score)
        else:
            rows = decode_yolo(output[0], self.min_score, self.iou, self._num_classes)
        return self._to_objects(rows, scale, pad, rgb.shape[:2], exclude)

    def _to_objects(
        self, rows: list[Row], scale: float, pad: tuple[int, int], shape: tuple[int, int], exclude: np.ndarray | None
    ) -> list[ObjectDetection]:
        """Rows in input pixels → detections in frame pixels (undoing the letterbox)."""
        h, w = shape
        found = []
        for box, score, cls in rows:
            name = self.class_name(cls)
            if name in self.skip_classes:
                continue
            x0, y0, x1, y1 = (
                (box[0] - pad[0]) / scale,
                (box[1] - pad[1]) / scale,
                (box[2] - pad[0]) / scale,
                (box[3] - pad[1]) / scale,
            )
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
