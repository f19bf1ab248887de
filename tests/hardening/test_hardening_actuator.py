"""Hostile input to a real actuator process: servos simulated on a pty, a real ``rgs router``,
messages from a separate client session. Each test reads the process's own log lines."""

from __future__ import annotations

import math
import queue
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path

import msgpack
import numpy as np
import pytest

from common.geometry import aim_eyes
from common.messages import EmergencyStop, EyePose, GazeShift, HeadPose, JointState, to_plain
from common.robot import load_robot
from services.actuator.servo_sim import ServoSimulator
from tests.hardening.service import ServiceProcess

ROBOT = load_robot("head")


def shift(head_yaw_deg: float, cycle: int = 0, **fields) -> dict:
    """A shift to a point 1 m ahead at ``head_yaw_deg``, the eyes aimed at it, as the plain map
    that goes on the wire, ``fields`` laid on it unchecked (a forged message need not validate)."""
    yaw = math.radians(head_yaw_deg)
    target = np.array([math.cos(yaw), math.sin(yaw), 0.0])
    head = np.array([yaw, 0.0, 0.0])
    eye = aim_eyes(head, target, ROBOT.eye_offset_m)
    values = dict(
        cycle=cycle,
        target_point=tuple(target.tolist()),
        eye_start=EyePose(),
        head_start=HeadPose(),
        d_eye=EyePose(yaw=eye[0], pitch=eye[1]),
        d_head=HeadPose(yaw=yaw),
        eye_final=EyePose(yaw=eye[0], pitch=eye[1]),
        head_final=HeadPose(yaw=yaw),
    )
    data = to_plain(GazeShift(**values))
    data.update(fields)
    return data


def estop(**fields) -> dict:
    data = to_plain(EmergencyStop(origin="test"))
    data.update(fields)
    return data


class _Raw:
    """Puts plain maps on a topic as msgpack, as any client could."""

    def __init__(self, node, topic: str):
        self._session, self._key = node.session, node.key(topic)

    def put(self, data: dict) -> None:
        self._session.put(self._key, msgpack.packb(data, use_bin_type=True))


class Actuator(ServiceProcess):
    """``rgs run actuator`` on a Feetech simulator; joint states and raw state sizes collected."""

    def __init__(self, endpoint: str, sim: ServoSimulator, log_path: Path):
        flags = ["--backend", "feetech", "--port", sim.path, "--state-rate-hz", "100"]
        super().__init__("actuator", endpoint, log_path, flags)
        self.states: queue.Queue[JointState] = queue.Queue()
        self.sizes: list[int] = []
        key = self.node.key("joint_state")
        self.node.session.declare_subscriber(key, lambda s: self.sizes.append(len(s.payload.to_bytes())))
        self.node.subscribe("joint_state", JointState, lambda msg, key: self.states.put(msg))
        self.up(30.0)
        shifts, stops = self.node.publisher("shift", GazeShift), self.node.publisher("estop", EmergencyStop)
        assert shifts.wait_for_subscribers(10.0) and stops.wait_for_subscribers(10.0)
        self.shifts, self.estop = _Raw(self.node, "shift"), _Raw(self.node, "estop")

    def wait(self, predicate, timeout_s: float = 10.0) -> JointState:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            try:
                state = self.states.get(timeout=max(0.01, deadline - time.monotonic()))
            except queue.Empty:
                continue
            if predicate(state):
                return state
        raise AssertionError(f"no matching joint state in time; log:\n{self.log()[-3000:]}")

    def more_states(self, n: int) -> None:
        """Block until ``n`` more joint states have arrived."""
        goal = len(self.sizes) + n
        deadline = time.monotonic() + 10.0
        while len(self.sizes) < goal and time.monotonic() < deadline:
            time.sleep(0.01)
        assert len(self.sizes) >= goal

    def settle(self, head_yaw_deg: float) -> JointState:
        """The first fixation state with the head at ``head_yaw_deg``."""
        return self.wait(
            lambda s: s.mode == "fixation" and abs(math.degrees(s.head.yaw) - head_yaw_deg) < 1.0, timeout_s=15.0
        )


@pytest.fixture
def actuator(router_process) -> Iterator[Actuator]:
    with ServoSimulator("feetech") as sim, tempfile.TemporaryDirectory() as tmp:
        act = Actuator(router_process, sim, Path(tmp) / "actuator.log")
        try:
            yield act
        finally:
            act.close()


def test_a_huge_estop_reason_does_not_grow_the_joint_state(actuator):
    actuator.wait(lambda s: True)
    actuator.estop.put(estop(reason="x" * 1_000_000))
    stopped = actuator.wait(lambda s: s.mode == "estop")
    assert not stopped.torque_on and any(f.startswith("estop: x") for f in stopped.faults)
    count = len(actuator.sizes)
    actuator.more_states(20)
    after = actuator.sizes[count - 1 :]
    assert max(after) < 4096, max(after)  # the reason is cut to one short line, whatever its length
    log = actuator.close()
    assert max(len(line) for line in log.splitlines()) < 1000


def test_absurd_shift_timing_is_refused_in_one_line_and_the_next_shift_runs(actuator):
    actuator.wait(lambda s: True)
    for i, duration in enumerate((1e308, 1e30, float("inf"), 1e5)):
        actuator.shifts.put(shift(20.0, cycle=i + 1, duration_s=duration))
    actuator.shifts.put(shift(-15.0, cycle=5))
    actuator.settle(-15.0)
    log = actuator.close()
    assert "Traceback" not in log and "OverflowError" not in log
    refused = [line for line in log.splitlines() if " W " in line and "duration" in line]
    assert len(refused) == 4, log[-3000:]  # one line each (refused here, or dropped by the schema)


def test_absurd_targets_and_poses_are_refused_and_never_move_the_head(actuator):
    actuator.wait(lambda s: True)
    actuator.shifts.put(shift(20.0, cycle=1, target_point=(1e300, 1e300, 1e300)))
    actuator.shifts.put(shift(20.0, cycle=2, target_point=(50.0, 0.0, 0.0)))
    actuator.shifts.put(shift(20.0, cycle=3, head_final={"yaw": 1e200, "pitch": 0.0, "roll": 0.0}))
    actuator.shifts.put(shift(-10.0, cycle=4))
    done = actuator.settle(-10.0)
    assert done.head.yaw > math.radians(-11)
    log = actuator.close()
    assert "Traceback" not in log
    lines = [line for line in log.splitlines() if " W " in line and ("refused" in line or "bad message" in line)]
    assert len(lines) == 3 and any("50 m" in line for line in lines), log[-3000:]


def test_shifts_while_estopped_are_logged_as_refused_with_the_reason(actuator):
    actuator.wait(lambda s: True)
    actuator.estop.put(estop(reason="hand in the way"))
    actuator.wait(lambda s: s.mode == "estop")
    actuator.shifts.put(shift(25.0, cycle=1))
    actuator.shifts.put(shift(25.0, cycle=2))
    actuator.wait_log("hand in the way", count=3)  # the stop and two refusals (topics are not ordered)
    actuator.estop.put(estop(engage=False, reason="clear"))
    actuator.wait(lambda s: s.mode == "idle")
    actuator.shifts.put(shift(10.0, cycle=3))
    actuator.settle(10.0)
    log = actuator.close().splitlines()
    refused = [line for line in log if "refused" in line and "emergency stop" in line and "hand in the way" in line]
    assert len(refused) == 2, "\n".join(log[-30:])
    executed = [line for line in log if ": eye (" in line and line.split(" from ")[0].endswith(("shift 1", "shift 2"))]
    assert not executed, executed


def test_forged_and_ancient_cycles_are_refused_and_do_not_block_real_ones(actuator):
    actuator.wait(lambda s: True)
    for cycle in (1000, 1001):
        actuator.shifts.put(shift(5.0, cycle=cycle))
    actuator.settle(5.0)
    actuator.shifts.put(shift(30.0, cycle=2**62))  # forged
    actuator.shifts.put(shift(30.0, cycle=3))  # ancient
    actuator.shifts.put(shift(30.0, cycle=1002, stamp_ns=time.time_ns() + 3600 * 10**9))  # stamped an hour ahead
    actuator.shifts.put(shift(30.0, cycle=1002, stamp_ns=time.time_ns() - 3600 * 10**9))  # an hour old
    actuator.shifts.put(shift(-20.0, cycle=1002))
    done = actuator.settle(-20.0)
    assert done.mode == "fixation"
    actuator.shifts.put(shift(12.0, cycle=1003))
    actuator.settle(12.0)
    log = actuator.close()
    assert not any(f"{2**62}" in line and "shift" in line and "refused" not in line for line in log.splitlines())
    warnings = [line for line in log.splitlines() if " W " in line and "refused" in line]
    assert any(f"cycle {2**62}" in line for line in warnings), log[-3000:]
    assert any("stamp" in line for line in log.splitlines() if " W " in line), log[-3000:]
    assert len(warnings) <= 4  # one per kind and few seconds


def test_a_stale_estop_release_is_refused_but_a_stale_engage_is_obeyed(actuator):
    actuator.wait(lambda s: True)
    hour = 3600 * 10**9
    actuator.estop.put(estop(reason="old but safe", stamp_ns=time.time_ns() - hour))
    actuator.wait(lambda s: s.mode == "estop")
    actuator.estop.put(estop(engage=False, reason="replayed", stamp_ns=time.time_ns() - hour))
    actuator.estop.put(estop(engage=False, reason="forged", stamp_ns=time.time_ns() + hour))
    actuator.shifts.put(shift(10.0, cycle=1))
    actuator.wait(lambda s: s.mode == "estop")
    while not actuator.states.empty():
        actuator.states.get()
    actuator.more_states(30)
    assert all(actuator.states.get().mode == "estop" for _ in range(actuator.states.qsize()))
    log = actuator.close()
    assert log.count("emergency-stop release refused") == 1  # the second within the same few seconds
