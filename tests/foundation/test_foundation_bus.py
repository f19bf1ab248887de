"""The bus through a real in-process router: typed pub/sub, bad input dropped, liveliness, isolation."""

from __future__ import annotations

import json
import queue
import threading

import pytest

from common.bus import alive_services, open_node, wait_for_service, zenoh_config
from common.config import BusConfig, TlsConfig
from common.errors import ConfigError
from common.messages import EmergencyStop, EyePose, GazeTarget, HeadPose, InteractionHistory, JointState


def _state(yaw: float = 0.0) -> JointState:
    return JointState(eye=EyePose(yaw=yaw), head=HeadPose())


def test_typed_pub_sub_drops_garbage_and_survives_handler_errors(make_node, caplog):
    pub_node, sub_node = make_node("pub"), make_node("sub")
    got: queue.Queue = queue.Queue()

    def handler(msg, key):
        if msg.eye.yaw < 0:
            raise RuntimeError("handler bug")
        got.put((msg, key))

    sub_node.subscribe("joint_state", JointState, handler)
    pub = pub_node.publisher("joint_state", JointState)
    assert pub.wait_for_subscribers(5)
    pub.put(_state(-1.0))  # handler raises: logged, subscriber keeps working
    pub_node.session.put(pub_node.key("joint_state"), b"\x00garbage")
    pub_node.session.put(pub_node.key("joint_state"), __import__("common.codec").codec.encode(EmergencyStop()))
    pub.put(_state(0.25))
    msg, key = got.get(timeout=5)
    assert msg.eye.yaw == 0.25 and key == "rgs/head/joint/state"
    assert got.empty()
    text = caplog.text
    assert "dropped a bad message" in text and "expected JointState" in text and "handler bug" in text


def test_publisher_refuses_the_wrong_type(make_node):
    pub = make_node("p").publisher("target", GazeTarget)
    with pytest.raises(TypeError):
        pub.put(_state())


def test_liveliness_lists_alive_services(make_node):
    a = make_node("alpha")
    b = make_node("beta")
    assert wait_for_service(a.session, a.keys, "beta", 5)
    # the subscriber may hear of the token before the router answers GETs with it: ask again
    seen: set[str] = set()
    for _ in range(10):
        seen = set(alive_services(a.session, a.keys, timeout_s=0.5))
        if {"alpha", "beta"} <= seen:
            break
    assert {"alpha", "beta"} <= seen
    b.close()
    assert wait_for_service(a.session, a.keys, "beta", 5, alive=False)
    # the same the other way: the router may still answer with the token just after its deletion
    for _ in range(10):
        seen = set(alive_services(a.session, a.keys, timeout_s=0.5))
        if "beta" not in seen:
            break
    assert "beta" not in seen and "alpha" in seen


def test_queryable_round_trip(make_node):
    server, client = make_node("memory"), make_node("reasoner")
    server.queryable("history", lambda q: InteractionHistory(k=3, last_cycle=7))
    assert client.wait_for_queryable("history", 5)
    reply = client.get("history", InteractionHistory, timeout_s=2)
    assert reply is not None and reply.last_cycle == 7
    # nobody answers another robot's key: the GET returns None within its timeout
    assert client.get("info", InteractionHistory, timeout_s=0.2) is None


def test_robots_do_not_cross_talk(zenoh_router):
    seen: queue.Queue = queue.Queue()
    ready = threading.Event()
    with (
        open_node(BusConfig(robot="alpha", connect=[zenoh_router]), "a") as a,
        open_node(BusConfig(robot="beta", connect=[zenoh_router]), "b") as b,
    ):
        b.subscribe("shift", None, lambda m, k: seen.put(k))
        a_pub = a.publisher("joint_state", JointState)
        b_pub = b.publisher("estop", EmergencyStop)
        b.subscribe("estop", EmergencyStop, lambda m, k: ready.set())
        assert b_pub.wait_for_subscribers(5)
        assert not a_pub.has_subscribers()  # beta's subscriber does not match alpha's keys
        a_pub.put(_state())
        b_pub.put(EmergencyStop())
        assert ready.wait(5)
        assert seen.empty()


def test_config_translation_and_errors(tmp_path):
    cfg = zenoh_config(BusConfig(connect=["tcp/127.0.0.1:7447"]))
    assert cfg.get_json("scouting/multicast/enabled") == "false"
    assert "tcp/127.0.0.1:7447" in cfg.get_json("connect/endpoints")
    # a pulled cable: the link's lease closes the session in seconds, and the reconnection is
    # tried at least every retry_ms[1] (not after TCP's retransmission back-off)
    assert int(cfg.get_json("transport/link/tx/lease")) == BusConfig().lease_ms
    assert json.loads(cfg.get_json("connect/retry"))["period_max_ms"] == BusConfig().retry_ms[1]
    # a depth frame is 10 batches: the data queues hold more than one before a sample is dropped
    queues = json.loads(cfg.get_json("transport/link/tx/queue/size"))
    assert queues["data_low"] == queues["data"] == queues["data_high"] == BusConfig().tx_queue_batches > 10
    assert queues["control"] == 2  # Zenoh's own default elsewhere
    slow = zenoh_config(BusConfig(connect=["tcp/127.0.0.1:7447"], lease_ms=20_000, retry_ms=(200, 2000)))
    assert int(slow.get_json("transport/link/tx/lease")) == 20_000
    assert json.loads(slow.get_json("connect/retry"))["period_init_ms"] == 200
    router = zenoh_config(BusConfig(mode="router", connect=[], listen=["tcp/127.0.0.1:7447"]))
    assert int(router.get_json("transport/link/tx/lease")) == BusConfig().lease_ms  # the same on both ends
    with pytest.raises(ConfigError, match="password_file"):
        zenoh_config(BusConfig(user="pc"))
    pw = tmp_path / "pw"
    pw.write_text("s3cret\n")
    cfg = zenoh_config(BusConfig(user="pc", password_file=str(pw), tls=TlsConfig(root_ca_certificate="ca.pem")))
    assert "pc" in cfg.get_json("transport/auth/usrpwd/user")
    assert "ca.pem" in cfg.get_json("transport/link/tls/root_ca_certificate")
    # the certificate goes with the side that speaks TLS: a router that dials the board's over tls/
    # (the PC's) presents it when connecting, the board's router when listening
    mtls = TlsConfig(root_ca_certificate="ca.pem", certificate="pc.pem", private_key="pc.key", enable_mtls=True)
    pc_router = zenoh_config(
        BusConfig(mode="router", listen=["tcp/127.0.0.1:7447"], connect=["tls/10.0.0.1:7448"], tls=mtls)
    )
    assert "pc.pem" in pc_router.get_json("transport/link/tls/connect_certificate")
    board = zenoh_config(BusConfig(mode="router", listen=["tls/0.0.0.0:7448"], connect=[], tls=mtls))
    assert "pc.pem" in board.get_json("transport/link/tls/listen_certificate")
    with pytest.raises(ConfigError, match="cannot open"):
        from common.bus import open_session

        open_session(BusConfig(connect=["tcp/127.0.0.1:9"]))
