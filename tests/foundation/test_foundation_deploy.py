"""The board router's deploy config: authentication and 'only the PC commands the servos'."""

from __future__ import annotations

import queue
from pathlib import Path

import pytest
import zenoh

from common.bus import Publisher, open_session
from common.codec import encode
from common.config import BusConfig
from common.errors import ConfigError
from common.keys import Keys
from common.messages import EmergencyStop, EyePose, HeadPose, JointState

DEPLOY = Path(__file__).resolve().parents[2] / "deploy"
QOS = {"priority": zenoh.Priority.DATA, "congestion_control": zenoh.CongestionControl.BLOCK}


@pytest.fixture
def board_router(tmp_path, free_endpoint):
    creds = tmp_path / "credentials.txt"
    creds.write_text("pc:pc-secret\nboard:board-secret\nviewer:viewer-secret\n")
    endpoint = free_endpoint()
    bus = BusConfig(
        mode="router",
        listen=[endpoint],
        connect=[],
        credentials_file=str(creds),
        zenoh_config=str(DEPLOY / "zenoh" / "board-router.json5"),
    )
    router = open_session(bus)
    yield endpoint, tmp_path
    router.close()


def _client(endpoint: str, folder: Path, user: str, password: str) -> zenoh.Session:
    pw = folder / f"{user}.pw"
    pw.write_text(password)
    return open_session(BusConfig(connect=[endpoint], user=user, password_file=str(pw)))


def test_only_the_pc_may_command_the_servos(board_router):
    endpoint, folder = board_router
    keys = Keys("head")
    pc = _client(endpoint, folder, "pc", "pc-secret")
    board = _client(endpoint, folder, "board", "board-secret")
    viewer = _client(endpoint, folder, "viewer", "viewer-secret")
    seen: queue.Queue = queue.Queue()
    heartbeats = f"{keys.prefix}/health/"  # a router's own heartbeat may come at any time

    def keep(sample) -> None:
        if not str(sample.key_expr).startswith(heartbeats):
            seen.put((str(sample.key_expr), sample.payload.to_bytes()))

    sub = viewer.declare_subscriber(keys.everything, keep)
    try:
        assert Publisher(pc.declare_publisher(keys.joint_state, **QOS), JointState).wait_for_subscribers(5)
        state = encode(JointState(eye=EyePose(), head=HeadPose()))
        stop = encode(EmergencyStop(reason="test"))
        # board: a denied command, then an allowed state on the same session and QoS (ordered)
        board.put(keys.shift, stop, **QOS)
        board.put(keys.estop, stop, **QOS)
        board.put(keys.joint_state, state, **QOS)
        assert seen.get(timeout=5)[0] == keys.joint_state
        # pc: its command is delivered
        pc.put(keys.estop, stop, **QOS)
        assert seen.get(timeout=5)[0] == keys.estop
        assert seen.empty()
    finally:
        sub.undeclare()
        for s in (pc, board, viewer):
            s.close()


def test_wrong_password_cannot_connect(board_router):
    endpoint, folder = board_router
    with pytest.raises(ConfigError, match="cannot open"):
        _client(endpoint, folder, "pc", "wrong")
