"""Geometry and conventions used by every service (numpy, float64).

Conventions, stated once:

* Base frame REP-103: x forward, y left, z up; origin at the head's rotation centre.
* Head pose (yaw, pitch, roll): R_head = Rz(yaw) · Ry(pitch) · Rx(roll) (intrinsic Z-Y-X).
* Eye pose (yaw, pitch) relative to the head: R_eye = Rz(yaw) · Ry(pitch); the gaze ray is
  the x axis of R_head · R_eye, starting at the eyes' (cyclopean) centre, which sits at
  R_head · eye_offset from the head's rotation centre.
* **Sign of pitch**: a positive pitch is a right-handed rotation about +y, which turns the
  x axis (the nose, the gaze) DOWN. Positive yaw turns left; positive roll is about +x (forward):
  the left ear goes up and the top of the head tilts right.
* Increments are joint-space additions: θ_final = θ + Δθ.
* Camera optical frame: x right, y down, z forward. Pixel (u, v) with depth Z back-projects to
  ((u − cx)·Z/fx, (v − cy)·Z/fy, Z); T_base_cam maps optical-frame points to the base frame.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from typing import Any, cast

import numpy as np
from numpy.typing import NDArray

Floats = NDArray[np.float64]
ArrayLike = Sequence[float] | NDArray[np.floating[Any]]

# Rotation taking optical-frame vectors (x right, y down, z forward) to body axes
# (x forward, y left, z up): rows [0 0 1; -1 0 0; 0 -1 0].
R_BODY_OPTICAL = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])


def rot_x(a: float) -> Floats:
    c, s = math.cos(a), math.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def rot_y(a: float) -> Floats:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def rot_z(a: float) -> Floats:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def head_rotation(yaw: float, pitch: float, roll: float) -> Floats:
    """R_head = Rz(yaw)·Ry(pitch)·Rx(roll)."""
    return rot_z(yaw) @ rot_y(pitch) @ rot_x(roll)


def eye_rotation(yaw: float, pitch: float) -> Floats:
    """R_eye (relative to the head) = Rz(yaw)·Ry(pitch)."""
    return rot_z(yaw) @ rot_y(pitch)


def euler_zyx(R: Floats) -> tuple[float, float, float]:
    """(yaw, pitch, roll) with R = Rz(yaw)·Ry(pitch)·Rx(roll); pitch in [-π/2, π/2]."""
    pitch = math.atan2(-R[2, 0], math.hypot(R[0, 0], R[1, 0]))
    yaw = math.atan2(R[1, 0], R[0, 0])
    roll = math.atan2(R[2, 1], R[2, 2])
    return yaw, pitch, roll


def geodesic_distance(R1: Floats, R2: Floats) -> Floats:
    """Angle (rad) of R1·R2ᵀ, batched over leading axes, in a stable atan2 form.

    Equal to arccos((tr(R1R2ᵀ) − 1)/2) (paper Eq. 5) but exact near identity and π.
    """
    R1 = np.asarray(R1, dtype=np.float64)
    R2 = np.asarray(R2, dtype=np.float64)
    M = R1 @ np.swapaxes(R2, -1, -2)
    trace = M[..., 0, 0] + M[..., 1, 1] + M[..., 2, 2]
    axial = np.stack([M[..., 2, 1] - M[..., 1, 2], M[..., 0, 2] - M[..., 2, 0], M[..., 1, 0] - M[..., 0, 1]], axis=-1)
    sin_term = 0.5 * np.linalg.norm(axial, axis=-1)
    return cast(Floats, np.arctan2(sin_term, 0.5 * (trace - 1.0)))


def direction_angles(d: ArrayLike) -> tuple[float, float]:
    """(yaw, pitch) of a direction in a frame: yaw left-positive, pitch DOWN-positive."""
    x, y, z = (float(v) for v in d)
    return math.atan2(y, x), math.atan2(-z, math.hypot(x, y))


def direction_from_angles(yaw: float, pitch: float) -> Floats:
    """Unit vector of (yaw, pitch): the x axis of Rz(yaw)·Ry(pitch)."""
    return eye_rotation(yaw, pitch)[:, 0]


def eye_centre(head: ArrayLike, eye_offset: ArrayLike) -> Floats:
    """Position of the eyes' centre in the base frame for head pose (yaw, pitch, roll)."""
    return head_rotation(*head) @ np.asarray(eye_offset, dtype=np.float64)


def gaze_ray(eye: ArrayLike, head: ArrayLike, eye_offset: ArrayLike) -> tuple[Floats, Floats]:
    """(origin, unit direction) of the gaze in the base frame."""
    R = head_rotation(*head) @ eye_rotation(*eye)
    return eye_centre(head, eye_offset), R[:, 0]


def aim_eyes(head: ArrayLike, target: ArrayLike, eye_offset: ArrayLike) -> tuple[float, float]:
    """Eye (yaw, pitch) that points the gaze from the eye centre of ``head`` at ``target``.

    Exact for any head roll: the target direction is expressed in the head frame first.
    """
    R_head = head_rotation(*head)
    local = R_head.T @ (np.asarray(target, dtype=np.float64) - eye_centre(head, eye_offset))
    return direction_angles(local)


def gaze_error(eye: ArrayLike, head: ArrayLike, target: ArrayLike, eye_offset: ArrayLike) -> float:
    """Angle (rad) between the gaze ray and the direction from the eye centre to ``target``."""
    origin, direction = gaze_ray(eye, head, eye_offset)
    to_target = np.asarray(target, dtype=np.float64) - origin
    return angle_between(direction, to_target)


def angle_between(a: ArrayLike, b: ArrayLike) -> float:
    """Unsigned angle (rad) between two vectors, stable for small and large angles."""
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    return float(math.atan2(np.linalg.norm(np.cross(a, b)), float(np.dot(a, b))))


# --------------------------------------------------------------------------- rigid transforms


def make_transform(R: Floats, t: ArrayLike) -> Floats:
    """4×4 homogeneous transform from a rotation and a translation."""
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = np.asarray(t, dtype=np.float64)
    return T


def invert_transform(T: Floats) -> Floats:
    """Inverse of a rigid 4×4 transform."""
    R = T[:3, :3]
    return make_transform(R.T, -R.T @ T[:3, 3])


def transform_points(T: Floats, points: Floats) -> Floats:
    """Apply a 4×4 transform to points of shape (..., 3)."""
    points = np.asarray(points, dtype=np.float64)
    return cast(Floats, points @ T[:3, :3].T + T[:3, 3])


def camera_pose(xyz: ArrayLike, yaw: float = 0.0, pitch: float = 0.0, roll: float = 0.0) -> Floats:
    """T_base_cam of a camera at ``xyz`` whose viewing axis has body angles (yaw, pitch, roll).

    With all angles 0 the optical axis (z) points along base +x, image right along −y.
    """
    return make_transform(head_rotation(yaw, pitch, roll) @ R_BODY_OPTICAL, xyz)


# --------------------------------------------------------------------------- pinhole


def backproject(u: ArrayLike, v: ArrayLike, z: ArrayLike, fx: float, fy: float, cx: float, cy: float) -> Floats:
    """Pixels with depth Z (m) → points (..., 3) in the camera optical frame."""
    u, v, z = (np.asarray(a, dtype=np.float64) for a in (u, v, z))
    return np.stack([(u - cx) * z / fx, (v - cy) * z / fy, z], axis=-1)


def project(points: Floats, fx: float, fy: float, cx: float, cy: float) -> Floats:
    """Optical-frame points (..., 3) with z > 0 → pixels (..., 2)."""
    p = np.asarray(points, dtype=np.float64)
    return np.stack([fx * p[..., 0] / p[..., 2] + cx, fy * p[..., 1] / p[..., 2] + cy], axis=-1)


@dataclass
class PinholeCamera:
    """A pinhole camera: intrinsics in pixels and its pose T_base_cam (optical → base)."""

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float
    T_base_cam: Floats = field(default_factory=lambda: np.eye(4))
    depth_scale: float = 0.001  # metres per depth unit

    def scaled(self, width: int, height: int) -> PinholeCamera:
        """The same camera for an image resized to ``width`` × ``height``."""
        sx, sy = width / self.width, height / self.height
        return replace(
            self, width=width, height=height, fx=self.fx * sx, fy=self.fy * sy, cx=self.cx * sx, cy=self.cy * sy
        )

    def to_optical(self, p_base: Floats) -> Floats:
        """Base-frame points (..., 3) → optical-frame points."""
        return transform_points(invert_transform(self.T_base_cam), np.asarray(p_base, dtype=np.float64))

    def project(self, p_base: Floats) -> Floats:
        """Base-frame points (..., 3) → (u, v, Z) (..., 3), Z the optical depth in metres."""
        p = self.to_optical(p_base)
        uv = project(p, self.fx, self.fy, self.cx, self.cy)
        return np.concatenate([uv, p[..., 2:3]], axis=-1)

    def backproject(self, u: ArrayLike, v: ArrayLike, z: ArrayLike) -> Floats:
        """Pixels with optical depth Z (m) → base-frame points (..., 3)."""
        return transform_points(self.T_base_cam, backproject(u, v, z, self.fx, self.fy, self.cx, self.cy))


def wrap_angle(a: float) -> float:
    """Angle wrapped to (−π, π]."""
    return math.atan2(math.sin(a), math.cos(a))
