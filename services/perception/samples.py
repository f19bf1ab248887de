"""A sample RGB-D frame with consistent geometry, for ``rgs bench perception``, ``rgs perceive
--sample`` and tests: a real photograph of a person (scikit-image's astronaut) standing behind a
table on which coloured boxes stand, seen by the robot's camera.

Depth is ray-cast from the robot model's camera: a table plane, a back wall, axis-aligned
boxes on the table, and the person as a flat cut-out at a fixed distance. It is synthetic
but metrically exact, so anchors can be checked against ground truth.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from common.geometry import PinholeCamera, transform_points


@dataclass
class SampleBox:
    label: str
    colour_rgb: tuple[int, int, int]
    centre_base: tuple[float, float, float]  # centre of the box's footprint on the table, metres
    size_m: tuple[float, float, float]  # extent along base x, y, z


@dataclass
class SampleScene:
    rgb: np.ndarray  # (H, W, 3) uint8
    depth_raw: np.ndarray  # (H, W) uint16, metres = raw·depth_scale, 0 invalid
    depth_scale: float
    camera: PinholeCamera
    person_box_px: tuple[int, int, int, int]  # where the photo was pasted
    person_depth_m: float
    boxes: list[SampleBox] = field(default_factory=list)


TABLE_Z = -0.30  # table top height in the base frame (m)
WALL_X = 2.6


def default_camera(width: int = 640, height: int = 480) -> PinholeCamera:
    """The robot model's camera (deploy/robots/head.yaml), scaled to ``width``×``height``."""
    from common.robot import load_robot

    return load_robot("head").camera.pinhole(width, height)


def default_boxes() -> list[SampleBox]:
    return [
        SampleBox("red box", (200, 30, 35), (0.75, 0.28, TABLE_Z), (0.08, 0.08, 0.10)),
        SampleBox("blue box", (30, 70, 200), (0.70, -0.30, TABLE_Z), (0.10, 0.12, 0.06)),
        SampleBox("green box", (40, 160, 60), (0.90, 0.02, TABLE_Z), (0.07, 0.07, 0.12)),
    ]


def _rays(camera: PinholeCamera) -> tuple[np.ndarray, np.ndarray]:
    """Ray origin (3,) and unit directions (H, W, 3) of every pixel, base frame."""
    u = np.arange(camera.width, dtype=np.float64)[None, :]
    v = np.arange(camera.height, dtype=np.float64)[:, None]
    d_cam = np.stack(
        np.broadcast_arrays((u - camera.cx) / camera.fx, (v - camera.cy) / camera.fy, np.ones_like(u * v)), axis=-1
    )
    d_base = d_cam @ camera.T_base_cam[:3, :3].T
    return camera.T_base_cam[:3, 3].copy(), d_base


def _hit_box(origin: np.ndarray, dirs: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """Ray parameter t of the first hit with an axis-aligned box (inf where missed)."""
    with np.errstate(divide="ignore", invalid="ignore"):
        t1 = (lo - origin) / dirs
        t2 = (hi - origin) / dirs
    tmin = np.nanmax(np.minimum(t1, t2), axis=-1)
    tmax = np.nanmin(np.maximum(t1, t2), axis=-1)
    hit = (tmax >= np.maximum(tmin, 0)) & (tmax > 0)
    return np.where(hit, np.maximum(tmin, 0), np.inf)


def _shade(colour: tuple[int, int, int], normal_z: np.ndarray) -> np.ndarray:
    light = 0.75 + 0.25 * normal_z[..., None]
    return np.clip(np.array(colour, dtype=np.float64) * light, 0, 255)


def astronaut_silhouette(side: int) -> np.ndarray:
    """Hand-drawn outline of the person in scikit-image's astronaut photo (head and torso),
    as a boolean mask of a side×side resize of the photo; the photo's backdrop is left out."""
    import cv2

    k = side / 512.0
    mask = np.zeros((side, side), dtype=np.uint8)
    cv2.ellipse(mask, (int(226 * k), int(100 * k)), (int(78 * k), int(88 * k)), 0, 0, 360, 1, -1)
    torso = np.array([(175, 170), (280, 170), (300, 230), (370, 280), (400, 512), (110, 512), (130, 300), (150, 240)])
    cv2.fillPoly(mask, [np.round(torso * k).astype(np.int32)], 1)
    return mask.astype(bool)


def render_sample(
    width: int = 640,
    height: int = 480,
    person_depth_m: float = 1.3,
    boxes: list[SampleBox] | None = None,
    seed: int = 0,
    noise_m: float = 0.002,
    person: bool = True,
) -> SampleScene:
    """The sample frame: colour, aligned depth (mm), intrinsics and ground truth (``person``
    False leaves the table scene empty of people)."""
    import cv2
    from skimage import data

    camera = default_camera(width, height)
    boxes = default_boxes() if boxes is None else boxes
    rng = np.random.default_rng(seed)
    origin, dirs = _rays(camera)
    # background: wall everywhere, table top where the ray meets it first
    t_wall = (WALL_X - origin[0]) / dirs[..., 0]
    t_wall = np.where(t_wall > 0, t_wall, np.inf)
    t_table = np.where(dirs[..., 2] < 0, (TABLE_Z - origin[2]) / np.minimum(dirs[..., 2], -1e-12), np.inf)
    table_pts = origin + dirs * np.where(np.isfinite(t_table), t_table, 0.0)[..., None]
    on_table = (
        (t_table < t_wall) & (table_pts[..., 0] > 0.25) & (table_pts[..., 0] < 1.6) & (np.abs(table_pts[..., 1]) < 0.9)
    )
    t = np.where(on_table, t_table, t_wall)
    rgb = np.empty((height, width, 3), dtype=np.float64)
    rgb[:] = (200, 196, 186)  # wall
    rgb[on_table] = (150, 118, 80)  # wooden table
    texture = rng.normal(0, 6, size=(height, width, 1))
    rgb += texture
    for box in boxes:
        c = np.array(box.centre_base)
        half = np.array(box.size_m) / 2
        lo, hi = c - [half[0], half[1], 0], c + [half[0], half[1], 2 * half[2]]
        t_box = _hit_box(origin, dirs, lo, hi)
        nearer = t_box < t
        hit_pts = origin + dirs * np.where(np.isfinite(t_box), t_box, 0.0)[..., None]
        top = np.abs(hit_pts[..., 2] - hi[2]) < 1e-3
        rgb[nearer] = _shade(box.colour_rgb, top.astype(np.float64))[nearer] + texture[nearer]
        t = np.where(nearer, t_box, t)
    # optical-frame depth of every hit
    pts = origin + dirs * t[..., None]
    cam_pts = transform_points(np.linalg.inv(camera.T_base_cam), pts)
    z = cam_pts[..., 2]
    # the person: a photograph pasted as a flat cut-out at person_depth_m, standing behind the table
    photo = data.astronaut()
    side = int(round(height * 0.62))
    photo = cv2.resize(photo, (side, side), interpolation=cv2.INTER_AREA)
    silhouette = astronaut_silhouette(side)
    x0 = int(width * 0.5 - side * 0.45)
    y0 = int(height * 0.02)
    x1, y1 = min(width, x0 + side), min(height, y0 + side)
    region = (slice(y0, y1), slice(x0, x1))
    behind = (z[region] > person_depth_m) & silhouette[: y1 - y0, : x1 - x0] & person
    patch = rgb[region]
    patch[behind] = photo[: y1 - y0, : x1 - x0][behind]
    z_patch = z[region]
    z_patch[behind] = person_depth_m
    z = z + rng.normal(0, noise_m, size=z.shape)
    scale = 0.001
    depth_raw = np.clip(np.round(z / scale), 0, 65535).astype(np.uint16)
    depth_raw[~np.isfinite(z)] = 0
    return SampleScene(
        np.clip(rgb, 0, 255).astype(np.uint8), depth_raw, scale, camera, (x0, y0, x1, y1), person_depth_m, boxes
    )
