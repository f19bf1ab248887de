"""The actuator service through a real Zenoh router: gaze/shift in, joint/state out, e-stop;
on the in-process sim backend and on the Feetech protocol over a real pty."""

from __future__ import annotations

import math
import queue
import subprocess
import sys
import threading

import pytest

from common.config import load_settings
from common.messages import EmergencyStop, GazeShift, JointState
from services.actuator.node import serve
from services.actuator.servo_sim import ServoSimulator
from services.actuator.settings import Settings as ActuatorSettings


def wait_for(states: queue.Queue, predicate, timeout_s: float = 5.0) -> JointState:
    """The first state that satisfies ``predicate`` (event-driven: blocks on the queue)."""
    import time

    deadline = time.monotonic() + timeout_s
    while True:
        remaining = deadline - time.monotonic()
        if remaining <= 0:
            raise AssertionError("no matching joint state in time")
        try:
            state = states.get(timeout=remaining)
        except queue.Empty:
            continue
        if predicate(state):
            return state


def serve_until_stopped(node, settings: ActuatorSettings) -> None:
    """What ``rgs run actuator`` does on its node: serve, wait for the stop, rest and release."""
    controller = serve(node, settings)
    try:
        node.wait_until_stopped()
    finally:
        controller.stop(rest=True)


def start_service(make_node, settings: ActuatorSettings):
    """The actuator service on its own node in a thread, and a client node collecting its states."""
    actuator = make_node("actuator")
    client = make_node("motion")
    states: queue.Queue = queue.Queue()
    client.subscribe("joint_state", JointState, lambda msg, key: states.put(msg))
    service = threading.Thread(target=serve_until_stopped, args=(actuator, settings), daemon=True)
    service.start()
    return actuator, client, states, service


def stop_service(actuator, service: threading.Thread) -> None:
    actuator.stop()  # as SIGTERM does
    service.join(timeout=10.0)
    assert not service.is_alive()


@pytest.fixture(params=["sim", "feetech"])
def settings(request):
    if request.param == "sim":
        yield ActuatorSettings(backend="sim", state_rate_hz=100)
        return
    with ServoSimulator("feetech") as sim:
        yield ActuatorSettings(backend="feetech", port=sim.path, state_rate_hz=100)


def test_service_executes_shifts_publishes_state_and_obeys_the_estop(make_node, settings, shift_to):
    actuator, client, states, service = start_service(make_node, settings)
    shifts = client.publisher("shift", GazeShift)
    estop = client.publisher("estop", EmergencyStop)
    assert shifts.wait_for_subscribers(5.0) and estop.wait_for_subscribers(5.0)
    first = wait_for(states, lambda s: True)
    assert first.backend == settings.backend and first.mode == "idle" and not first.torque_on

    shifts.put(shift_to((1.0, 0.5, 0.0), (20.0, 0.0, 0.0), cycle=7))
    wait_for(states, lambda s: s.mode == "shift" and s.torque_on)
    done = wait_for(states, lambda s: s.mode == "fixation")
    assert done.head.yaw == pytest.approx(math.radians(20.0), abs=math.radians(0.5))

    estop.put(EmergencyStop(reason="hand in the way", origin="test"))
    stopped = wait_for(states, lambda s: s.mode == "estop")
    assert not stopped.torque_on and any("hand in the way" in f for f in stopped.faults)
    estop.put(EmergencyStop(engage=False))
    wait_for(states, lambda s: s.mode == "idle")

    stop_service(actuator, service)


def test_bad_shift_is_dropped_and_the_service_lives_on(make_node, shift_to):
    actuator, client, states, service = start_service(make_node, ActuatorSettings(state_rate_hz=100))
    shifts = client.publisher("shift", GazeShift)
    assert shifts.wait_for_subscribers(5.0)
    bad = shift_to((1.0, 0.0, 0.0), (10.0, 0.0, 0.0))
    bad.target_point = (float("inf"), 0.0, 0.0)
    shifts.put(bad)
    shifts.put(shift_to((1.0, -0.3, 0.0), (-10.0, 0.0, 0.0)))
    done = wait_for(states, lambda s: s.mode == "fixation")
    assert done.head.yaw == pytest.approx(math.radians(-10.0), abs=math.radians(0.5))
    stop_service(actuator, service)


def test_settings_layer_file_env_flags():
    file_data = {"actuator": {"backend": "feetech", "port": "/dev/ttyUSB1", "rate_hz": 50}}
    s = load_settings(
        ActuatorSettings, "actuator", file_data, {"port": "/dev/ttyACM0"}, env={"RGS_ACTUATOR_RATE_HZ": "200"}
    )
    assert (s.backend, s.port, s.rate_hz) == ("feetech", "/dev/ttyACM0", 200.0)


def test_servo_sim_and_servo_ping_commands_across_processes():
    sim = subprocess.Popen(
        [sys.executable, "-m", "services", "servo-sim", "--protocol", "dynamixel", "--ids", "1,2,3,4,5"],
        stdout=subprocess.PIPE,
        stderr=subprocess.DEVNULL,
        text=True,
    )
    try:
        path = sim.stdout.readline().strip()
        assert path.startswith("/dev/")
        out = subprocess.run(
            [sys.executable, "-m", "services", "servo", "ping", "--protocol", "dynamixel", "--port", path],
            capture_output=True,
            text=True,
            timeout=60,
        )
        assert out.returncode == 0, out.stderr
        lines = out.stdout.strip().splitlines()
        assert len(lines) == 5 and all('"answered": true' in line for line in lines)
        move = subprocess.run(
            [
                sys.executable,
                "-m",
                "services",
                "servo",
                "move",
                "--protocol",
                "dynamixel",
                "--port",
                path,
                "--joint",
                "head_yaw",
                "--deg",
                "15",
                "--release",
            ],
            capture_output=True,
            text=True,
            timeout=60,
        )
        assert move.returncode == 0 and '"reached": true' in move.stdout, move.stderr
    finally:
        sim.terminate()
        sim.wait(timeout=10)


def test_rgs_estop_command_releases_torque(make_node, zenoh_router):
    actuator, watcher, states, service = start_service(make_node, ActuatorSettings(state_rate_hz=100))
    wait_for(states, lambda s: True)
    run = lambda *extra: subprocess.run(  # noqa: E731
        [sys.executable, "-m", "services", "estop", "--connect", zenoh_router, "--reason", "cli test", *extra],
        capture_output=True,
        text=True,
        timeout=60,
    )
    result = run()
    assert result.returncode == 0, result.stderr
    stopped = wait_for(states, lambda s: s.mode == "estop")
    assert not stopped.torque_on and any("cli test" in f for f in stopped.faults)
    assert run("--release").returncode == 0
    wait_for(states, lambda s: s.mode == "idle")
    stop_service(actuator, service)
