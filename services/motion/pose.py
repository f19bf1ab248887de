"""Final-pose post-processing shared by evaluation and the service: joint limits and eye refinement.

Poses are radians; eye (..., 2) relative to the head, head (..., 3) in the base frame.
"""

from __future__ import annotations

import torch

from common.robot import JOINTS, RobotModel
from services.motion import rotations as rot
from services.motion.inference import REFINE_PASSES

Tensor = torch.Tensor


def limits_tensor(robot: RobotModel) -> Tensor:
    """(5, 2) [min, max] radians of eye_yaw, eye_pitch, head_yaw, head_pitch, head_roll."""
    return torch.tensor([robot.limits_rad(j) for j in JOINTS], dtype=torch.float64)


def clamp_pose(eye: Tensor, head: Tensor, limits: Tensor) -> tuple[Tensor, Tensor, Tensor]:
    """(eye, head, clamped mask (..., 5)) with every joint held inside its limits."""
    pose = torch.cat([eye, head], dim=-1)
    held = torch.maximum(torch.minimum(pose, limits[:, 1]), limits[:, 0])
    return held[..., :2], held[..., 2:], (held - pose).abs() > 1e-9


def refine_eyes(head: Tensor, target: Tensor, eye_offset: Tensor) -> Tensor:
    """Eye angles that put the gaze of ``head`` exactly on ``target`` (head motion unchanged)."""
    return rot.aim_eyes(head, target, eye_offset)


def final_pose(
    eye: Tensor, head: Tensor, target: Tensor, y: Tensor, limits: Tensor, eye_offset: Tensor, refine: bool
) -> tuple[Tensor, Tensor, Tensor]:
    """(eye, head, clamped mask (..., 5)): θ + Δθ held inside the joint limits.

    With ``refine`` the eyes are re-aimed from the held head so the gaze lands on the target;
    where that needs more eye rotation than the limits allow, the head turns by the excess
    (then the eyes are aimed again), so the sampled head motion is kept wherever it can be.
    """
    eye_f, head_f = eye + y[..., :2], head + y[..., 2:]
    _, head_f, head_mask = clamp_pose(eye_f, head_f, limits)
    if refine:
        for _ in range(REFINE_PASSES):
            eye_f = refine_eyes(head_f, target, eye_offset)
            held, _, _ = clamp_pose(eye_f, head_f, limits)
            excess = eye_f - held
            head_f = torch.cat([head_f[..., :2] + excess, head_f[..., 2:]], dim=-1)
            _, head_f, head_mask = clamp_pose(eye_f, head_f, limits)
        eye_f = refine_eyes(head_f, target, eye_offset)
    eye_f, _, eye_mask = clamp_pose(eye_f, head_f, limits)
    return eye_f, head_f, torch.cat([eye_mask[..., :2], head_mask[..., 2:]], dim=-1)
