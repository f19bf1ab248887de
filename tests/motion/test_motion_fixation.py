"""Steady fixation: a target already looked at gets no new head movement, in the motion service's
logic closed with the actuator's controller and in a real motion process on a real router."""

from __future__ import annotations

import math
import queue
import subprocess
import sys
import tempfile
from pathlib import Path

import pytest

from common.bus import open_node, wait_for_service
from common.config import BusConfig
from common.geometry import gaze_error
from common.messages import EyePose, GazeShift, GazeTarget, HeadPose, JointState
from common.robot import load_robot
from services.behaviour_eval import fixation_run, head_angle_deg
from services.motion.node import build_service
from services.motion.settings import Settings

CUP = (0.6, 0.15, -0.35)  # on the table, where the head crept 5 degrees in pitch in four cycles


def test_head_drift_stays_within_a_degree_over_ten_cycles_on_one_target():
    steady = fixation_run(CUP, cycles=10, tolerance_deg=5.0, seed=1, jitter_m=0.01)
    assert steady["drift_deg"] <= 1.0, steady["head_deg"]
    assert steady["fixations"] == 9  # every cycle after the first
    # the same loop with fixation off: the head moves again every cycle (the defect)
    drifting = fixation_run(CUP, cycles=10, tolerance_deg=0.0, seed=1, jitter_m=0.01)
    assert drifting["drift_deg"] > 1.0 and drifting["fixations"] == 0


def test_a_new_target_still_gets_its_head_movement_and_the_gaze_lands():
    robot = load_robot("head")
    service = build_service(Settings(code_mode="argmax", fixation_tolerance_deg=5.0))
    first = service.on_target(GazeTarget(cycle=1, mark=1, point_3d=CUP))
    state = JointState(eye=first.eye_final, head=first.head_final, mode="fixation", torque_on=True)
    service.on_joint_state(state)
    again = service.on_target(GazeTarget(cycle=2, mark=1, point_3d=(0.61, 0.16, -0.34)))  # perception jitter
    assert again.code is None and again.head_final == first.head_final  # fixation: the head stays
    assert (
        math.degrees(
            gaze_error(again.eye_final.as_tuple(), again.head_final.as_tuple(), again.target_point, robot.eye_offset_m)
        )
        < 0.01
    )
    glance = service.on_target(GazeTarget(cycle=3, mark=2, point_3d=(1.2, -0.9, 0.3)))  # someone to the right
    assert glance.code is not None and head_angle_deg(glance.head_final.as_tuple(), first.head_final.as_tuple()) > 5.0
    service.on_joint_state(JointState(eye=glance.eye_final, head=glance.head_final, mode="fixation", torque_on=True))
    back = service.on_target(GazeTarget(cycle=4, mark=1, point_3d=CUP))  # and back: a real shift again
    assert back.code is not None and head_angle_deg(back.head_final.as_tuple(), glance.head_final.as_tuple()) > 5.0


def test_after_the_actuator_rested_the_measured_pose_counts():
    service = build_service(Settings(code_mode="argmax", fixation_tolerance_deg=5.0))
    first = service.on_target(GazeTarget(cycle=1, mark=1, point_3d=CUP))
    eye, head = load_robot("head").rest_pose()
    service.on_joint_state(
        JointState(
            eye=EyePose(yaw=eye[0], pitch=eye[1]), head=HeadPose(yaw=head[0], pitch=head[1], roll=head[2]), mode="rest"
        )
    )
    again = service.on_target(GazeTarget(cycle=2, mark=1, point_3d=CUP))
    assert again.code is not None and head_angle_deg(again.head_final.as_tuple(), head) > 5.0
    assert first.code is not None


@pytest.fixture
def motion_process(router_process):
    """(target publisher, joint-state publisher, queue of shifts, the process log)."""
    with tempfile.TemporaryDirectory() as tmp, open_node(BusConfig(connect=[router_process]), "tester") as node:
        log_path = Path(tmp) / "motion.log"
        with log_path.open("w") as log_file:
            proc = subprocess.Popen(
                [sys.executable, "-m", "services", "run", "motion", "--connect", router_process, "--log-level", "INFO"],
                stdout=log_file,
                stderr=subprocess.STDOUT,
            )
            try:
                shifts: queue.Queue[GazeShift] = queue.Queue()
                node.subscribe("shift", GazeShift, lambda msg, key: shifts.put(msg))
                assert wait_for_service(node.session, node.keys, "motion", timeout_s=60.0), log_path.read_text()
                targets, joints = node.publisher("target", GazeTarget), node.publisher("joint_state", JointState)
                assert targets.wait_for_subscribers(10.0) and joints.wait_for_subscribers(10.0)
                yield targets, joints, shifts, log_path.read_text
            finally:
                proc.terminate()
                proc.wait(timeout=15)


def test_a_real_motion_process_holds_the_head_on_the_fixated_target(motion_process):
    targets, joints, shifts, log = motion_process
    targets.put(GazeTarget(cycle=1, mark=1, point_3d=CUP))
    first = shifts.get(timeout=20.0)
    # the actuator reports the head where it was sent; perception sees the cup a centimetre off
    for cycle in range(2, 6):
        joints.put(JointState(eye=first.eye_final, head=first.head_final, mode="fixation", torque_on=True))
        targets.put(GazeTarget(cycle=cycle, mark=1, point_3d=(0.6 + 0.003 * cycle, 0.15, -0.35)))
        shift = shifts.get(timeout=20.0)
        assert shift.cycle == cycle and shift.head_final == first.head_final, log()[-2000:]
    assert "fixation: the head stays" in log()


def test_every_shift_names_the_source_of_its_target():
    service = build_service(Settings(code_mode="argmax", fixation_tolerance_deg=5.0))
    reflex = service.on_target(GazeTarget(cycle=1, mark=1, point_3d=CUP, source="reflex"))
    assert reflex.code is not None and reflex.source == "reflex"
    service.on_joint_state(JointState(eye=reflex.eye_final, head=reflex.head_final, mode="fixation", torque_on=True))
    confirmed = service.on_target(GazeTarget(cycle=1, mark=1, point_3d=CUP, source="rules"))  # the cycle's decision
    assert confirmed.code is None and confirmed.source == "rules"  # a fixation of what the reflex turned to
    assert GazeShift.model_validate(confirmed.model_dump()).source == "rules"
