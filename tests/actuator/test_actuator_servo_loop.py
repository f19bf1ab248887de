"""The controller on the real protocol code through real ptys (fake clock shared with the
simulator, so the servo dynamics are deterministic): targets, VOR, pinning, faults, reconnect."""

from __future__ import annotations

import math
import threading

import numpy as np
import pytest

from common.geometry import gaze_error
from services.actuator.controller import Controller, ControlSettings
from services.actuator.families import open_bus
from services.actuator.joints import ServoBackend
from services.actuator.servo_sim import FaultPlan, ServoSimulator

DT = 0.01


class Rig:
    """Simulator + servo backend + controller on one fake clock."""

    def __init__(self, robot, protocol, clock, sim: ServoSimulator, settings: ControlSettings | None = None):
        self.clock, self.sim = clock, sim
        self.bus = open_bus(protocol, sim.port, timeout_s=0.01, retries=1)
        self.backend = ServoBackend(robot, self.bus, clock=clock)
        self.controller = Controller(robot, self.backend, settings or ControlSettings(), clock=clock)
        self.controller.connect()

    def step(self, n: int = 1):
        """n ticks of DT; after each, a ping as barrier so the sync write took effect in time."""
        out = []
        for _ in range(n):
            self.clock.advance(DT)
            state = self.controller.tick()
            if self.controller.connected:
                alive = [i for i in self.sim.servos if i not in self.sim.vanished]
                try:
                    self.bus.ping(alive[0])
                except Exception:
                    pass
            out.append((self.clock.t, state))
        return out

    def close(self):
        self.bus.close()


@pytest.fixture
def rig(robot, protocol, clock):
    with ServoSimulator(protocol, [1, 2, 3, 4, 5], clock=clock) as sim:
        r = Rig(robot, protocol, clock, sim)
        yield r
        r.close()


@pytest.mark.parametrize(
    "target,head_deg",
    [
        ((1.0, 0.55, 0.05), (25.0, -2.0, 0.0)),
        ((0.7, -0.6, -0.35), (-35.0, 18.0, 3.0)),
        ((2.0, 0.1, 0.3), (2.0, -8.0, 0.0)),
    ],
)
def test_simulated_head_reaches_the_target_in_time_with_gaze_held(rig, robot, shift_to, target, head_deg):
    shift = shift_to(target, head_deg)
    rig.controller.submit(shift)
    t0 = rig.clock.t + DT
    states = rig.step(int(1.6 / DT))
    plan = rig.controller.motion.plan
    final = np.array([*shift.eye_final.as_tuple(), *shift.head_final.as_tuple()])
    pose = lambda s: np.array([*s.eye.as_tuple(), *s.head.as_tuple()])  # noqa: E731
    in_time = [s for t, s in states if t >= t0 + plan.duration - 1e-9][0]
    assert np.degrees(np.abs(pose(in_time) - final)).max() <= 0.5
    err = [math.degrees(gaze_error(s.eye.as_tuple(), s.head.as_tuple(), target, robot.eye_offset_m)) for _, s in states]
    landed = next(i for i, e in enumerate(err) if e <= 2.0)
    head_done = next(i for i, (_, s) in enumerate(states) if abs(s.head.yaw - final[2]) < math.radians(0.5))
    assert landed < head_done  # the eyes land first
    assert max(err[landed:]) <= 2.0  # and the gaze stays on the target while the head moves
    assert states[-1][1].mode == "fixation" and states[-1][1].faults == []


def test_goals_are_pinned_before_torque_on(rig, shift_to):
    servo = rig.sim.servos[3]  # head_yaw left at +22° while torque was off
    servo.position = 2048 + 250
    rig.step()
    rig.controller.submit(shift_to((1.0, 0.0, 0.0), (0.0, 0.0, 0.0)))
    rig.step()
    assert rig.sim.snapshot(3)["torque"]
    assert abs(rig.sim.snapshot(3)["position"] - 2298) < 10  # no snap toward 2048


def test_vanished_servo_is_reported_and_rejoins(rig, shift_to):
    rig.controller.submit(shift_to((1.0, 0.3, 0.0), (10.0, 0.0, 0.0)))
    rig.step(60)
    rig.sim.inject("vanish", 4)
    states = rig.step(20)
    assert any("head_pitch (servo 4)" in f for f in states[-1][1].faults)
    assert states[-1][1].torque_on and rig.controller.mode in ("fixation", "hold")
    rig.sim.restore(4)
    states = rig.step(int(1.2 / DT))  # probed once per second
    assert states[-1][1].faults == []
    assert rig.sim.snapshot(4)["torque"]


def test_reconnects_after_a_serial_error(robot, protocol, clock, shift_to, tmp_path):
    link = tmp_path / "ttyRGS0"
    first = ServoSimulator(protocol, clock=clock, link=link).start()
    rig = Rig(robot, protocol, clock, first)
    try:
        rig.controller.submit(shift_to((1.0, 0.5, 0.0), (20.0, 0.0, 0.0)))
        rig.step(20)
        first.stop()  # the adapter is unplugged
        states = rig.step(5)
        assert states[-1][1].mode == "fault" and states[-1][1].faults[0].startswith("serial:")
        second = ServoSimulator(protocol, clock=clock, link=link).start()  # plugged in again
        rig.sim = second
        try:
            for s in second.servos.values():
                s.position = 2048 + 100  # where the head sagged to
            states = rig.step(int(1.5 / DT))
            assert states[-1][1].mode == "fixation" and states[-1][1].torque_on
            assert states[-1][1].head.yaw == pytest.approx(math.radians(20.0), abs=math.radians(0.5))
        finally:
            second.stop()
    finally:
        rig.close()


def test_fault_suite_never_crashes_the_loop(robot, protocol, clock, shift_to):
    faults = FaultPlan(rates={"drop": 0.05, "corrupt": 0.05, "late": 0.01}, late_s=0.012)
    with ServoSimulator(protocol, clock=clock, faults=faults) as sim:
        rig = Rig(robot, protocol, clock, sim)
        try:
            for k in range(6):
                rig.controller.submit(shift_to((1.0, 0.4 * (-1) ** k, 0.0), (15.0 * (-1) ** k, 0.0, 0.0), cycle=k))
                if k == 3:
                    sim.inject("vanish", 2)
                if k == 4:
                    sim.restore(2)
                rig.step(50)
            sim.faults.rates.clear()
            states = rig.step(100)
        finally:
            rig.close()
    assert rig.controller.ticks == 400
    last = states[-1][1]
    assert last.torque_on and last.mode == "fixation"
    assert last.head.yaw == pytest.approx(math.radians(-15.0), abs=math.radians(0.5))


def test_real_time_loop_runs_and_shuts_down_to_rest(robot, protocol, shift_to):
    with ServoSimulator(protocol) as sim:
        fixated = threading.Event()
        bus = open_bus(protocol, sim.path)
        controller = Controller(
            robot,
            ServoBackend(robot, bus),
            ControlSettings(),
            on_state=lambda s: s.mode == "fixation" and fixated.set(),
        )
        controller.start()
        controller.submit(shift_to((1.0, 0.4, 0.0), (15.0, 0.0, 0.0)))
        assert fixated.wait(5.0)
        assert controller.state.head.yaw == pytest.approx(math.radians(15.0), abs=math.radians(0.5))
        controller.stop(rest=True)
        assert not any(sim.snapshot(i)["torque"] for i in sim.servos)
        rest = robot.joints["head_pitch"].servo.to_ticks(robot.joints["head_pitch"].rest_rad)
        assert abs(sim.snapshot(4)["position"] - rest) <= 2
        assert abs(sim.snapshot(3)["position"] - 2048) <= 2
