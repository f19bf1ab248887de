"""``rgs servo move`` and the other actuator commands on bad input, each in a process of its own
through the CLI's ``main``, against servos simulated on a pty. Bad input is one line naming what is wrong and a
non-zero exit, never a traceback, and nothing moves."""

from __future__ import annotations

import subprocess
import threading
import time

import pytest

from services.actuator.servo_sim import ServoSimulator
from tests.cli_processes import CliProcesses


@pytest.fixture(scope="module")
def cli():
    """Each command in a fresh process forked from one that has imported the CLI."""
    pool = CliProcesses(preload=("services.cli",))
    yield pool
    pool.close()


def one_line_error(result: subprocess.CompletedProcess, *words: str) -> None:
    assert result.returncode != 0, result.stdout
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in result.stderr, result.stderr
    assert all(w in lines[0] for w in words), lines[0]


@pytest.fixture
def sim():
    with ServoSimulator("feetech") as s:
        yield s


def move(cli: CliProcesses, sim: ServoSimulator, *args: str) -> subprocess.CompletedProcess:
    return cli.run("servo", "move", "--protocol", "feetech", "--port", sim.path, *args)


@pytest.mark.parametrize(
    ("args", "words"),
    [
        (("--id", "3", "--ticks", "4000"), ("head_yaw", "limits")),
        (("--id", "3", "--ticks", "-50"), ("head_yaw", "limits")),
        (("--joint", "head_yaw", "--deg", "95"), ("head_yaw", "limits")),
        (("--joint", "eye_pitch", "--deg", "-40"), ("eye_pitch", "limits")),
        (("--id", "42", "--ticks", "2048"), ("servo 42",)),
    ],
)
def test_a_goal_outside_the_joint_limits_is_refused_and_nothing_moves(cli, sim, args, words):
    before = sim.snapshot(3)
    one_line_error(move(cli, sim, *args), *words)
    after = sim.snapshot(3)
    assert after["goal"] == before["goal"] and not after["torque"]


def test_clamping_happens_only_when_asked(cli, sim):
    result = move(cli, sim, "--joint", "head_yaw", "--deg", "95", "--clamp", "--release")
    assert result.returncode == 0 and '"reached": true' in result.stdout, result.stderr
    goal = sim.snapshot(3)["goal"]
    assert goal == 2048 + round(70 / 360 * 4096)


@pytest.mark.parametrize(
    ("args", "flag"),
    [
        (("--joint", "head_yaw", "--deg", "nan"), "--deg"),
        (("--joint", "head_yaw", "--deg", "inf"), "--deg"),
        (("--joint", "head_yaw", "--deg", "10", "--speed-deg-s", "nan"), "--speed-deg-s"),
        (("--joint", "head_yaw", "--deg", "10", "--speed-deg-s", "inf"), "--speed-deg-s"),
        (("--joint", "head_yaw", "--deg", "10", "--speed-deg-s", "-20"), "--speed-deg-s"),
        (("--joint", "head_yaw", "--deg", "10", "--speed-deg-s", "0"), "--speed-deg-s"),
        (("--joint", "head_yaw", "--deg", "10", "--wait-s", "nan"), "--wait-s"),
        (("--joint", "head_yaw", "--deg", "10", "--timeout-ms", "-1"), "--timeout-ms"),
        (("--joint", "head_yaw", "--deg", "10", "--retries", "-1"), "--retries"),
    ],
)
def test_non_finite_or_negative_numbers_are_one_line_errors(cli, sim, args, flag):
    one_line_error(move(cli, sim, *args), flag)
    assert not sim.snapshot(3)["torque"]


@pytest.mark.parametrize(
    "args",
    [
        ("bench", "actuator", "--seconds", "nan"),
        ("bench", "actuator", "--round-trips", "0"),
        ("servo-sim", "--drop-rate", "1.5"),
        ("servo-sim", "--max-speed", "-1"),
        ("estop", "--timeout", "nan"),
    ],
)
def test_other_actuator_commands_refuse_bad_numbers_in_one_line(cli, args):
    one_line_error(cli.run(*args), args[-2])


def test_release_turns_torque_off_after_a_bus_error_and_reports_it(cli, sim):
    def spoil_once_moving() -> None:  # the servo stops answering reads once its torque is on
        deadline = time.monotonic() + 20
        while not sim.snapshot(3)["torque"] and time.monotonic() < deadline:
            time.sleep(0.005)
        sim.inject("drop", 3, count=3)  # one read and both its retries

    spoiler = threading.Thread(target=spoil_once_moving, daemon=True)
    spoiler.start()
    result = move(cli, sim, "--joint", "head_yaw", "--deg", "60", "--speed-deg-s", "5", "--wait-s", "20", "--release")
    spoiler.join(timeout=5)
    one_line_error(result, "servo 3")
    assert not sim.snapshot(3)["torque"]
