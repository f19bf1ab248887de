"""The motion service end to end: real Zenoh through the in-process router, real bytes, shipped model."""

from __future__ import annotations

import math
import queue
import threading

import msgpack
import pytest

from common.errors import RobotModelError
from common.geometry import gaze_error
from common.messages import EyePose, GazeShift, GazeTarget, HeadPose, JointState, to_plain
from common.robot import load_robot
from services.motion.node import build_service, serve
from services.motion.settings import Settings


@pytest.fixture
def running(make_node):
    """(service, target publisher, joint publisher, queue of received shifts, joint-state event)."""
    settings = Settings(code_mode="argmax")
    service = build_service(settings)
    joint_seen = threading.Event()
    on_joint = service.on_joint_state
    service.on_joint_state = lambda msg, key="": (on_joint(msg, key), joint_seen.set())  # type: ignore[method-assign]
    shift_pub = serve(make_node("motion"), settings, service=service)
    client = make_node("tester")
    shifts: queue.Queue[GazeShift] = queue.Queue()
    client.subscribe("shift", GazeShift, lambda msg, key: shifts.put(msg))
    target_pub = client.publisher("target", GazeTarget)
    joint_pub = client.publisher("joint_state", JointState)
    for pub in (target_pub, joint_pub, shift_pub):  # every link matched before the first put
        assert pub.wait_for_subscribers(5.0)
    return service, client, target_pub, joint_pub, shifts, joint_seen


def test_shift_from_the_latest_joint_state(running):
    service, client, target_pub, joint_pub, shifts, joint_seen = running
    joint_pub.put(JointState(eye=EyePose(yaw=0.05, pitch=0.02), head=HeadPose(yaw=0.2, pitch=0.1, roll=0.01)))
    assert joint_seen.wait(5.0)
    target_pub.put(GazeTarget(cycle=7, mark=1, point_3d=(1.0, 0.8, 0.1)))
    shift = shifts.get(timeout=10.0)
    assert shift.cycle == 7 and not shift.rest_pose_assumed and shift.refined
    assert shift.eye_start.as_tuple() == (0.05, 0.02) and shift.head_start.as_tuple() == (0.2, 0.1, 0.01)
    robot = load_robot("head")
    assert (
        math.degrees(
            gaze_error(shift.eye_final.as_tuple(), shift.head_final.as_tuple(), shift.target_point, robot.eye_offset_m)
        )
        < 0.01
    )
    assert shift.code == max(range(len(shift.code_probs)), key=lambda k: shift.code_probs[k])  # arg-max mode
    assert shift.latency_s > 0


def test_rest_pose_is_assumed_and_flagged_before_any_joint_state(running):
    service, client, target_pub, _, shifts, _ = running
    target_pub.put(GazeTarget(cycle=1, mark=2, point_3d=(1.5, -0.5, 0.0)))
    shift = shifts.get(timeout=10.0)
    eye, head = load_robot("head").rest_pose()
    assert shift.rest_pose_assumed and shift.eye_start.as_tuple() == eye
    assert shift.head_start.as_tuple() == pytest.approx(head)


def test_hold_and_bad_targets_produce_no_shift_and_the_service_keeps_running(running, caplog):
    service, client, target_pub, _, shifts, _ = running
    target_pub.put(GazeTarget(cycle=1, source="hold"))  # nothing to look at
    target_pub.put(GazeTarget(cycle=2, mark=1, point_3d=(-2.0, 0.1, 0.0)))  # behind the head
    target_pub.put(GazeTarget(cycle=3, mark=1, point_3d=(0.03, 0.0, 0.05)))  # inside the head
    raw = to_plain(GazeTarget(cycle=4, mark=1, point_3d=(1.0, 0.0, 0.0)))
    raw["point_3d"] = [float("nan"), 0.0, 1.0]
    client.session.put(client.key("target"), msgpack.packb(raw, use_bin_type=True))  # NaN on the wire
    client.session.put(client.key("target"), b"\xc1 not msgpack")
    target_pub.put(GazeTarget(cycle=5, mark=1, point_3d=(1.0, 0.3, -0.2)))
    first = shifts.get(timeout=10.0)
    assert first.cycle == 5  # cycles 1-4 gave nothing; the service is still serving
    assert shifts.empty()
    messages = caplog.text
    assert "behind the head" in messages and "inside the head" in messages


def test_unknown_robot_fails_clearly():
    with pytest.raises(RobotModelError, match="unknown robot 'nosuchrobot'"):
        build_service(Settings(robot_model="nosuchrobot"))
