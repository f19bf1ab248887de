"""Trajectory shape: main-sequence eyes, minimum-jerk head, VOR, limits (pure planner)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from common.geometry import aim_eyes, gaze_error
from common.robot import load_robot
from services.actuator.trajectory import (
    Quintic,
    TrajectorySettings,
    joint_limits,
    min_jerk,
    plan_shift,
    planned_saccade,
    saccade_duration,
)


def test_main_sequence_duration():
    assert saccade_duration(10.0) == pytest.approx(0.043)
    assert saccade_duration(0.0) == pytest.approx(0.021)
    assert saccade_duration(-20.0) == pytest.approx(0.065)


def test_min_jerk_profile_endpoints_and_symmetry():
    assert min_jerk(0.0) == 0.0 and min_jerk(1.0) == 1.0 and min_jerk(0.5) == pytest.approx(0.5)
    assert min_jerk(0.25) == pytest.approx(1.0 - min_jerk(0.75))
    assert min_jerk(-1.0) == 0.0 and min_jerk(2.0) == 1.0


def test_quintic_meets_its_boundary_conditions():
    p0, p1 = np.array([0.1, -0.2]), np.array([0.5, 0.3])
    v0, a0 = np.array([1.0, -0.5]), np.array([-3.0, 2.0])
    q = Quintic.fit(p0, p1, 0.4, v0, a0)
    h = 1e-6
    assert np.allclose(q.at(0.0), p0)
    assert np.allclose((q.at(h) - q.at(0.0)) / h, v0, atol=1e-4)
    assert np.allclose(q.at(0.4 - 1e-9), p1, atol=1e-8)
    assert np.allclose((q.at(0.4 - h) - q.at(0.4 - 2 * h)) / h, 0.0, atol=1e-4)
    assert np.allclose(q.at(1.0), p1)


def _plan(robot, target, head_final_deg, eye0=(0.0, 0.0), head0=(0.0, 0.0, 0.0)):
    head_final = np.radians(head_final_deg)
    eye_final = np.array(aim_eyes(head_final, target, robot.eye_offset_m))
    return (
        plan_shift(robot, np.array(eye0), np.array(head0), eye_final, head_final, np.array(target)),
        eye_final,
        head_final,
    )


def test_eyes_land_first_and_gaze_stays_on_target_while_the_head_moves(robot):
    target = np.array([1.2, 0.45, 0.1])
    plan, eye_final, head_final = _plan(robot, target, [20.0, -3.0, 0.0])
    assert plan.eye_duration < plan.head_duration
    landed = plan.eye_duration
    for t in np.linspace(landed, plan.head_duration, 40):
        eye, head = plan.pose_at(t)
        assert math.degrees(gaze_error(eye, head, target, robot.eye_offset_m)) < 0.05
    # the head is still far from its final pose when the eyes land: this is a real VOR test
    assert np.degrees(np.abs(plan.head_at(landed) - head_final)).max() > 10.0
    eye, head = plan.pose_at(plan.duration)
    assert np.allclose(eye, eye_final) and np.allclose(head, head_final)


def test_eye_saccade_follows_the_main_sequence_and_the_head_grows_with_amplitude(robot):
    small, _, _ = _plan(robot, np.array([1.0, 0.1, 0.0]), [2.0, 0.0, 0.0])
    large, _, _ = _plan(robot, np.array([1.0, 0.6, 0.0]), [25.0, 0.0, 0.0])
    eye_amp = math.degrees(np.linalg.norm(small.stabilised_eye(small.eye_duration) - small.eye_start))
    assert small.eye_duration == pytest.approx(planned_saccade(eye_amp)[0], rel=0.02)
    assert planned_saccade(eye_amp)[0] > saccade_duration(eye_amp)  # the slow start and end below 30 deg/s
    assert large.head_duration > small.head_duration


def test_commanded_final_pose_is_reached_even_when_it_does_not_aim_exactly(robot):
    target = np.array([1.0, 0.3, 0.0])
    head_final = np.radians([15.0, 0.0, 0.0])
    eye_final = np.array(aim_eyes(head_final, target, robot.eye_offset_m)) + np.radians([1.0, -0.5])
    plan = plan_shift(robot, np.zeros(2), np.zeros(3), eye_final, head_final, target)
    eye, head = plan.pose_at(plan.duration + 0.01)
    assert np.allclose(eye, eye_final) and np.allclose(head, head_final)


def test_without_a_usable_target_the_vor_is_joint_space(robot):
    head_final = np.radians([20.0, 5.0, 0.0])
    eye_final = np.radians([-5.0, 2.0])
    plan = plan_shift(robot, np.zeros(2), np.zeros(3), eye_final, head_final, np.array([0.08, 0.0, 0.1]))
    assert plan.target is None  # the target sits at the eye centre: not aimed at
    t = plan.eye_duration + 0.05
    eye, head = plan.pose_at(t)
    assert np.allclose(eye + head[:2], eye_final + head_final[:2])


def _max_derivatives(plan, dt=0.001):
    ts = np.arange(0.0, plan.duration + 0.05, dt)
    q = np.array([plan.joints_at(t) for t in ts])
    v = np.diff(q, axis=0) / dt
    a = np.diff(v, axis=0) / dt
    return np.abs(v).max(axis=0), np.abs(a).max(axis=0)


@settings(max_examples=25, deadline=None)
@given(
    st.floats(-60, 60),
    st.floats(-25, 30),
    st.floats(0.6, 3.0),
    st.floats(-60, 60),
    st.floats(-20, 15),
)
def test_plans_respect_velocity_and_acceleration_limits(az_deg, head_pitch_deg, dist, head_yaw_deg, el_deg):
    robot = load_robot("head")
    az, el = math.radians(az_deg), math.radians(el_deg)
    target = dist * np.array([math.cos(el) * math.cos(az), math.cos(el) * math.sin(az), -math.sin(el)])
    lo, hi, vmax, amax = joint_limits(robot)
    head_final = np.clip(np.radians([head_yaw_deg, head_pitch_deg, 0.0]), lo[2:], hi[2:])
    eye_final = np.clip(np.array(aim_eyes(head_final, target, robot.eye_offset_m)), lo[:2], hi[:2])
    plan = plan_shift(robot, np.zeros(2), np.radians([0.0, 5.0, 0.0]), eye_final, head_final, target)
    v, a = _max_derivatives(plan)
    assert np.all(v[2:] <= vmax[2:] * 1.01)  # head: by construction
    assert np.all(a[2:] <= amax[2:] * 1.05)
    q = np.array([plan.joints_at(t) for t in np.linspace(0, plan.duration, 200)])
    assert np.all(q >= lo - 1e-9) and np.all(q <= hi + 1e-9)


def test_custom_settings_change_the_shape(robot):
    slow = TrajectorySettings(head_base_s=0.6)
    target = np.array([1.0, 0.3, 0.0])
    head_final = np.radians([10.0, 0.0, 0.0])
    eye_final = np.array(aim_eyes(head_final, target, robot.eye_offset_m))
    plan = plan_shift(robot, np.zeros(2), np.zeros(3), eye_final, head_final, target, slow)
    assert plan.head_duration == pytest.approx(0.6 + 0.005 * 10.0)
