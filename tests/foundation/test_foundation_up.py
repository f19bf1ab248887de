"""``rgs up``: a profile's services start as separate processes and all stop on Ctrl-C."""

from __future__ import annotations

import os
import signal
import subprocess
import sys

import pytest

from common.bus import open_session, wait_for_service
from common.config import BusConfig
from common.keys import Keys
from services.cli import PROFILES


@pytest.mark.slow
def test_up_local_profile_starts_every_service_and_stops_them_all(tmp_path, free_endpoint):
    endpoint = free_endpoint()
    log = tmp_path / "up.log"
    config = tmp_path / "rgs.yaml"
    config.write_text(
        "capture: {source: scenario, realtime: true}\n"
        "actuator: {backend: sim}\n"
        f"memory: {{log_path: {tmp_path / 'memory.log'}}}\n"
    )
    proc = subprocess.Popen(
        [sys.executable, "-m", "services", "up", "--profile", "local", "--listen", endpoint, "--config", str(config)],
        stdout=subprocess.PIPE,
        stderr=log.open("w"),
        text=True,
        start_new_session=True,
    )
    try:
        assert "listening on" in proc.stdout.readline()
        session = open_session(BusConfig(connect=[endpoint]))
        try:
            for name in PROFILES["local"]:
                assert wait_for_service(session, Keys(), name, 120), f"{name} did not come up"
        finally:
            session.close()
        proc.send_signal(signal.SIGINT)
        out, _ = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:  # a failed test leaves no orphaned services behind
            os.killpg(proc.pid, signal.SIGKILL)
    assert proc.returncode == 0
    assert "all services stopped" in out
    assert "Traceback" not in out + log.read_text()


@pytest.mark.slow
def test_up_restarts_a_killed_service(tmp_path, router_process):
    config = tmp_path / "rgs.yaml"
    config.write_text(f"memory: {{log_path: {tmp_path / 'memory.log'}}}\n")
    out = tmp_path / "up.out"
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "services",
            "up",
            "--profile",
            "pc",
            "--connect",
            router_process,
            "--config",
            str(config),
        ],
        stdout=out.open("w"),
        stderr=subprocess.STDOUT,
        text=True,
        start_new_session=True,
    )
    session = open_session(BusConfig(connect=[router_process]))
    try:
        assert wait_for_service(session, Keys(), "memory", 120), "memory did not come up"
        os.kill(_started_pids(out, "memory")[0], signal.SIGKILL)
        assert wait_for_service(session, Keys(), "memory", 60, alive=False), "the killed memory stayed listed"
        assert wait_for_service(session, Keys(), "memory", 60), "memory was not restarted"
        proc.send_signal(signal.SIGINT)
        proc.wait(timeout=60)
    finally:
        session.close()
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    text = out.read_text()
    assert "memory exited with -9" in text
    assert len(_started_pids(out, "memory")) == 2
    assert "all services stopped" in text


def _started_pids(out, name: str) -> list[int]:
    """The pids ``rgs up`` printed for ``name``, in order."""
    prefix = f"started {name} (pid "
    return [int(line[len(prefix) :].rstrip(")")) for line in out.read_text().splitlines() if line.startswith(prefix)]
