"""``rgs up``: a profile's services start as separate processes and all stop on Ctrl-C."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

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
def test_up_restarts_a_killed_service(tmp_path, router_process, free_endpoint):
    """The PC profile: its own router joins the robot's (``router_process``), its services join it."""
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
            "--listen",
            free_endpoint(),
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
        deadline = time.monotonic() + 60  # rgs up's own account of the restart, not only the bus's
        while len(_started_pids(out, "memory")) < 2 and time.monotonic() < deadline:
            time.sleep(0.1)
        assert len(_started_pids(out, "memory")) == 2, "rgs up did not start memory again"
        assert wait_for_service(session, Keys(), "memory", 60), "the restarted memory did not join the bus"
        proc.send_signal(signal.SIGINT)
        proc.wait(timeout=60)
    finally:
        session.close()
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    text = out.read_text()
    assert "started pc-router" in text and "memory exited with -9" in text
    assert len(_started_pids(out, "memory")) == 2
    assert "all services stopped" in text


def _started_pids(out, name: str) -> list[int]:
    """The pids ``rgs up`` printed for ``name``, in order."""
    prefix = f"started {name} (pid "
    return [int(line[len(prefix) :].rstrip(")")) for line in out.read_text().splitlines() if line.startswith(prefix)]


def test_the_pc_profile_routes_through_its_own_router(tmp_path):
    """The PC's router joins the board's as the file says; the PC's services join the PC's router
    on loopback (with the same user and password, which it accepts)."""
    from services.cli import _child_command, build_parser

    config = tmp_path / "pc.yaml"
    config.write_text("bus: {connect: [tcp/10.1.2.3:7447], user: pc, password_file: pc.password}\n")
    listen = ["tcp/0.0.0.0:7447"]
    args = build_parser().parse_args(["up", "--profile", "pc", "--config", str(config)])
    router = _child_command("pc-router", args, listen)
    assert router[:2] == ["router", "--name=pc-router"] and "--listen=tcp/0.0.0.0:7447" in router
    assert "--accept-own-user" in router and "--connect=tcp/10.1.2.3:7447" in router
    assert _child_command("memory", args, listen) == ["run", "memory", "--connect=tcp/127.0.0.1:7447"]
    moved = build_parser().parse_args(
        ["up", "--profile", "pc", "--config", str(config), "--connect", "tcp/10.9.9.9:7447"]
    )
    assert "--connect=tcp/10.9.9.9:7447" in _child_command("pc-router", moved, listen)
    board = build_parser().parse_args(["up", "--profile", "board"])
    assert _child_command("actuator", board, listen) == ["run", "actuator", "--connect=tcp/127.0.0.1:7447"]


def test_a_router_with_a_user_of_its_own_accepts_that_user_only(tmp_path, free_endpoint):
    """``rgs router --accept-own-user`` (the PC's router): the sessions that present its user and
    password join it; another password is refused, and so is a session without credentials."""
    from common.config import ConfigError

    (tmp_path / "pc.password").write_text("s3cret\n")
    (tmp_path / "bad.password").write_text("guess\n")
    config = tmp_path / "pc.yaml"
    config.write_text(f"bus: {{user: pc, password_file: {tmp_path / 'pc.password'}}}\n")
    endpoint = free_endpoint()
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "services",
            "router",
            "--accept-own-user",
            "--listen",
            endpoint,
            "--config",
            str(config),
        ],
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        assert "listening on" in proc.stdout.readline()
        own = BusConfig(connect=[endpoint], user="pc", password_file=str(tmp_path / "pc.password"))
        open_session(own).close()
        for other in (
            own.model_copy(update={"password_file": str(tmp_path / "bad.password")}),
            BusConfig(connect=[endpoint]),
        ):
            with pytest.raises(ConfigError, match="cannot open"):
                open_session(other)
    finally:
        proc.terminate()
        proc.wait(timeout=30)
