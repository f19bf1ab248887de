"""Robust 3-D anchors: the median of valid depth over a region, back-projected to the base frame.

Depth 0 (or NaN) is invalid and never used. The median ignores holes and the outliers at a
mask's border (background or foreground bleeding in); when too few pixels are valid the
anchor is missing (``None``, flagged ``depth_valid=False``), never a zero vector.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from common.geometry import PinholeCamera, backproject, transform_points
from services.perception.models.base import Box


@dataclass
class Anchor:
    """A 3-D anchor: ``point_base`` in metres in the base frame, None when depth was missing."""

    point_base: tuple[float, float, float] | None
    point_cam: tuple[float, float, float] | None
    depth_m: float | None
    valid_fraction: float

    @property
    def valid(self) -> bool:
        return self.point_base is not None


def robust_depth(
    depth_m: np.ndarray, region: np.ndarray, min_valid: int = 20, min_fraction: float = 0.1
) -> tuple[float | None, float]:
    """(median valid depth over ``region`` or None, fraction of valid pixels)."""
    values = depth_m[region]
    if values.size == 0:
        return None, 0.0
    valid = values[np.isfinite(values) & (values > 0)]
    fraction = valid.size / values.size
    if valid.size < min_valid or fraction < min_fraction:
        return None, fraction
    return float(np.median(valid)), fraction


def box_region(shape: tuple[int, int], box: Box, shrink: float = 0.0) -> np.ndarray:
    """Boolean mask of a box, shrunk by ``shrink`` of its size on every side."""
    h, w = shape
    x0, y0, x1, y1 = box
    dx, dy = (x1 - x0) * shrink, (y1 - y0) * shrink
    m = np.zeros((h, w), dtype=bool)
    m[max(0, int(y0 + dy)) : min(h, int(np.ceil(y1 - dy))), max(0, int(x0 + dx)) : min(w, int(np.ceil(x1 - dx)))] = True
    return m


def anchor(
    depth_m: np.ndarray | None, region: np.ndarray, point_2d: tuple[float, float], camera: PinholeCamera, **kw: float
) -> Anchor:
    """Back-project ``point_2d`` at the region's median valid depth, then T_base_cam to the base frame."""
    if depth_m is None:
        return Anchor(None, None, None, 0.0)
    z, fraction = robust_depth(depth_m, region, **kw)
    if z is None:
        return Anchor(None, None, None, fraction)
    p_cam = backproject(point_2d[0], point_2d[1], z, camera.fx, camera.fy, camera.cx, camera.cy)
    p_base = transform_points(camera.T_base_cam, p_cam)
    return Anchor(tuple(float(v) for v in p_base), tuple(float(v) for v in p_cam), z, fraction)


def face_region(shape: tuple[int, int], face_box: Box, person_mask: np.ndarray | None) -> np.ndarray:
    """The inner part of the face box (hair and background at its edges left out), on the person."""
    inner = box_region(shape, face_box, shrink=0.2)
    if person_mask is not None and np.count_nonzero(inner & person_mask) >= 0.5 * np.count_nonzero(inner):
        return inner & person_mask
    return inner


def upper_body_region(
    shape: tuple[int, int], head_box: Box, person_mask: np.ndarray | None, min_pixels: int = 30
) -> np.ndarray:
    """The head and the chest under it (twice the head's width, down to 2.5 head heights below
    it), on the person's mask where enough of the mask is there: the anchor of a person found
    by their body alone, and the region a person's mark is placed in."""
    x0, y0, x1, y1 = head_box
    hw, hh = x1 - x0, y1 - y0
    cx = (x0 + x1) / 2
    box = box_region(shape, (cx - hw, y0, cx + hw, y1 + 2.5 * hh))
    if person_mask is not None and np.count_nonzero(box & person_mask) >= min_pixels:
        return box & person_mask
    return box
