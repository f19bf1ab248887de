"""Frame helpers for perception tests (real pixels as wire messages)."""

from __future__ import annotations

import cv2
import numpy as np

from common.messages import ColorFrame, DepthFrame


def jpeg(rgb: np.ndarray, quality: int = 90) -> bytes:
    ok, buf = cv2.imencode(".jpg", cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_JPEG_QUALITY, quality])
    assert ok
    return buf.tobytes()


def color_frame(rgb: np.ndarray, index: int, stamp_ns: int) -> ColorFrame:
    h, w = rgb.shape[:2]
    return ColorFrame(index=index, stamp_ns=stamp_ns, width=w, height=h, encoding="jpeg", data=jpeg(rgb))


def depth_frame(raw: np.ndarray, index: int, stamp_ns: int, scale: float = 0.001) -> DepthFrame:
    h, w = raw.shape
    return DepthFrame(
        index=index, stamp_ns=stamp_ns, width=w, height=h, depth_scale=scale, data=raw.astype("<u2").tobytes()
    )
