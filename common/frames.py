"""Pixels out of the sensor messages: the one decoder of ColorFrame and DepthFrame.

Every decoder checks the header against the payload and raises RejectedInput naming the frame
and what is wrong, so a receiver logs one line and drops the frame. Depth travels as uint16
(0 = invalid) with ``depth_scale`` metres per unit: raw little-endian rows, or a lossless 16-bit
PNG where the link is narrow (about a third of the bytes on a real scene).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from common.errors import RejectedInput
from common.messages import ColorFrame, DepthFrame


def decode_color(frame: ColorFrame) -> NDArray[np.uint8]:
    """RGB uint8 (H, W, 3) of a colour frame (jpeg, png, rgb8 or bgr8)."""
    import cv2

    if not frame.data:
        raise RejectedInput(f"colour frame {frame.index} is empty")
    if frame.encoding in ("jpeg", "png"):
        bgr = cv2.imdecode(np.frombuffer(frame.data, np.uint8), cv2.IMREAD_COLOR)
        if bgr is None:
            raise RejectedInput(f"colour frame {frame.index}: {frame.encoding} data does not decode")
        rgb = np.asarray(cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB), dtype=np.uint8)
    else:
        expected = frame.width * frame.height * 3
        if len(frame.data) != expected:
            raise RejectedInput(
                f"colour frame {frame.index}: {len(frame.data)} bytes, "
                f"{frame.width}x{frame.height} {frame.encoding} needs {expected}"
            )
        raw = np.frombuffer(frame.data, np.uint8).reshape(frame.height, frame.width, 3)
        rgb = raw[..., ::-1].copy() if frame.encoding == "bgr8" else raw.copy()
    if rgb.shape[:2] != (frame.height, frame.width):
        raise RejectedInput(
            f"colour frame {frame.index}: decodes to {rgb.shape[1]}x{rgb.shape[0]}, "
            f"header says {frame.width}x{frame.height}"
        )
    return rgb


def decode_depth(frame: DepthFrame) -> NDArray[np.uint16]:
    """uint16 depth (H, W) of a depth frame, 0 = invalid; metres = value · ``frame.depth_scale``."""
    if frame.encoding == "png16":
        return _decode_png16(frame)
    expected = frame.width * frame.height * 2
    if len(frame.data) != expected:
        raise RejectedInput(
            f"depth frame {frame.index}: {len(frame.data)} bytes, {frame.width}x{frame.height} uint16 needs {expected}"
        )
    return np.frombuffer(frame.data, dtype="<u2").reshape(frame.height, frame.width)


def _decode_png16(frame: DepthFrame) -> NDArray[np.uint16]:
    import cv2

    depth = cv2.imdecode(np.frombuffer(frame.data, np.uint8), cv2.IMREAD_UNCHANGED) if frame.data else None
    if depth is None:
        raise RejectedInput(f"depth frame {frame.index}: png16 data does not decode")
    if depth.dtype != np.uint16 or depth.shape != (frame.height, frame.width):
        raise RejectedInput(
            f"depth frame {frame.index}: png16 decodes to {depth.dtype} {depth.shape[1::-1]}, "
            f"header says uint16 {frame.width}x{frame.height}"
        )
    return np.asarray(depth, dtype=np.uint16)


def encode_depth(depth: NDArray[np.uint16], encoding: str) -> bytes:
    """The payload of a DepthFrame holding ``depth`` (H, W uint16) in ``encoding`` (raw16 | png16)."""
    if encoding == "raw16":
        return np.ascontiguousarray(depth).astype("<u2").tobytes()
    if encoding != "png16":
        raise ValueError(f"depth encoding {encoding!r}: expected raw16 or png16")
    import cv2

    # compression level 1: most of the size gain of PNG for a fraction of the encoder's time
    ok, buf = cv2.imencode(".png", np.ascontiguousarray(depth, dtype=np.uint16), [cv2.IMWRITE_PNG_COMPRESSION, 1])
    if not ok:
        raise ValueError("png16 depth encoding failed")
    return bytes(buf.tobytes())


def decimate_depth(depth: NDArray[np.uint16], factor: int) -> NDArray[np.uint16]:
    """Depth shrunk ``factor`` times each way, as a sensor's decimation filter does: each block's
    median valid value (0 where the whole block is invalid), a measured value, never a blend
    across an edge. Trailing rows/columns that do not fill a block are cut."""
    if factor == 1:
        return depth
    h, w = depth.shape[0] // factor, depth.shape[1] // factor
    blocks = depth[: h * factor, : w * factor].reshape(h, factor, w, factor).transpose(0, 2, 1, 3).reshape(h, w, -1)
    ordered = np.sort(blocks, axis=2)  # zeros (invalid) first
    valid = np.count_nonzero(ordered, axis=2)
    middle = np.minimum(ordered.shape[2] - valid + np.maximum(valid - 1, 0) // 2, ordered.shape[2] - 1)
    out = np.take_along_axis(ordered, middle[..., None], axis=2)[..., 0]
    return np.where(valid > 0, out, 0).astype(np.uint16)


def depth_at_color_size(raw: NDArray[np.uint16], width: int, height: int) -> NDArray[np.uint16]:
    """Depth (H, W) for a colour image of ``width``×``height``: as is, or, when it was decimated by
    an integer factor, each value repeated over its block. RejectedInput for any other size."""
    h, w = raw.shape
    if (w, h) == (width, height):
        return raw
    factor = width // w if w else 0
    if factor < 2 or not (0 <= width - w * factor < factor and 0 <= height - h * factor < factor):
        raise RejectedInput(f"depth is {w}x{h}, colour is {width}x{height}: not an integer decimation of it")
    up = np.repeat(np.repeat(raw, factor, axis=0), factor, axis=1)
    out = np.zeros((height, width), np.uint16)  # a cut border stays invalid
    out[: up.shape[0], : up.shape[1]] = up
    return out


def depth_to_metres(raw: NDArray[np.uint16], depth_scale: float) -> NDArray[np.float32]:
    """uint16 depth (0 = invalid) → float32 metres with NaN where invalid."""
    metres = raw.astype(np.float32) * np.float32(depth_scale)
    metres[raw == 0] = np.nan
    return metres
