"""The rgs CLI across real processes: router, echo (with garbage in the stream), status, schema."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest
import zenoh

from common.bus import open_node
from common.config import BusConfig
from common.messages import MESSAGE_TYPES, EyePose, GazeShift, HeadPose, kind_of

RGS = [sys.executable, "-m", "services"]


def _start(args: list[str], ready_text: str, stream: str = "stdout") -> subprocess.Popen:
    proc = subprocess.Popen(RGS + args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    pipe = getattr(proc, stream)
    line = pipe.readline()
    if ready_text not in line:
        proc.kill()
        raise AssertionError(f"{args[0]} did not start: {line!r} {proc.stderr.read()}")
    return proc


def _shift(cycle: int) -> GazeShift:
    zero_e, zero_h = EyePose(), HeadPose()
    return GazeShift(
        cycle=cycle,
        target_point=(1.0, 0.0, 0.0),
        eye_start=zero_e,
        head_start=zero_h,
        d_eye=EyePose(yaw=0.1),
        d_head=zero_h,
        eye_final=EyePose(yaw=0.1),
        head_final=zero_h,
    )


def test_router_and_echo_across_processes(router_process):
    echo = _start(
        ["echo", "rgs/head/gaze/**", "--count", "3", "--timeout", "30", "--connect", router_process],
        "subscribed",
        stream="stderr",
    )
    with open_node(BusConfig(connect=[router_process]), "tester") as node:
        pub = node.publisher("shift", GazeShift)
        assert pub.wait_for_subscribers(10)
        pub.put(_shift(1))
        # same priority as the publisher, so the three samples keep their order
        node.session.put(
            node.key("shift"),
            b"\xff\xfenot msgpack",
            priority=zenoh.Priority.INTERACTIVE_HIGH,
            congestion_control=zenoh.CongestionControl.BLOCK,
        )
        pub.put(_shift(2))
        out, err = echo.communicate(timeout=30)
    assert echo.returncode == 0, err
    lines = [json.loads(line) for line in out.splitlines()]
    assert [line.get("kind") for line in lines] == ["GazeShift", None, "GazeShift"]
    assert lines[0]["key"] == "rgs/head/gaze/shift" and lines[0]["data"]["cycle"] == 1
    assert "not msgpack" in lines[1]["error"]
    assert lines[2]["data"]["d_eye"]["yaw"] == pytest.approx(0.1)


def test_echo_times_out_with_failure_when_count_not_reached(router_process):
    result = subprocess.run(
        RGS + ["echo", "gaze/**", "--count", "1", "--timeout", "0.5", "--connect", router_process],
        capture_output=True,
        text=True,
        timeout=30,
    )
    assert result.returncode == 1


def test_status_lists_live_services(router_process):
    with open_node(BusConfig(connect=[router_process]), "motion"):
        result = subprocess.run(
            RGS + ["status", "--json", "--connect", router_process], capture_output=True, text=True, timeout=30
        )
    alive = json.loads(result.stdout)["alive"]
    assert "motion" in alive and "router" in alive


def test_client_without_router_fails_clearly(free_endpoint):
    result = subprocess.run(RGS + ["status", "--connect", free_endpoint()], capture_output=True, text=True, timeout=30)
    assert result.returncode == 2 and "cannot open a Zenoh client session" in result.stderr


def test_schema_writes_one_file_per_kind(tmp_path: Path):
    result = subprocess.run(RGS + ["schema", "--out", str(tmp_path)], capture_output=True, text=True, timeout=60)
    assert result.returncode == 0, result.stderr
    for cls in MESSAGE_TYPES:
        schema = json.loads((tmp_path / f"{kind_of(cls)}.schema.json").read_text())
        assert schema["properties"]["kind"]["const"] == kind_of(cls)
        assert "schema" in schema["properties"]


def test_echo_rejects_an_invalid_key_expression_clearly(free_endpoint):
    result = subprocess.run(
        RGS + ["echo", "rgs/head/a//b", "--timeout", "1", "--connect", free_endpoint()],
        capture_output=True,
        text=True,
        timeout=30,
    )
    assert result.returncode == 2 and "invalid key expression" in result.stderr


def test_logs_go_to_the_current_stderr_not_a_closed_capture(monkeypatch):
    """A caller that captured stderr while logging was set up, then closed its capture: later
    records (from threads still running) go to the stderr of their moment, with no logging error."""
    import io
    import logging
    import sys

    from common.logging_setup import setup_logging

    capture, later = io.StringIO(), io.StringIO()
    monkeypatch.setattr(sys, "stderr", capture)
    setup_logging("INFO")
    logging.getLogger("rgs.test").info("while captured")
    assert "while captured" in capture.getvalue()
    capture.close()
    monkeypatch.setattr(sys, "stderr", later)
    logging.getLogger("rgs.test").info("after the capture closed")
    assert "after the capture closed" in later.getvalue()
