"""Pixels out of the sensor messages: the one decoder of ColorFrame and DepthFrame.

Every decoder checks the header against the payload and raises RejectedInput naming the frame
and what is wrong, so a receiver logs one line and drops the frame. Depth travels as
little-endian uint16 (0 = invalid) with ``depth_scale`` metres per unit.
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
    expected = frame.width * frame.height * 2
    if len(frame.data) != expected:
        raise RejectedInput(
            f"depth frame {frame.index}: {len(frame.data)} bytes, {frame.width}x{frame.height} uint16 needs {expected}"
        )
    return np.frombuffer(frame.data, dtype="<u2").reshape(frame.height, frame.width)


def depth_to_metres(raw: NDArray[np.uint16], depth_scale: float) -> NDArray[np.float32]:
    """uint16 depth (0 = invalid) → float32 metres with NaN where invalid."""
    metres = raw.astype(np.float32) * np.float32(depth_scale)
    metres[raw == 0] = np.nan
    return metres
