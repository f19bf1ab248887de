"""Controller behaviour on the kinematic backend with a fake clock: execution, pre-emption,
limits, watchdog, e-stop. (The same controller on real ptys: test_actuator_servo_loop.py.)"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from common.errors import RejectedInput
from common.geometry import gaze_error
from common.messages import EmergencyStop, EyePose, GazeShift, HeadPose
from common.robot import JOINTS
from services.actuator.controller import Controller, ControlSettings
from services.actuator.joints import KinematicBackend
from services.actuator.trajectory import joint_limits

DT = 0.01


class Recorder(KinematicBackend):
    """The kinematic backend, keeping every write and torque change (in order)."""

    def __init__(self, robot):
        super().__init__(robot)
        self.log: list[tuple[str, object]] = []

    def write(self, positions):
        self.log.append(("write", np.array([positions[j] for j in JOINTS])))
        super().write(positions)

    def set_torque(self, on):
        self.log.append(("torque", on))
        super().set_torque(on)


@pytest.fixture
def rig(robot, clock):
    backend = Recorder(robot)
    controller = Controller(robot, backend, ControlSettings(hold_after_s=3.0, rest_after_s=6.0), clock=clock)
    controller.connect()
    return controller, backend


def run(controller, clock, seconds):
    states = []
    for _ in range(int(round(seconds / DT))):
        clock.advance(DT)
        states.append((clock.t, controller.tick()))
    return states


def pose_of(state):
    return np.array([*state.eye.as_tuple(), *state.head.as_tuple()])


def test_shift_is_executed_and_ends_at_the_commanded_pose(rig, clock, shift_to, robot):
    controller, backend = rig
    target = (1.0, 0.5, -0.1)
    shift = shift_to(target, [22.0, 4.0, 0.0])
    controller.submit(shift)
    t0 = clock.t + DT
    states = run(controller, clock, 1.5)
    plan = controller.motion.plan
    modes = [s.mode for _, s in states]
    assert modes[0] == "shift" and modes[-1] == "fixation" and states[0][1].torque_on
    final = np.array([*shift.eye_final.as_tuple(), *shift.head_final.as_tuple()])
    at_end = [s for t, s in states if t >= t0 + plan.duration][0]
    assert np.degrees(np.abs(pose_of(at_end) - final)).max() < 0.5
    errors = [
        math.degrees(gaze_error(s.eye.as_tuple(), s.head.as_tuple(), target, robot.eye_offset_m))
        for t, s in states
        if t0 + plan.eye_duration + DT <= t <= t0 + plan.head_duration
    ]
    assert errors and max(errors) <= 2.0
    writes = [w for kind, w in backend.log if kind == "write"]
    assert len(writes) == controller.ticks + 1  # one sync write per tick (+ the pin before torque on)


def test_states_name_the_cycle_of_the_shift_they_execute_and_hold(rig, clock, shift_to):
    controller, _ = rig
    assert controller.tick().cycle is None  # idle: no shift
    controller.submit(shift_to((1.0, 0.8, 0.0), [35.0, 0.0, 0.0], cycle=7))
    first = run(controller, clock, 0.2)
    controller.submit(shift_to((1.0, -0.5, 0.0), [-20.0, 0.0, 0.0], cycle=8))  # pre-empts mid-flight
    second = run(controller, clock, 1.5)
    assert first[0][1].mode == "shift" and {s.cycle for _, s in first} == {7}
    assert second[0][1].mode == "shift" and second[0][1].cycle == 8
    assert second[-1][1].mode == "fixation" and second[-1][1].cycle == 8  # holding its final pose
    later = run(controller, clock, 9.0)  # the watchdog holds, then rests: no shift any more
    assert {s.cycle for _, s in later if s.mode in ("hold", "rest", "idle")} == {None}


def test_goals_are_pinned_to_the_present_pose_before_torque_on(rig, shift_to):
    controller, backend = rig
    backend.positions["head_yaw"] = 0.3  # the head was left turned while torque was off
    controller.submit(shift_to((1.0, 0.0, 0.0), [0.0, 0.0, 0.0]))
    controller.tick()
    first_torque = next(i for i, (kind, on) in enumerate(backend.log) if kind == "torque" and on)
    pin = backend.log[first_torque - 1]
    assert pin[0] == "write" and pin[1][JOINTS.index("head_yaw")] == pytest.approx(0.3)


def test_commands_respect_velocity_and_acceleration_limits_even_on_preemption(rig, clock, shift_to, robot):
    controller, backend = rig
    controller.submit(shift_to((1.0, 1.2, 0.0), [60.0, 0.0, 0.0]))
    run(controller, clock, 0.15)
    controller.submit(shift_to((1.0, -1.2, 0.3), [-60.0, -20.0, 10.0]))  # reverse mid-flight
    run(controller, clock, 1.5)
    q = np.array([w for kind, w in backend.log if kind == "write"][1:])
    v = np.diff(q, axis=0) / DT
    a = np.diff(v, axis=0) / DT
    lo, hi, vmax, amax = joint_limits(robot)
    assert np.all(np.abs(v) <= vmax + 1e-9)
    assert np.all(np.abs(a) <= amax * (1 + 1e-6))
    assert np.all(q >= lo - 1e-12) and np.all(q <= hi + 1e-12)


def test_preemption_starts_from_the_current_pose(rig, clock, shift_to):
    controller, backend = rig
    controller.submit(shift_to((1.0, 0.8, 0.0), [35.0, 0.0, 0.0]))
    run(controller, clock, 0.2)
    mid = controller.limiter.position.copy()
    assert 0.05 < mid[2] < np.radians(35)  # the head is on its way
    second = shift_to((1.0, -0.5, 0.0), [-20.0, 0.0, 0.0])
    controller.submit(second)
    run(controller, clock, DT)
    assert np.abs(controller.motion.plan.head.coeffs[0] - mid[2:]).max() < 1e-12
    assert np.abs(controller.limiter.position - mid).max() < np.radians(8.0)  # no jump
    run(controller, clock, 1.5)
    assert controller.limiter.position[2] == pytest.approx(np.radians(-20.0), abs=1e-6)


def test_limits_are_clamped_and_reported(rig, clock, shift_to):
    controller, _ = rig
    controller.submit(shift_to((1.0, 0.0, 0.0), [100.0, 0.0, 0.0]))  # head yaw limit is 70°
    states = run(controller, clock, 2.0)
    assert all("head_yaw" in s.clamped for _, s in states)
    assert states[-1][1].head.yaw == pytest.approx(math.radians(70.0), abs=1e-6)


def test_watchdog_holds_then_rests_and_releases_torque(rig, clock, shift_to, robot):
    controller, backend = rig
    controller.submit(shift_to((1.0, 0.4, 0.0), [20.0, 0.0, 0.0]))
    states = run(controller, clock, 9.0)
    modes = [s.mode for _, s in states]
    t_hold = next(t for t, s in states if s.mode == "hold")
    t_rest = next(t for t, s in states if s.mode == "rest")
    assert modes.index("hold") > modes.index("fixation")
    assert t_hold - states[0][0] == pytest.approx(3.0, abs=0.05)
    assert t_rest - states[0][0] == pytest.approx(6.0, abs=0.05)
    last = states[-1][1]
    assert last.mode == "rest" and not last.torque_on and not backend.torque
    eye, head = robot.rest_pose()
    assert np.allclose(pose_of(last), [*eye, *head], atol=1e-6)  # reached rest before torque off
    torque_off_index = max(i for i, (kind, on) in enumerate(backend.log) if kind == "torque" and not on)
    assert np.allclose(backend.log[torque_off_index - 1][1], [*eye, *head], atol=1e-6)
    controller.submit(shift_to((1.0, 0.0, 0.0), [0.0, 0.0, 0.0]))  # a new command wakes it up
    assert run(controller, clock, DT)[0][1].torque_on


def test_emergency_stop_releases_torque_at_once_and_blocks_until_cleared(rig, clock, shift_to):
    controller, backend = rig
    controller.submit(shift_to((1.0, 0.8, 0.0), [40.0, 0.0, 0.0]))
    run(controller, clock, 0.1)
    controller.emergency_stop(EmergencyStop(reason="test"))
    assert backend.torque is False  # before any further tick
    state = run(controller, clock, DT)[0][1]
    assert state.mode == "estop" and not state.torque_on and any("estop" in f for f in state.faults)
    frozen = dict(backend.positions)
    with pytest.raises(RejectedInput, match="emergency stop engaged"):
        controller.submit(shift_to((1.0, -0.8, 0.0), [-40.0, 0.0, 0.0]))
    assert controller.refused["estop"] == 1
    run(controller, clock, 0.5)
    assert backend.positions == frozen and not backend.torque
    controller.emergency_stop(EmergencyStop(engage=False))
    state = run(controller, clock, DT)[0][1]
    assert state.mode == "idle" and not state.torque_on  # cleared, torque stays off until a command
    controller.submit(shift_to((1.0, 0.0, 0.0), [0.0, 0.0, 0.0]))
    assert run(controller, clock, DT)[0][1].torque_on


def test_non_finite_shift_is_rejected(rig, shift_to):
    controller, _ = rig
    shift = shift_to((1.0, 0.0, 0.0), [0.0, 0.0, 0.0])
    shift.target_point = (float("nan"), 0.0, 0.0)
    with pytest.raises(RejectedInput):
        controller.submit(shift)


def test_shutdown_goes_to_rest_then_releases_torque(robot, shift_to):
    backend = Recorder(robot)
    controller = Controller(robot, backend, ControlSettings(rate_hz=200))
    controller.connect()
    controller.submit(shift_to((1.0, 0.6, 0.0), [30.0, 0.0, 0.0]))
    for _ in range(3):
        controller.tick()
    controller.stop(rest=True)
    eye, head = robot.rest_pose()
    assert backend.log[-1] == ("torque", False)
    last_write = [w for kind, w in backend.log if kind == "write"][-1]
    assert np.allclose(last_write, [*eye, *head], atol=1e-4)
    assert not backend.torque


def test_a_submitted_shift_is_begun_at_once_not_at_the_next_period(robot, shift_to):
    """The loop at 2 Hz: a shift submitted just after a tick has its first goal written within
    a few milliseconds (a tick made at once), not up to half a second later."""
    import time

    backend = Recorder(robot)
    controller = Controller(robot, backend, ControlSettings(rate_hz=2.0))
    controller.start()
    try:
        time.sleep(0.1)  # the loop's first tick is done, the next is 0.4 s away
        written = len(backend.log)
        submitted = time.monotonic()
        controller.submit(shift_to((1.0, 0.6, 0.0), [30.0, 0.0, 0.0]))
        while controller.state.mode != "shift" and time.monotonic() - submitted < 1.0:
            time.sleep(0.001)
        began = time.monotonic() - submitted
        assert controller.state.mode == "shift" and began < 0.1, began
        assert any(kind == "write" for kind, _ in backend.log[written:])
    finally:
        controller.stop(rest=False)


finite = st.floats(allow_nan=False, allow_infinity=False)
angle = st.one_of(st.floats(-4.0, 4.0), finite)
coord = st.one_of(st.floats(-30.0, 30.0), finite)


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(
    pose=st.lists(angle, min_size=5, max_size=5),
    target=st.lists(coord, min_size=3, max_size=3),
    duration=st.one_of(st.none(), st.floats(min_value=1e-9, allow_nan=False)),
    second=st.lists(st.floats(-4.0, 4.0), min_size=5, max_size=5),
)
def test_no_gaze_shift_drives_a_joint_past_its_limits(robot, clock, pose, target, duration, second):
    """Whatever finite values a GazeShift carries, every goal written stays inside the limits and
    the loop never raises: the shift is refused, or clamped and executed (also when pre-empted)."""
    backend = Recorder(robot)
    controller = Controller(robot, backend, ControlSettings(), clock=clock)
    controller.connect()
    lo, hi, _, _ = joint_limits(robot)
    for values in (pose, second):
        shift = GazeShift.model_construct(
            cycle=1,
            stamp_ns=0,
            target_point=tuple(target),
            eye_start=EyePose(),
            head_start=HeadPose(),
            d_eye=EyePose(),
            d_head=HeadPose(),
            eye_final=EyePose(yaw=values[0], pitch=values[1]),
            head_final=HeadPose(yaw=values[2], pitch=values[3], roll=values[4]),
            duration_s=duration,
        )
        try:
            controller.submit(shift)
        except RejectedInput:
            pass
        for _ in range(15):
            clock.advance(DT)
            controller.tick()
    writes = np.array([w for kind, w in backend.log if kind == "write"]).reshape(-1, len(JOINTS))
    assert np.all(np.isfinite(writes))
    assert np.all(writes >= lo - 1e-9) and np.all(writes <= hi + 1e-9)
