"""Objects on the table, from depth: RANSAC plane fit, then connected components above it.

No general object detector ships inside a wheel, so objects are found geometrically: the
largest near-horizontal plane in the base frame (the table) is fitted with RANSAC on a
subsampled point cloud; pixels standing ``min_height_m``..``max_height_m`` above it, inside
the table's footprint and outside people's masks, form connected components (cut at depth
jumps, so touching things at different distances stay apart); each component
is one object if its lowest part rests on the table (within ``max_float_m``) and it is no
larger than ``max_size_m``; things of different colours touching at the same distance are
split by colour first (``colour_parts``); it is named by its median colour and its size
("small red object"). The work runs on every ``work_step``-th pixel; masks are brought back to
full resolution. The VLM can name objects better from the marked image.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from common.geometry import PinholeCamera
from services.perception.models.base import ObjectDetection, mask_box


class ObjectDetector(Protocol):
    name: str

    def detect(
        self, rgb: np.ndarray, depth_m: np.ndarray | None, camera: PinholeCamera, exclude: np.ndarray | None
    ) -> list[ObjectDetection]:
        """Objects in the frame; ``depth_m`` is metres with NaN where invalid (None: no depth)."""
        ...


# --------------------------------------------------------------------------- colour names

# (name, upper hue bound) on OpenCV's 0..180 hue scale, for saturated colours
_HUES = (
    ("red", 8),
    ("orange", 20),
    ("yellow", 34),
    ("green", 85),
    ("cyan", 100),
    ("blue", 130),
    ("purple", 150),
    ("pink", 170),
    ("red", 181),
)


def _colour_words(hue: np.ndarray, sat: np.ndarray, val: np.ndarray) -> np.ndarray:
    """Colour words for HSV values (OpenCV scales), element-wise."""
    bounds = np.array([bound for _, bound in _HUES])
    by_hue = np.array([name for name, _ in _HUES])[np.searchsorted(bounds, hue, side="right")]
    chromatic = np.where((hue < 25) & (val < 150), "brown", by_hue)
    grey = np.where(val > 190, "white", "grey")
    return np.where(val < 50, "black", np.where(sat < 60, grey, chromatic))


def _hsv(rgb_pixels: np.ndarray) -> np.ndarray:
    import cv2

    return cv2.cvtColor(rgb_pixels.reshape(-1, 1, 3).astype(np.uint8), cv2.COLOR_RGB2HSV).reshape(-1, 3)


def colour_name(rgb_pixels: np.ndarray) -> str:
    """A plain colour word for a set of RGB pixels (N, 3) uint8: median in HSV."""
    if len(rgb_pixels) == 0:
        return "unknown"
    hsv = _hsv(rgb_pixels)
    sat = float(np.median(hsv[:, 1]))
    val = float(np.median(hsv[:, 2]))
    saturated = hsv[hsv[:, 1] >= 60]
    # hue is circular: rotate so that red does not split across 0/180 before the median
    hue = float((np.median((saturated[:, 0].astype(np.int32) + 12) % 180) - 12) % 180) if len(saturated) else 0.0
    return str(_colour_words(np.array([hue]), np.array([sat]), np.array([val]))[0])


def pixel_colours(rgb_pixels: np.ndarray) -> np.ndarray:
    """The colour word of each of the RGB pixels (N, 3) uint8 (``colour_name``'s words)."""
    hsv = _hsv(rgb_pixels).astype(np.int32)
    return _colour_words(hsv[:, 0], hsv[:, 1], hsv[:, 2])


def colour_parts(rgb: np.ndarray, mask: np.ndarray, min_share: float = 0.25, coherent: float = 0.8) -> list[np.ndarray]:
    """``mask`` split where it is things of different colours side by side (touching at the
    same distance, so no depth jump parts them): each colour word with at least ``min_share``
    of its pixels whose pixels mostly (``coherent``) form one connected piece is a part, and
    every pixel goes to the nearest part. A thing of one colour, or with speckled or scattered
    colours (texture, print, shading spread over it), stays whole; a thing made of two large
    patches of different colour is split (a limit of finding objects without a detector)."""
    import cv2

    words = pixel_colours(rgb[mask])
    names, counts = np.unique(words, return_counts=True)
    major = [(names[i], counts[i]) for i in np.argsort(-counts) if counts[i] >= min_share * len(words)]
    if len(major) < 2:
        return [mask]
    pieces = []
    for name, count in major:
        of_colour = np.zeros(mask.shape, np.uint8)
        of_colour[mask] = words == name
        of_colour = cv2.morphologyEx(of_colour, cv2.MORPH_OPEN, np.ones((3, 3), np.uint8))
        n, labels, stats, _ = cv2.connectedComponentsWithStats(of_colour, connectivity=8)
        if n < 2:
            return [mask]
        biggest = 1 + int(np.argmax(stats[1:, cv2.CC_STAT_AREA]))
        if stats[biggest, cv2.CC_STAT_AREA] < coherent * count:
            return [mask]
        pieces.append(labels == biggest)
    distances = [cv2.distanceTransform((~piece).astype(np.uint8), cv2.DIST_L2, 3) for piece in pieces]
    nearest = np.argmin(np.stack(distances), axis=0)
    return [mask & (nearest == k) for k in range(len(pieces))]


def size_word(size_m: float | None) -> str:
    if size_m is None:
        return ""
    return "small" if size_m < 0.08 else "large" if size_m > 0.20 else "medium"


def object_label(colour: str, size_m: float | None) -> str:
    return " ".join(w for w in (size_word(size_m), colour, "object") if w)


# --------------------------------------------------------------------------- plane fit


@dataclass
class Plane:
    """n·p = d in the base frame, with n pointing up (+z side is 'above')."""

    normal: np.ndarray
    offset: float
    inliers: int

    def height(self, points: np.ndarray) -> np.ndarray:
        return points @ self.normal - self.offset


def fit_horizontal_plane(
    points: np.ndarray,
    rng: np.random.Generator,
    iterations: int = 120,
    tolerance_m: float = 0.012,
    max_tilt_deg: float = 20.0,
    min_inliers: int = 200,
) -> Plane | None:
    """RANSAC for the plane with most inliers whose normal is within ``max_tilt_deg`` of base +z."""
    if len(points) < max(3, min_inliers):
        return None
    cos_tilt = math.cos(math.radians(max_tilt_deg))
    best: tuple[int, np.ndarray, float] | None = None
    picks = rng.integers(0, len(points), size=(iterations, 3))
    normals = np.cross(points[picks[:, 1]] - points[picks[:, 0]], points[picks[:, 2]] - points[picks[:, 0]])
    norms = np.linalg.norm(normals, axis=1)
    for (i, _, _), n, norm in zip(picks, normals, norms):
        if norm < 1e-9:
            continue
        n = n / norm
        if n[2] < 0:
            n = -n
        if n[2] < cos_tilt:
            continue
        d = float(n @ points[i])
        count = int(np.count_nonzero(np.abs(points @ n - d) < tolerance_m))
        if best is None or count > best[0]:
            best = (count, n, d)
    if best is None or best[0] < min_inliers:
        return None
    return _refine(points, best[1], best[2], tolerance_m)


def table_plane(points: np.ndarray, rng: np.random.Generator, planes: int = 3, min_share: float = 0.2) -> Plane | None:
    """The table: of up to ``planes`` near-horizontal planes found one after another (each
    fit without the points near the ones before), the highest with at least ``min_share`` of
    the inliers of the largest. From a head above a table the floor often fills more of the
    view than the table top, seen at a grazing angle; objects stand on the table."""
    found: list[Plane] = []
    rest = points
    for _ in range(planes):
        plane = fit_horizontal_plane(rest, rng)
        if plane is None:
            break
        found.append(plane)
        rest = rest[np.abs(plane.height(rest)) > 0.03]
    if not found:
        return None
    most = max(p.inliers for p in found)
    return max((p for p in found if p.inliers >= min_share * most), key=lambda p: p.offset)


def _refine(points: np.ndarray, n: np.ndarray, d: float, tolerance_m: float) -> Plane:
    """Least-squares plane through the inliers (SVD), normal kept pointing up."""
    inl = points[np.abs(points @ n - d) < tolerance_m]
    centroid = inl.mean(axis=0)
    _, _, vt = np.linalg.svd(inl - centroid, full_matrices=False)
    normal = vt[-1] if vt[-1][2] >= 0 else -vt[-1]
    return Plane(normal, float(normal @ centroid), len(inl))


# --------------------------------------------------------------------------- detector


def base_points(depth_m: np.ndarray, camera: PinholeCamera, step: int = 1) -> np.ndarray:
    """Base-frame points (H/step, W/step, 3) of every ``step``-th pixel (NaN where depth is invalid)."""
    h, w = depth_m.shape
    u = np.arange(0, w, step, dtype=np.float32)[None, :]
    v = np.arange(0, h, step, dtype=np.float32)[:, None]
    z = depth_m[::step, ::step].astype(np.float32)
    cam = np.stack(np.broadcast_arrays((u - camera.cx) * z / camera.fx, (v - camera.cy) * z / camera.fy, z), axis=-1)
    T = camera.T_base_cam.astype(np.float32)
    return cam @ T[:3, :3].T + T[:3, 3]


def upsample_mask(mask: np.ndarray, step: int, shape: tuple[int, int]) -> np.ndarray:
    """A mask computed on every ``step``-th pixel, back at full resolution (cropped to ``shape``)."""
    full = np.repeat(np.repeat(mask, step, axis=0), step, axis=1)
    return full[: shape[0], : shape[1]]


def depth_edges(z: np.ndarray, jump_m: float = 0.03, relative: float = 0.04) -> np.ndarray:
    """Pixels next to a depth jump (> ``jump_m`` or ``relative``·depth): they split touching
    things at different distances (a box in front of a person) into separate components."""
    with np.errstate(invalid="ignore"):
        limit = np.maximum(jump_m, relative * np.nan_to_num(z, nan=0.0))
        edges = np.zeros(z.shape, dtype=bool)
        dx = np.abs(np.diff(z, axis=1)) > limit[:, 1:]
        dy = np.abs(np.diff(z, axis=0)) > limit[1:, :]
        edges[:, 1:] |= dx
        edges[:, :-1] |= dx
        edges[1:, :] |= dy
        edges[:-1, :] |= dy
    return edges


class DepthObjectDetector:
    """Things standing on the table plane, as connected components of the depth image."""

    name = "depth"

    def __init__(
        self,
        min_height_m: float = 0.015,
        max_height_m: float = 0.45,
        max_size_m: float = 0.45,
        min_area_px: int = 120,
        max_float_m: float = 0.04,
        stride: int = 4,
        work_step: int = 2,
        colour_split: bool = True,
        seed: int = 0,
        **_: object,
    ):
        self.min_height_m = min_height_m
        self.max_height_m = max_height_m
        self.max_size_m = max_size_m
        self.min_area_px = min_area_px
        self.max_float_m = max_float_m
        self.stride = stride
        self.work_step = work_step
        self.colour_split = colour_split
        self.rng = np.random.default_rng(seed)
        self.last_plane: Plane | None = None

    def detect(
        self, rgb: np.ndarray, depth_m: np.ndarray | None, camera: PinholeCamera, exclude: np.ndarray | None
    ) -> list[ObjectDetection]:
        if depth_m is None:
            return []
        step = self.work_step
        pts = base_points(depth_m, camera, step)
        sample = pts[:: self.stride // step or 1, :: self.stride // step or 1].reshape(-1, 3)
        sample = sample[np.isfinite(sample).all(axis=1)]
        plane = table_plane(sample, self.rng)
        self.last_plane = plane
        if plane is None:
            return []
        above = self._above(pts, plane, sample) & ~depth_edges(depth_m[::step, ::step])
        if exclude is not None:
            above &= ~self._dilate(exclude[::step, ::step])
        return [obj for obj in self._components(rgb, pts, above, plane) if obj is not None]

    def _above(self, pts: np.ndarray, plane: Plane, sample: np.ndarray) -> np.ndarray:
        """Pixels above the plane and over the table's footprint.

        The footprint is the x-y extent of the largest connected patch of plane pixels, so a
        band of a far wall or floor that happens to cross the plane's height is not table.
        """
        import cv2

        with np.errstate(invalid="ignore"):
            height = plane.height(pts)
            on_plane = np.abs(height) < 0.012
            n, labels, stats, _ = cv2.connectedComponentsWithStats(on_plane.astype(np.uint8), connectivity=8)
            if n < 2:
                return np.zeros(height.shape, dtype=bool)
            table = labels == 1 + int(np.argmax(stats[1:, cv2.CC_STAT_AREA]))
            xy_table = pts[table][:, :2]
            lo = np.percentile(xy_table, 0.5, axis=0) - 0.04
            hi = np.percentile(xy_table, 99.5, axis=0) + 0.04
            xy = pts[..., :2]
            over = np.all((xy >= lo) & (xy <= hi), axis=-1)
            return (height > self.min_height_m) & (height < self.max_height_m) & over

    @staticmethod
    def _dilate(mask: np.ndarray, px: int = 5) -> np.ndarray:
        import cv2

        return cv2.dilate(mask.astype(np.uint8), np.ones((px, px), np.uint8)) > 0

    def _components(self, rgb: np.ndarray, pts: np.ndarray, above: np.ndarray, plane: Plane):
        import cv2

        clean = cv2.morphologyEx(above.astype(np.uint8), cv2.MORPH_OPEN, np.ones((3, 3), np.uint8))
        n, labels, stats, _ = cv2.connectedComponentsWithStats(clean, connectivity=8)
        min_area = self.min_area_px / (self.work_step**2)
        small_rgb = rgb[:: self.work_step, :: self.work_step]
        for label in range(1, n):
            if stats[label, cv2.CC_STAT_AREA] < min_area:
                continue
            x, y, w, h = (int(v) for v in stats[label, :4])
            local = labels[y : y + h, x : x + w] == label
            parts = colour_parts(small_rgb[y : y + h, x : x + w], local) if self.colour_split else [local]
            for part in parts:
                if np.count_nonzero(part) >= min_area:
                    yield self._object(rgb, pts, part, (x, y, w, h), plane)

    def _object(self, rgb, pts, local, rect, plane: Plane) -> ObjectDetection | None:
        """One component (``local``: its mask in ``rect``, work resolution) as an object, or None
        if it is not one."""
        x, y, w, h = rect
        p = pts[y : y + h, x : x + w][local]
        p = p[np.isfinite(p).all(axis=1)]
        if len(p) < 10:
            return None
        heights = plane.height(p)
        if np.percentile(heights, 5) > self.max_float_m:
            return None  # floats above the table: not standing on it (e.g. a part of a person)
        extent = np.percentile(p, 95, axis=0) - np.percentile(p, 5, axis=0)
        size_m = float(extent.max())
        if size_m > self.max_size_m:
            return None
        step = self.work_step
        mask = np.zeros(rgb.shape[:2], dtype=bool)
        sub = upsample_mask(
            local, step, (min(h * step, rgb.shape[0] - y * step), min(w * step, rgb.shape[1] - x * step))
        )
        mask[y * step : y * step + sub.shape[0], x * step : x * step + sub.shape[1]] = sub
        box = mask_box(mask)
        colour = colour_name(rgb[y * step : y * step + sub.shape[0], x * step : x * step + sub.shape[1]][sub][::4])
        return ObjectDetection(box=box, mask=mask, label=object_label(colour, size_m), colour=colour, size_m=size_m)

    def close(self) -> None:
        pass


def _onnx_factory(**kwargs: object) -> ObjectDetector:
    from services.perception.models.onnx_detector import OnnxDetector

    return OnnxDetector(**kwargs)  # type: ignore[arg-type]


OBJECT_DETECTORS: dict[str, Callable[..., ObjectDetector]] = {
    "depth": DepthObjectDetector,
    "onnx": _onnx_factory,
}
