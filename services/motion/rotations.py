"""Batched torch versions of the ``common.geometry`` conventions (float32 or float64).

Same conventions as ``common.geometry``: head R = Rz(yaw)·Ry(pitch)·Rx(roll), eye R =
Rz(yaw)·Ry(pitch) relative to the head, positive pitch turns the gaze DOWN. Every function
takes tensors with any leading batch shape; angles are radians, lengths metres.
"""

from __future__ import annotations

import torch

Tensor = torch.Tensor


def _stack_3x3(rows: list[list[Tensor]]) -> Tensor:
    return torch.stack([torch.stack(r, dim=-1) for r in rows], dim=-2)


def rot_x(a: Tensor) -> Tensor:
    c, s, o, z = torch.cos(a), torch.sin(a), torch.ones_like(a), torch.zeros_like(a)
    return _stack_3x3([[o, z, z], [z, c, -s], [z, s, c]])


def rot_y(a: Tensor) -> Tensor:
    c, s, o, z = torch.cos(a), torch.sin(a), torch.ones_like(a), torch.zeros_like(a)
    return _stack_3x3([[c, z, s], [z, o, z], [-s, z, c]])


def rot_z(a: Tensor) -> Tensor:
    c, s, o, z = torch.cos(a), torch.sin(a), torch.ones_like(a), torch.zeros_like(a)
    return _stack_3x3([[c, -s, z], [s, c, z], [z, z, o]])


def head_rotation(head: Tensor) -> Tensor:
    """(..., 3) head (yaw, pitch, roll) → (..., 3, 3) Rz·Ry·Rx, written out in closed form."""
    cy, sy = torch.cos(head[..., 0]), torch.sin(head[..., 0])
    cp, sp = torch.cos(head[..., 1]), torch.sin(head[..., 1])
    cr, sr = torch.cos(head[..., 2]), torch.sin(head[..., 2])
    return _stack_3x3(
        [
            [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
            [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
            [-sp, cp * sr, cp * cr],
        ]
    )


def eye_rotation(eye: Tensor) -> Tensor:
    """(..., 2) eye (yaw, pitch) relative to the head → (..., 3, 3) Rz·Ry."""
    cy, sy = torch.cos(eye[..., 0]), torch.sin(eye[..., 0])
    cp, sp = torch.cos(eye[..., 1]), torch.sin(eye[..., 1])
    z = torch.zeros_like(cy)
    return _stack_3x3([[cy * cp, -sy, cy * sp], [sy * cp, cy, sy * sp], [-sp, z, cp]])


def geodesic_distance(R1: Tensor, R2: Tensor, eps: float = 1e-12) -> Tensor:
    """Angle (rad) of R1·R2ᵀ in the stable atan2 form (paper Eq. 5), differentiable everywhere.

    ``eps`` keeps the gradient of the axial norm finite when R1 == R2 exactly.
    """
    M = R1 @ R2.transpose(-1, -2)
    trace = M[..., 0, 0] + M[..., 1, 1] + M[..., 2, 2]
    axial = torch.stack([M[..., 2, 1] - M[..., 1, 2], M[..., 0, 2] - M[..., 2, 0], M[..., 1, 0] - M[..., 0, 1]], dim=-1)
    sin_term = 0.5 * torch.sqrt((axial * axial).sum(-1) + eps)
    return torch.atan2(sin_term, 0.5 * (trace - 1.0))


def direction_angles(d: Tensor) -> Tensor:
    """(..., 3) directions → (..., 2) (yaw left-positive, pitch DOWN-positive)."""
    x, y, z = d[..., 0], d[..., 1], d[..., 2]
    return torch.stack([torch.atan2(y, x), torch.atan2(-z, torch.sqrt(x * x + y * y))], dim=-1)


def eye_centre(head: Tensor, eye_offset: Tensor) -> Tensor:
    """(..., 3) eye-centre position in the base frame for head poses (..., 3)."""
    return (head_rotation(head) @ eye_offset.unsqueeze(-1).expand(*head.shape[:-1], 3, 1)).squeeze(-1)


def target_in_head(head: Tensor, target: Tensor, eye_offset: Tensor) -> Tensor:
    """(..., 3) target relative to the eye centre, expressed in the head frame."""
    R = head_rotation(head)
    rel = target - (R @ eye_offset.unsqueeze(-1).expand(*head.shape[:-1], 3, 1)).squeeze(-1)
    return (R.transpose(-1, -2) @ rel.unsqueeze(-1)).squeeze(-1)


def aim_eyes(head: Tensor, target: Tensor, eye_offset: Tensor) -> Tensor:
    """(..., 2) eye (yaw, pitch) that points the gaze of head pose ``head`` at ``target``."""
    return direction_angles(target_in_head(head, target, eye_offset))


def gaze_error(eye: Tensor, head: Tensor, target: Tensor, eye_offset: Tensor) -> Tensor:
    """(...) angle (rad) between the gaze ray and the direction from the eye centre to ``target``."""
    gaze = (head_rotation(head) @ eye_rotation(eye))[..., :, 0]
    to_target = target - eye_centre(head, eye_offset)
    cross = torch.linalg.cross(gaze, to_target, dim=-1)
    return torch.atan2(torch.linalg.norm(cross, dim=-1), (gaze * to_target).sum(-1))


# --------------------------------------------------------------------------- quaternions (training losses)


def head_quaternion(head: Tensor) -> Tensor:
    """(..., 3) head (yaw, pitch, roll) → (..., 4) unit quaternion (w, x, y, z) of Rz·Ry·Rx."""
    half = 0.5 * head
    cy, sy = torch.cos(half[..., 0]), torch.sin(half[..., 0])
    cp, sp = torch.cos(half[..., 1]), torch.sin(half[..., 1])
    cr, sr = torch.cos(half[..., 2]), torch.sin(half[..., 2])
    return torch.stack(
        [
            cr * cp * cy + sr * sp * sy,
            sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy,
        ],
        dim=-1,
    )


def eye_quaternion(eye: Tensor) -> Tensor:
    """(..., 2) eye (yaw, pitch) → (..., 4) unit quaternion of Rz·Ry."""
    half = 0.5 * eye
    cy, sy = torch.cos(half[..., 0]), torch.sin(half[..., 0])
    cp, sp = torch.cos(half[..., 1]), torch.sin(half[..., 1])
    return torch.stack([cp * cy, -sp * sy, sp * cy, cp * sy], dim=-1)


def quaternion_distance(q1: Tensor, q2: Tensor, eps: float = 1e-12) -> Tensor:
    """Rotation angle (rad) between unit quaternions: 4·atan2(|q1 − s·q2|, |q1 + s·q2|), s = sign(q1·q2).

    Equal to the geodesic distance of the rotation matrices, stable near 0 and π.
    """
    s = torch.where((q1 * q2).sum(-1, keepdim=True) < 0, -1.0, 1.0).to(q1.dtype)
    minus = torch.sqrt(((q1 - s * q2) ** 2).sum(-1) + eps)
    plus = torch.sqrt(((q1 + s * q2) ** 2).sum(-1) + eps)
    return 4.0 * torch.atan2(minus, plus)
