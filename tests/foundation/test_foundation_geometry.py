"""Geometry against an independent implementation (scipy) and its stated conventions."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from common import geometry as g

angle = st.floats(-math.pi, math.pi, allow_nan=False)
half = st.floats(-1.5, 1.5, allow_nan=False)


@settings(max_examples=200, deadline=None)
@given(angle, half, angle)
def test_head_rotation_is_intrinsic_zyx(yaw, pitch, roll):
    ref = Rotation.from_euler("ZYX", [yaw, pitch, roll]).as_matrix()
    np.testing.assert_allclose(g.head_rotation(yaw, pitch, roll), ref, atol=1e-12)
    wrapped = np.angle(np.exp(1j * (np.subtract(g.euler_zyx(ref), [yaw, pitch, roll]))))  # -π and π are one angle
    np.testing.assert_allclose(wrapped, 0.0, atol=1e-9)


@settings(max_examples=200, deadline=None)
@given(st.lists(angle, min_size=3, max_size=3), st.lists(angle, min_size=3, max_size=3))
def test_geodesic_matches_scipy(a, b):
    R1 = Rotation.from_rotvec(a).as_matrix()
    R2 = Rotation.from_rotvec(b).as_matrix()
    ref = Rotation.from_matrix(R1 @ R2.T).magnitude()
    assert g.geodesic_distance(R1, R2) == pytest.approx(ref, abs=1e-9)


def test_geodesic_is_exact_near_identity_and_batched():
    tiny = 1e-7
    R = g.rot_z(tiny)
    assert g.geodesic_distance(R, np.eye(3)) == pytest.approx(tiny, rel=1e-6)
    batch = np.stack([g.rot_x(0.1), g.rot_y(0.2), g.rot_z(3.0)])
    np.testing.assert_allclose(g.geodesic_distance(batch, np.eye(3)), [0.1, 0.2, 3.0], atol=1e-12)


def test_positive_pitch_turns_gaze_down_and_yaw_left():
    assert g.direction_from_angles(0.0, 0.3)[2] < 0
    assert g.direction_from_angles(0.3, 0.0)[1] > 0
    yaw, pitch = g.direction_angles([1.0, 0.0, -1.0])
    assert yaw == pytest.approx(0.0) and pitch == pytest.approx(math.pi / 4)


@settings(max_examples=100, deadline=None)
@given(
    st.floats(-1.2, 1.2),
    st.floats(-0.5, 0.6),
    st.floats(-0.3, 0.3),
    st.floats(0.4, 3.0),
    st.floats(-1.0, 1.0),
    st.floats(-0.8, 0.6),
)
def test_aim_eyes_puts_gaze_on_target(yaw, pitch, roll, x, y, z):
    offset = (0.08, 0.0, 0.10)
    head = (yaw, pitch, roll)
    target = (x, y, z)
    eye = g.aim_eyes(head, target, offset)
    assert g.gaze_error(eye, head, target, offset) < 1e-9


def test_parallax_of_eye_offset():
    # target straight ahead of the pivot at 0.5 m: eyes 10 cm above must look down ~11 degrees
    _, pitch = g.aim_eyes((0, 0, 0), (0.5, 0, 0), (0.0, 0.0, 0.1))
    assert math.degrees(pitch) == pytest.approx(math.degrees(math.atan2(0.1, 0.5)))


def test_backproject_project_round_trip_and_camera_pose():
    fx, fy, cx, cy = 520.0, 510.0, 320.0, 240.0
    pts = g.backproject([10, 320, 600], [20, 240, 470], [0.5, 1.0, 2.0], fx, fy, cx, cy)
    np.testing.assert_allclose(g.project(pts, fx, fy, cx, cy), [[10, 20], [320, 240], [600, 470]], atol=1e-9)
    T = g.camera_pose((0.1, 0.0, 0.2))
    # the optical axis looks along base +x; image right is base -y; image down is base -z
    np.testing.assert_allclose(g.transform_points(T, [0, 0, 1.0]), [1.1, 0.0, 0.2], atol=1e-12)
    np.testing.assert_allclose(g.transform_points(T, [1.0, 0, 0]) - [0.1, 0, 0.2], [0, -1, 0], atol=1e-12)
    np.testing.assert_allclose(g.transform_points(T, [0, 1.0, 0]) - [0.1, 0, 0.2], [0, 0, -1], atol=1e-12)
    np.testing.assert_allclose(g.invert_transform(T) @ T, np.eye(4), atol=1e-12)


def test_camera_pitch_looks_down():
    T = g.camera_pose((0, 0, 0), pitch=math.radians(10))
    axis = T[:3, :3] @ [0, 0, 1.0]
    assert axis[2] < 0


def test_pinhole_camera_round_trip_in_the_base_frame():
    from common.robot import load_robot

    cam = load_robot("head").camera.pinhole()
    points = np.array([[1.2, 0.3, 0.15], [0.6, -0.2, -0.25], [2.0, 0.0, 0.0]])
    uvz = cam.project(points)
    np.testing.assert_allclose(cam.backproject(uvz[:, 0], uvz[:, 1], uvz[:, 2]), points, atol=1e-12)
    half = cam.scaled(cam.width // 2, cam.height // 2)
    np.testing.assert_allclose(half.project(points)[:, :2], uvz[:, :2] / 2, atol=1e-9)
    assert cam.project(np.array([2.0, 0.0, 0.0]))[0] == pytest.approx(cam.cx)  # straight ahead: image centre column
