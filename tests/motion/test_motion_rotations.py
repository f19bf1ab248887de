"""The torch batch geometry agrees with common.geometry (the one place conventions live)."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from common import geometry as g
from services.motion import rotations as rot


@pytest.fixture
def angles() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    rng = np.random.default_rng(7)
    return (
        rng.uniform(-1.5, 1.5, (200, 3)),
        rng.uniform(-1.0, 1.0, (200, 2)),
        rng.uniform(-2, 2, (200, 3)) + [2.5, 0, 0],
    )


def t64(a: np.ndarray) -> torch.Tensor:
    return torch.as_tensor(a, dtype=torch.float64)


def test_rotations_match_common_geometry(angles):
    head, eye, _ = angles
    R_head = rot.head_rotation(t64(head)).numpy()
    R_eye = rot.eye_rotation(t64(eye)).numpy()
    for i in range(len(head)):
        np.testing.assert_allclose(R_head[i], g.head_rotation(*head[i]), atol=1e-12)
        np.testing.assert_allclose(R_eye[i], g.eye_rotation(*eye[i]), atol=1e-12)
        np.testing.assert_allclose(rot.rot_x(t64(head[i, 2])).numpy(), g.rot_x(head[i, 2]), atol=1e-12)


def test_geodesic_and_quaternion_distance_match_common_geometry(angles):
    head, _, _ = angles
    other = head[::-1].copy()
    expected = g.geodesic_distance(
        np.stack([g.head_rotation(*h) for h in head]), np.stack([g.head_rotation(*h) for h in other])
    )
    by_matrix = rot.geodesic_distance(rot.head_rotation(t64(head)), rot.head_rotation(t64(other)), eps=0.0).numpy()
    by_quat = rot.quaternion_distance(rot.head_quaternion(t64(head)), rot.head_quaternion(t64(other)), eps=0.0).numpy()
    np.testing.assert_allclose(by_matrix, expected, atol=1e-9)
    np.testing.assert_allclose(by_quat, expected, atol=1e-7)
    e1, e2 = angles[1], angles[1][::-1].copy()
    expected_eye = g.geodesic_distance(
        np.stack([g.eye_rotation(*e) for e in e1]), np.stack([g.eye_rotation(*e) for e in e2])
    )
    np.testing.assert_allclose(
        rot.quaternion_distance(rot.eye_quaternion(t64(e1)), rot.eye_quaternion(t64(e2)), eps=0.0).numpy(),
        expected_eye,
        atol=1e-7,
    )


def test_geodesic_is_exact_near_identity_and_has_finite_gradient():
    head = torch.tensor([[0.3, -0.2, 0.1]], dtype=torch.float64)
    tiny = torch.tensor([[1e-7, 0.0, 0.0]], dtype=torch.float64)
    d = rot.geodesic_distance(rot.head_rotation(head), rot.head_rotation(head + tiny), eps=0.0)
    assert float(d) == pytest.approx(1e-7, rel=1e-5)
    x = head.clone().requires_grad_(True)
    for dist in (
        rot.geodesic_distance(rot.head_rotation(x), rot.head_rotation(head)),
        rot.quaternion_distance(rot.head_quaternion(x), rot.head_quaternion(head)),
    ):
        (grad,) = torch.autograd.grad(dist.sum(), x)
        assert torch.isfinite(grad).all()


def test_aim_eyes_and_gaze_error_match_common_geometry(angles):
    head, eye, target = angles
    offset = np.array([0.08, 0.0, 0.10])
    aimed = rot.aim_eyes(t64(head), t64(target), t64(offset)).numpy()
    errors = rot.gaze_error(t64(eye), t64(head), t64(target), t64(offset)).numpy()
    for i in range(len(head)):
        np.testing.assert_allclose(aimed[i], g.aim_eyes(head[i], target[i], offset), atol=1e-12)
        assert errors[i] == pytest.approx(g.gaze_error(eye[i], head[i], target[i], offset), abs=1e-9)
    assert np.abs(rot.gaze_error(t64(aimed), t64(head), t64(target), t64(offset)).numpy()).max() < 1e-7


def test_positive_pitch_looks_down():
    gaze = rot.eye_rotation(torch.tensor([0.0, 0.5]))[:, 0]
    assert float(gaze[2]) < 0
