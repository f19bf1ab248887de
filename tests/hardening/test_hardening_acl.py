"""The board's access control against every key expression that covers a command key.

A real ``rgs router`` process runs deploy/zenoh/board-router.json5 from a folder laid out as the
repository (deploy/zenoh/credentials.txt), as deploy/board.sh starts it. The "actuator" is a
board session subscribed to gaze/shift and actuator/estop, as the actuator service is; motion's
view is a pc session on gaze/target. Nothing but the pc user's puts may reach them.
"""

from __future__ import annotations

import os
import queue
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest
import zenoh

from common.bus import alive_services, free_local_endpoint, open_session
from common.config import BusConfig
from common.keys import Keys

REPO = Path(__file__).resolve().parents[2]
CONFIG = REPO / "deploy" / "zenoh" / "board-router.json5"
USERS = {"pc": "pc-secret", "board": "board-secret", "viewer": "viewer-secret", "newcomer": "newcomer-secret"}
QOS = {"congestion_control": zenoh.CongestionControl.BLOCK, "priority": zenoh.Priority.DATA}
KEYS = Keys("head")
# every form that covers rgs/head/gaze/shift or rgs/head/actuator/estop
COVERING = [
    "rgs/head/gaze/shift",
    "rgs/head/actuator/estop",
    "rgs/head/gaze/*",
    "rgs/head/actuator/*",
    "rgs/head/*/shift",
    "rgs/head/*/estop",
    "rgs/head/*/*",
    "rgs/head/gaze/**",
    "rgs/head/**",
    "rgs/*/gaze/shift",
    "rgs/*/actuator/estop",
    "rgs/*/**",
    "rgs/**",
    "**",
    "**/shift",
    "**/estop",
    "rgs/head/gaze/sh$*",
    "rgs/head/gaze/$*ift",
    "rgs/head/actuator/e$*p",
    "rgs/h$*/gaze/shift",
    "rgs/*/gaze/s$*",
]
TARGET_COVERING = [
    "rgs/head/gaze/target",
    "rgs/head/gaze/*",
    "rgs/head/**",
    "rgs/*/gaze/target",
    "**",
    "rgs/head/gaze/t$*",
]


def start_router(folder: Path, config: Path, listen: list[str]) -> subprocess.Popen:
    """``rgs router`` started from ``folder`` (relative paths of the config resolve there)."""
    env = dict(os.environ, PYTHONPATH=str(REPO))
    env.pop("RGS_CONFIG", None)
    cmd = [sys.executable, "-m", "services", "router", "--zenoh-config", str(config)]
    proc = subprocess.Popen(
        cmd + [f"--listen={ep}" for ep in listen], cwd=folder, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE
    )
    line = proc.stdout.readline().decode()
    if "listening on" not in line:
        proc.kill()
        raise RuntimeError(f"router did not start: {line!r} {proc.stderr.read().decode()[-2000:]}")
    return proc


def stop_router(proc: subprocess.Popen) -> None:
    proc.terminate()
    try:
        proc.wait(timeout=10)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()


def write_credentials(folder: Path) -> None:
    (folder / "deploy" / "zenoh").mkdir(parents=True, exist_ok=True)
    (folder / "deploy" / "zenoh" / "credentials.txt").write_text("".join(f"{u}:{p}\n" for u, p in USERS.items()))
    for user, password in USERS.items():
        (folder / f"{user}.password").write_text(password)


@pytest.fixture
def board(tmp_path) -> Iterator[tuple[str, Path]]:
    write_credentials(tmp_path)
    endpoint = free_local_endpoint()
    proc = start_router(tmp_path, CONFIG, [endpoint])
    yield endpoint, tmp_path
    stop_router(proc)


def session(endpoint: str, folder: Path, user: str, **bus) -> zenoh.Session:
    return open_session(BusConfig(connect=[endpoint], user=user, password_file=str(folder / f"{user}.password"), **bus))


def flushed(s: zenoh.Session) -> None:
    """Return once the router has handled everything ``s`` sent before (a query round trip on
    the same link: the router answers it after routing the earlier puts)."""
    list(s.get(KEYS.topic("history") + "/flush", timeout=2.0))


class Receivers:
    """The actuator's subscriptions (a board session) and motion's (a pc session)."""

    def __init__(self, endpoint: str, folder: Path):
        self.board = session(endpoint, folder, "board")
        self.pc = session(endpoint, folder, "pc")
        self.got: queue.Queue[tuple[str, bytes]] = queue.Queue()
        self.subs = [
            self.board.declare_subscriber(KEYS.shift, self._put),
            self.board.declare_subscriber(KEYS.estop, self._put),
            self.pc.declare_subscriber(KEYS.target, self._put),
        ]

    def _put(self, sample: zenoh.Sample) -> None:
        self.got.put((str(sample.key_expr), sample.payload.to_bytes()))

    def until(self, marker: bytes) -> list[tuple[str, bytes]]:
        """Everything received up to (not including) ``marker``."""
        seen = []
        while True:
            key, payload = self.got.get(timeout=5)
            if payload == marker:
                return seen
            seen.append((key, payload))

    def close(self) -> None:
        for s in (self.board, self.pc):
            s.close()


def collect(receivers: Receivers, name: str) -> list[tuple[str, bytes]]:
    """What arrived before all three of the pc's markers for ``name``."""
    pending = {f"marker {name} {k}".encode() for k in (KEYS.shift, KEYS.estop, KEYS.target)}
    seen = []
    while pending:
        key, payload = receivers.got.get(timeout=5)
        if payload in pending:
            pending.discard(payload)
        else:
            seen.append((key, payload))
    return seen


@pytest.mark.parametrize("user", ["newcomer", "viewer", "board"])
def test_no_user_but_pc_reaches_the_servos_or_motion_with_any_covering_key(board, user):
    endpoint, folder = board
    receivers = Receivers(endpoint, folder)
    attacker = session(endpoint, folder, user)
    pc = session(endpoint, folder, "pc")
    try:
        for expr in COVERING + TARGET_COVERING:
            attacker.put(expr, f"{user} {expr}".encode(), **QOS)
            attacker.delete(expr, **QOS)
        flushed(attacker)
        for key in (KEYS.shift, KEYS.estop, KEYS.target):
            pc.put(key, f"marker {user} {key}".encode(), **QOS)
        assert collect(receivers, user) == []
    finally:
        for s in (attacker, pc):
            s.close()
        receivers.close()


def test_the_pc_still_commands(board):
    endpoint, folder = board
    receivers = Receivers(endpoint, folder)
    pc = session(endpoint, folder, "pc")
    try:
        for key in (KEYS.shift, KEYS.estop, KEYS.target):
            pc.put(key, b"from pc", **QOS)
        got = sorted(receivers.got.get(timeout=5)[0] for _ in range(3))
        assert got == sorted([KEYS.shift, KEYS.estop, KEYS.target])
    finally:
        pc.close()
        receivers.close()


def test_the_board_publishes_its_sensors_and_anyone_reads(board):
    endpoint, folder = board
    viewer, newcomer, sender = (session(endpoint, folder, u) for u in ("viewer", "newcomer", "board"))
    got: queue.Queue[str] = queue.Queue()
    heartbeats = f"{KEYS.prefix}/health/"  # the router's own heartbeat may come at any time

    def keep(sample) -> None:
        if not str(sample.key_expr).startswith(heartbeats):
            got.put(str(sample.key_expr))

    subs = [s.declare_subscriber(KEYS.everything, keep) for s in (viewer, newcomer)]
    try:
        for s in (viewer, newcomer):
            flushed(s)  # the router holds both subscriptions before the board puts
        for key in (KEYS.joint_state, KEYS.color):
            sender.put(key, b"state", **QOS)
        assert sorted(got.get(timeout=5) for _ in range(4)) == sorted([KEYS.joint_state, KEYS.color] * 2)
    finally:
        for sub in subs:
            sub.undeclare()
        for s in (viewer, newcomer, sender):
            s.close()


def test_liveliness_tokens_only_from_the_services_users(board):
    endpoint, folder = board
    sessions = {u: session(endpoint, folder, u) for u in USERS}
    tokens = [
        sessions["newcomer"].liveliness().declare_token(KEYS.health("actuator")),
        sessions["viewer"].liveliness().declare_token(KEYS.health("motion")),
        sessions["board"].liveliness().declare_token(KEYS.health("reasoner")),
        sessions["pc"].liveliness().declare_token(KEYS.health("capture")),
        sessions["newcomer"].liveliness().declare_token(KEYS.health("intruder")),
        sessions["viewer"].liveliness().declare_token(KEYS.health_all),
        sessions["pc"].liveliness().declare_token(KEYS.health("motion")),
        sessions["board"].liveliness().declare_token(KEYS.health("actuator")),
    ]
    try:
        for s in sessions.values():
            flushed(s)
        env = dict(
            os.environ, PYTHONPATH=str(REPO), RGS_USER="viewer", RGS_PASSWORD_FILE=str(folder / "viewer.password")
        )
        env.pop("RGS_CONFIG", None)
        out = subprocess.run(
            [sys.executable, "-m", "services", "status", "--json", "--connect", endpoint],
            env=env,
            capture_output=True,
            text=True,
            timeout=30,
        )
        assert out.returncode == 0, out.stderr
        for forged in ("capture", "reasoner", "intruder", "*"):
            assert f'"{forged}"' not in out.stdout
        assert '"motion"' in out.stdout and '"actuator"' in out.stdout
        watcher = session(endpoint, folder, "newcomer")  # a session of its own: no local tokens
        try:
            assert alive_services(watcher, KEYS) == ["actuator", "motion", "router"]
        finally:
            watcher.close()
    finally:
        for t in tokens:
            t.undeclare()
        for s in sessions.values():
            s.close()


def test_no_one_but_pc_answers_the_memory(board):
    endpoint, folder = board
    forger, asker = session(endpoint, folder, "newcomer"), session(endpoint, folder, "pc")
    queryables = [
        forger.declare_queryable(expr, lambda q: q.reply(q.key_expr, b"forged"))
        for expr in (KEYS.history, "rgs/head/memory/*", "rgs/**")
    ]
    try:
        flushed(forger)
        replies = [r for r in asker.get(KEYS.history, timeout=1.0) if r.ok is not None]
        assert replies == []
    finally:
        for q in queryables:
            q.undeclare()
        forger.close()
        asker.close()
