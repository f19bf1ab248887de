"""Fixtures of the actuator tests: servo simulators on real ptys, a fake clock, gaze shifts."""

from __future__ import annotations

import math
from collections.abc import Iterator

import numpy as np
import pytest

from common.geometry import aim_eyes
from common.messages import EyePose, GazeShift, HeadPose
from common.robot import RobotModel, load_robot
from services.actuator.servo_sim import ServoSimulator


class FakeClock:
    """A clock the test advances by hand (seconds)."""

    def __init__(self, t: float = 100.0):
        self.t = t

    def __call__(self) -> float:
        return self.t

    def advance(self, dt: float) -> float:
        self.t += dt
        return self.t


@pytest.fixture
def clock() -> FakeClock:
    return FakeClock()


@pytest.fixture
def robot() -> RobotModel:
    return load_robot("head")


@pytest.fixture(params=["feetech", "dynamixel"])
def protocol(request) -> str:
    return request.param


@pytest.fixture
def sim(protocol: str) -> Iterator[ServoSimulator]:
    with ServoSimulator(protocol, [1, 2, 3, 4, 5]) as s:
        yield s


def make_shift(robot: RobotModel, target, head_final, cycle: int = 0, start=None) -> GazeShift:
    """A GazeShift to ``target`` with the head at ``head_final`` and the eyes aimed exactly."""
    head_final = np.asarray(head_final, float)
    eye = aim_eyes(head_final, target, robot.eye_offset_m)
    eye0, head0 = start or (EyePose(), HeadPose())
    return GazeShift(
        cycle=cycle,
        target_point=tuple(float(v) for v in target),
        eye_start=eye0,
        head_start=head0,
        d_eye=EyePose(yaw=eye[0] - eye0.yaw, pitch=eye[1] - eye0.pitch),
        d_head=HeadPose(
            yaw=head_final[0] - head0.yaw, pitch=head_final[1] - head0.pitch, roll=head_final[2] - head0.roll
        ),
        eye_final=EyePose(yaw=eye[0], pitch=eye[1]),
        head_final=HeadPose(yaw=head_final[0], pitch=head_final[1], roll=head_final[2]),
    )


@pytest.fixture
def shift_to(robot: RobotModel):
    """``shift_to(target, head_final_deg, cycle=0)``: a GazeShift with exactly aimed eyes."""

    def build(target, head_final_deg, cycle: int = 0) -> GazeShift:
        return make_shift(robot, np.asarray(target, float), [math.radians(v) for v in head_final_deg], cycle)

    return build
