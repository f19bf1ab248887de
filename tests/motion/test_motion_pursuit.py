"""Smooth pursuit: a person who moves while looked at is followed by the eyes without saccades,
the head follows, and the gaze stays within a few degrees of the face."""

from __future__ import annotations

import math

import numpy as np

from common.geometry import gaze_error
from common.messages import GazeTarget, JointState
from common.robot import load_robot
from services.actuator.trajectory import TrajectorySettings, plan_pursuit
from services.behaviour_eval import pursuit_run
from services.motion.node import build_service
from services.motion.settings import Settings

FACE = (1.5, 0.0, 0.1)


def looking_at(service, point):  # noqa: ANN001
    first = service.on_target(GazeTarget(cycle=1, mark=1, track_id="P1", category="person", point_3d=point))
    service.on_joint_state(JointState(eye=first.eye_final, head=first.head_final, mode="fixation", torque_on=True))
    return first


def test_walking_person_is_followed_within_three_degrees_and_cycle_only_falls_behind():
    followed = pursuit_run(True, speed=0.5, distance=1.5, seed=2)
    assert followed["p95"] <= 3.0, followed
    assert followed["pursuit_shifts"] > 10
    behind = pursuit_run(False, speed=0.5, distance=1.5, seed=2)
    assert behind["pursuit_shifts"] == 0 and behind["p95"] > 3 * followed["p95"]


def test_a_near_pursuit_target_is_a_pursuit_shift_a_far_one_a_saccade():
    service = build_service(Settings(code_mode="argmax"))
    looking_at(service, FACE)
    near = GazeTarget(
        cycle=1, track_id="P1", category="person", point_3d=(1.5, 0.05, 0.1), velocity_3d=(0, 0.5, 0), source="pursuit"
    )
    shift = service.on_target(near)
    assert shift.pursuit and shift.target_velocity == (0.0, 0.5, 0.0) and shift.code is None
    # the head turns toward where the person is going, the eyes aim at the face from there
    assert shift.head_final.yaw > shift.head_start.yaw
    far = near.model_copy(update={"point_3d": (1.2, -0.9, 0.3)})
    jump = service.on_target(far)
    assert not jump.pursuit and jump.code is not None


def test_a_cycle_target_on_the_pursued_person_confirms_the_pursuit():
    service = build_service(Settings(code_mode="argmax"))
    looking_at(service, FACE)
    pursuit = GazeTarget(
        cycle=2, track_id="P1", category="person", point_3d=(1.5, 0.05, 0.1), velocity_3d=(0, 0.5, 0), source="pursuit"
    )
    assert service.on_target(pursuit).pursuit
    # the cycle's own point lags the walking person; the pursuit goes on without a new shift
    confirmed = service.on_target(GazeTarget(cycle=2, mark=1, track_id="P1", category="person", point_3d=FACE))
    assert confirmed.pursuit and confirmed.cycle == 2 and confirmed.target_velocity == (0.0, 0.5, 0.0)
    assert confirmed.target_point[1] >= 0.05  # the pursued point (moved on), not the cycle's older one
    other = service.on_target(GazeTarget(cycle=3, mark=2, track_id="P2", category="person", point_3d=(1.3, 0.5, 0.1)))
    assert other is not None and not other.pursuit


def test_pursuit_plan_keeps_the_gaze_on_the_moving_point_without_a_saccade():
    robot = load_robot("head")
    settings = TrajectorySettings()
    velocity = np.array([0.0, 0.5, 0.0])
    target = np.array(FACE)
    head0 = np.zeros(3)
    eye0 = np.array([0.0, 0.0])
    plan = plan_pursuit(robot, eye0, head0, np.array([0.1, 0.0, 0.0]), target, velocity, settings)
    times = np.linspace(0.0, plan.duration, 200)
    eyes = np.array([plan.eye_at(float(t)) for t in times])
    speed = np.degrees(np.abs(np.diff(eyes, axis=0)).max(axis=1) / np.diff(times)[0])
    assert speed.max() < 100.0  # pursuit speeds, far below a saccade's hundreds of degrees a second
    for t in times[times >= settings.pursuit_blend_s]:
        eye, head = plan.pose_at(float(t))
        moved = target + velocity * min(float(t), settings.pursuit_horizon_s)
        assert math.degrees(gaze_error(eye, head, moved, robot.eye_offset_m)) < 0.5
