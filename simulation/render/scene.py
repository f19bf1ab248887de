"""Camera geometry and z-buffered compositing for the scenario renderer.

Everything is a plane seen through the robot's pinhole camera: the wall, the floor, the
table top, and one upright "billboard" per person or object carrying its photo. Depth is
the exact ray–plane intersection per pixel (Z along the optical axis, metres), so colour
and depth agree by construction. Arms are tapered capsules drawn with perspective-correct
depth. Frames: base frame REP-103; camera optical frame x right, y down, z forward.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from common.geometry import PinholeCamera, transform_points
from simulation.render.assets import Sprite


@dataclass
class RenderCamera(PinholeCamera):
    """The robot's pinhole camera with what rendering needs: per-pixel rays, plane depths."""

    _rays: np.ndarray | None = field(default=None, init=False, repr=False)

    @classmethod
    def from_robot(cls, robot: object, width: int | None = None, height: int | None = None) -> RenderCamera:
        """The robot model's camera, intrinsics scaled to ``width`` × ``height`` when given."""
        cam = robot.camera.pinhole(width, height)  # type: ignore[attr-defined]
        return cls(cam.width, cam.height, cam.fx, cam.fy, cam.cx, cam.cy, cam.T_base_cam, cam.depth_scale)

    @property
    def rays(self) -> np.ndarray:
        """(H, W, 3) optical-frame ray per pixel centre, scaled so that z = 1."""
        if self._rays is None:
            v, u = np.mgrid[0 : self.height, 0 : self.width].astype(np.float64)
            self._rays = np.stack([(u - self.cx) / self.fx, (v - self.cy) / self.fy, np.ones_like(u)], axis=-1)
        return self._rays

    def plane_depth(
        self, normal_base: np.ndarray, point_base: np.ndarray, rays: np.ndarray | None = None
    ) -> np.ndarray:
        """Z (m) where each pixel ray meets the plane through ``point_base`` with ``normal_base``.

        inf where the ray is parallel to the plane or meets it behind the camera.
        """
        R, t = self.T_base_cam[:3, :3], self.T_base_cam[:3, 3]
        n_o = R.T @ np.asarray(normal_base, dtype=np.float64)
        c_o = float(np.dot(normal_base, np.asarray(point_base, dtype=np.float64) - t))
        r = self.rays if rays is None else rays
        denom = r @ n_o
        with np.errstate(divide="ignore", invalid="ignore"):
            z = c_o / denom
        return np.where((np.abs(denom) > 1e-9) & (z > 1e-3), z, np.inf)

    def base_points(self, z: np.ndarray, rays: np.ndarray | None = None) -> np.ndarray:
        """Base-frame points of pixels with depth ``z`` (H, W) → (H, W, 3)."""
        r = self.rays if rays is None else rays
        return transform_points(self.T_base_cam, r * z[..., None])


@dataclass
class Canvas:
    """Colour (float RGB), depth (m, inf = nothing) and instance labels (0 = background)."""

    color: np.ndarray
    depth: np.ndarray
    labels: np.ndarray

    @classmethod
    def copy_of(cls, other: Canvas) -> Canvas:
        return cls(other.color.copy(), other.depth.copy(), other.labels.copy())

    def put(self, region: tuple[slice, slice], rgb: np.ndarray, alpha: np.ndarray, z: np.ndarray, label: int) -> None:
        """Alpha-blend ``rgb`` where ``alpha`` > 0 and ``z`` is nearer than what is there."""
        near = (z < self.depth[region]) & (alpha > 0.02)
        a = np.where(near, alpha, 0.0)[..., None]
        self.color[region] = self.color[region] * (1.0 - a) + rgb * a
        solid = near & (alpha >= 0.5)
        self.depth[region] = np.where(solid, z, self.depth[region])
        self.labels[region] = np.where(solid, label, self.labels[region])


def _clip_box(cam: RenderCamera, uv: np.ndarray, pad: int = 2) -> tuple[slice, slice] | None:
    u0, v0 = np.floor(uv.min(axis=0)).astype(int) - pad
    u1, v1 = np.ceil(uv.max(axis=0)).astype(int) + pad
    u0, v0, u1, v1 = max(u0, 0), max(v0, 0), min(u1, cam.width), min(v1, cam.height)
    if u0 >= u1 or v0 >= v1:
        return None
    return slice(v0, v1), slice(u0, u1)


@dataclass(frozen=True)
class Billboard:
    """An upright photo plane: ``origin`` (base, m) is where the sprite's anchor pixel sits;
    ``right`` is the unit base-frame direction of the sprite's +x (image right as seen from
    the camera), the sprite's +y runs along −z (down)."""

    sprite: Sprite
    origin: np.ndarray
    right: np.ndarray

    def corners(self) -> np.ndarray:
        """Base-frame 3-D corners of the sprite rectangle: TL, TR, BR, BL."""
        w, h = self.sprite.size_px
        ax, ay = self.sprite.anchor_px
        m = self.sprite.metres_per_px
        down = np.array([0.0, 0.0, -1.0])
        pts = [(0, 0), (w, 0), (w, h), (0, h)]
        return np.array([self.origin + (x - ax) * m * self.right + (y - ay) * m * down for x, y in pts])

    def point(self, px: tuple[float, float]) -> np.ndarray:
        """Base-frame point of a sprite pixel."""
        ax, ay = self.sprite.anchor_px
        m = self.sprite.metres_per_px
        return self.origin + (px[0] - ax) * m * self.right + (px[1] - ay) * m * np.array([0.0, 0.0, -1.0])


def draw_billboard(
    canvas: Canvas,
    cam: RenderCamera,
    board: Billboard,
    label: int,
    rgb: np.ndarray | None = None,
    alpha: np.ndarray | None = None,
) -> None:
    """Warp the sprite (or ``rgb``/``alpha`` of its size in its place) onto the image through
    the homography of its plane, z-tested."""
    import cv2

    corners = board.corners()
    uvz = cam.project(corners)
    if np.any(uvz[:, 2] <= 0.05):
        return  # partly behind the camera: not drawn
    region = _clip_box(cam, uvz[:, :2])
    if region is None:
        return
    w, h = board.sprite.size_px
    src = np.float32([(0, 0), (w, 0), (w, h), (0, h)])
    dst = np.float32(uvz[:, :2] - [region[1].start, region[0].start])
    H = cv2.getPerspectiveTransform(src, dst)
    size = (region[1].stop - region[1].start, region[0].stop - region[0].start)
    colour = cv2.warpPerspective(board.sprite.rgb if rgb is None else rgb, H, size, flags=cv2.INTER_LINEAR)
    alpha = cv2.warpPerspective(board.sprite.alpha if alpha is None else alpha, H, size, flags=cv2.INTER_LINEAR)
    normal = np.cross(board.right, [0.0, 0.0, 1.0])
    z = cam.plane_depth(normal, board.origin, cam.rays[region])
    canvas.put(region, colour.astype(np.float32), alpha, z, label)


def draw_capsule(
    canvas: Canvas,
    cam: RenderCamera,
    p0: np.ndarray,
    p1: np.ndarray,
    r0_m: float,
    r1_m: float,
    rgb: tuple[int, int, int],
    label: int,
    texture: np.ndarray | None = None,
    texture_m_per_px: float = 0.001,
) -> None:
    """A tapered limb from p0 to p1 (base, m), radii in metres, perspective-correct depth.

    With ``texture`` (an (h, w, 3) photo patch: rows along the limb, columns across it) the
    limb is covered with that patch, tiled along its length at ``texture_m_per_px``;
    otherwise it is the flat colour ``rgb``. Either way it is shaded like a cylinder.
    """
    a, b = cam.project(np.asarray(p0)), cam.project(np.asarray(p1))
    if a[2] <= 0.05 or b[2] <= 0.05:
        return
    ra, rb = r0_m * cam.fx / a[2], r1_m * cam.fx / b[2]
    rmax = max(ra, rb)
    region = _clip_box(cam, np.array([a[:2] - rmax, a[:2] + rmax, b[:2] - rmax, b[:2] + rmax]))
    if region is None:
        return
    vv, uu = np.mgrid[region[0], region[1]].astype(np.float64)
    d = b[:2] - a[:2]
    s = np.clip(((uu - a[0]) * d[0] + (vv - a[1]) * d[1]) / max(float(d @ d), 1e-9), 0.0, 1.0)
    du, dv = uu - (a[0] + s * d[0]), vv - (a[1] + s * d[1])
    dist = np.hypot(du, dv)
    radius = (1 - s) * ra + s * rb
    inside = dist < radius
    z = 1.0 / ((1 - s) / a[2] + s / b[2])
    z = np.where(
        inside, z - 0.7 * ((1 - s) * r0_m + s * r1_m) * np.sqrt(np.clip(1 - (dist / radius) ** 2, 0, 1)), np.inf
    )
    across = np.clip(dist / np.maximum(radius, 1e-6), 0, 1)
    shade = (1.0 - 0.35 * across**2)[..., None].astype(np.float32)
    if texture is None:
        colour = np.asarray(rgb, np.float32)[None, None] * shade
    else:
        import cv2

        side = np.sign(du * d[1] - dv * d[0])  # which side of the axis
        th, tw = texture.shape[:2]
        length_m = float(np.linalg.norm(np.asarray(p1) - np.asarray(p0)))
        col = ((side * across + 1.0) / 2.0 * (tw - 1)).astype(np.float32)
        row = np.mod(s * length_m / texture_m_per_px, th - 1).astype(np.float32)
        colour = (
            cv2.remap(texture, col, row, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT).astype(np.float32) * shade
        )
    canvas.put(region, colour, inside.astype(np.float32), z, label)


def background(
    cam: RenderCamera,
    table_z: float,
    table_x: tuple[float, float],
    table_half_width: float,
    wall_x: float,
    floor_z: float,
) -> Canvas:
    """Wall, floor and a wooden table top, textured in world coordinates (static)."""
    z_wall = cam.plane_depth(np.array([1.0, 0.0, 0.0]), np.array([wall_x, 0.0, 0.0]))
    z_floor = cam.plane_depth(np.array([0.0, 0.0, 1.0]), np.array([0.0, 0.0, floor_z]))
    z_table = cam.plane_depth(np.array([0.0, 0.0, 1.0]), np.array([0.0, 0.0, table_z]))
    p_table = cam.base_points(np.where(np.isfinite(z_table), z_table, 0.0))
    on_table = (
        np.isfinite(z_table)
        & (p_table[..., 0] >= table_x[0])
        & (p_table[..., 0] <= table_x[1])
        & (np.abs(p_table[..., 1]) <= table_half_width)
    )
    z_room = np.minimum(z_wall, z_floor)
    p_room = cam.base_points(np.where(np.isfinite(z_room), z_room, 0.0))
    wall = z_wall <= z_floor
    h, w = z_wall.shape
    color = np.empty((h, w, 3), np.float32)
    height = np.clip((p_room[..., 2] - floor_z) / 2.5, 0, 1)[..., None]
    color[:] = np.where(wall[..., None], (205, 195, 175) + 25 * height, (110, 105, 100))
    grain = 0.5 + 0.5 * np.sin(
        p_table[..., 1] * 90.0 + 2.5 * np.sin(p_table[..., 0] * 7.0) + 0.8 * np.sin(p_table[..., 1] * 13.0)
    )
    wood = np.stack([150 + 35 * grain, 95 + 25 * grain, 55 + 15 * grain], axis=-1)
    color = np.where(on_table[..., None], wood, color).astype(np.float32)
    depth = np.where(on_table, z_table, z_room)
    labels = np.where(on_table, 1, 0).astype(np.int16)
    return Canvas(color, depth, labels)
