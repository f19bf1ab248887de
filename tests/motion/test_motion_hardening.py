"""Hostile targets to a real motion process through a real ``rgs router``: absurd points, forged
and ancient cycles, stamps far from its clock. Each is refused in one warning line, never a
traceback, and the next real target still gets its shift."""

from __future__ import annotations

import queue
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import msgpack
import pytest

from common.bus import open_node, wait_for_service
from common.config import BusConfig
from common.messages import GazeShift, GazeTarget, to_plain


@pytest.fixture
def motion(router_process):
    """(put a plain target map, queue of shifts, read the process log)."""
    with tempfile.TemporaryDirectory() as tmp, open_node(BusConfig(connect=[router_process]), "tester") as node:
        log_path = Path(tmp) / "motion.log"
        with log_path.open("w") as log_file:
            proc = subprocess.Popen(
                [sys.executable, "-m", "services", "run", "motion", "--connect", router_process]
                + ["--code-mode", "argmax", "--log-level", "INFO"],
                stdout=log_file,
                stderr=subprocess.STDOUT,
            )
            try:
                shifts: queue.Queue[GazeShift] = queue.Queue()
                node.subscribe("shift", GazeShift, lambda msg, key: shifts.put(msg))
                assert wait_for_service(node.session, node.keys, "motion", timeout_s=60.0), log_path.read_text()
                assert node.publisher("target", GazeTarget).wait_for_subscribers(10.0)
                key = node.key("target")

                def put(cycle: int, point, **fields) -> None:
                    data = to_plain(GazeTarget(cycle=cycle, mark=1, point_3d=(1.0, 0.2, 0.0)))
                    data.update(point_3d=list(point), **fields)
                    node.session.put(key, msgpack.packb(data, use_bin_type=True))

                yield put, shifts, log_path.read_text
            finally:
                proc.terminate()
                proc.wait(timeout=15)


def next_shift(shifts: queue.Queue, log) -> GazeShift:
    try:
        return shifts.get(timeout=20.0)
    except queue.Empty:
        raise AssertionError(log()[-3000:]) from None


def test_targets_beyond_reach_are_refused_in_one_line(motion):
    put, shifts, log = motion
    put(1, (1.0, 0.1, 0.0))
    assert next_shift(shifts, log).cycle == 1
    for cycle, point in enumerate([(1e300, 1e300, 0.0), (500.0, 0.0, 0.0), (25.0, 3.0, 0.0), (1e12, 0.0, 1.0)], 2):
        put(cycle, point)
    put(9, (1.0, -0.3, 0.1))
    assert next_shift(shifts, log).cycle == 9
    assert shifts.empty()
    text = log()
    assert "Traceback" not in text
    lines = [line for line in text.splitlines() if " W " in line and ("reach" in line or "bad message" in line)]
    assert len(lines) == 4, text[-3000:]


def test_forged_ancient_and_far_stamped_targets_do_not_block_real_ones(motion):
    put, shifts, log = motion
    for cycle in (500, 501):
        put(cycle, (1.0, 0.1, 0.0))
        assert next_shift(shifts, log).cycle == cycle
    hour = 3600 * 10**9
    put(2**62, (1.0, 0.4, 0.0))  # forged
    put(7, (1.0, 0.4, 0.0))  # ancient
    put(502, (1.0, 0.4, 0.0), stamp_ns=time.time_ns() + hour)
    put(502, (1.0, 0.4, 0.0), stamp_ns=time.time_ns() - hour)
    for cycle in (502, 503):
        put(cycle, (1.0, -0.2, 0.0))
        assert next_shift(shifts, log).cycle == cycle
    assert shifts.empty()
    text = log()
    warnings = [line for line in text.splitlines() if " W " in line]
    assert any(f"cycle {2**62}" in line for line in warnings) and any("stamp" in line for line in warnings)
    assert "Traceback" not in text
