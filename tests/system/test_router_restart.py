"""A router killed and started again under running nodes (one machine): every subscriber gets
its own topic's messages again, and none of another topic's.

The motion service's two subscriptions (joint/state at 100 Hz, gaze/target) and their two
senders in separate sessions, as on the robot; the router is a real ``rgs router`` process,
killed with SIGKILL twice. A sample delivered to the wrong subscriber would be dropped by the
typed decoder and counted as ``bad`` in the node's health; the test asserts none was."""

from __future__ import annotations

import logging
import signal
import sys
import threading
from collections.abc import Callable, Iterator

import pytest

from common.bus import free_local_endpoint, open_node
from common.config import BusConfig
from common.messages import EyePose, GazeTarget, HeadPose, JointState
from common.process import start_child, stop_all

ROUNDS = 2
AFTER_EACH = 20  # messages of each topic that must arrive after every restart


class Counter:
    """Messages received on one topic, with an event per threshold asked for."""

    def __init__(self) -> None:
        self.count = 0
        self.kinds: set[str] = set()
        self.keys: set[str] = set()
        self._cond = threading.Condition()

    def __call__(self, message: object, key: str) -> None:
        with self._cond:
            self.count += 1
            self.kinds.add(type(message).__name__)
            self.keys.add(key)
            self._cond.notify_all()

    def wait_for(self, n: int, timeout_s: float = 60.0) -> bool:
        with self._cond:
            return self._cond.wait_for(lambda: self.count >= n, timeout_s)


def _router(endpoint: str):
    return start_child(
        [sys.executable, "-m", "services", "router", f"--listen={endpoint}", "--robot=head"], "listening on"
    )


def _pump(stop: threading.Event, put: Callable[[int], None], period_s: float) -> threading.Thread:
    def run() -> None:
        i = 0
        while not stop.wait(period_s):
            i += 1
            try:
                put(i)
            except Exception:  # the router is down for a moment: the next put goes on
                logging.getLogger(__name__).debug("put failed", exc_info=True)

    thread = threading.Thread(target=run, daemon=True)
    thread.start()
    return thread


@pytest.fixture
def router() -> Iterator[dict]:
    endpoint = free_local_endpoint()
    procs = {"router": _router(endpoint)}
    yield {"endpoint": endpoint, "procs": procs}
    stop_all(procs)


@pytest.mark.slow
def test_subscribers_get_their_own_topics_after_the_router_restarts(router, caplog):
    caplog.set_level(logging.WARNING, logger="common.bus")
    bus = BusConfig(robot="head", connect=[router["endpoint"]], heartbeat_s=0.5)
    states, targets = Counter(), Counter()
    stop = threading.Event()
    with (
        open_node(bus, "motion") as motion,
        open_node(bus, "actuator") as actuator,
        open_node(bus, "reasoner") as reasoner,
    ):
        motion.subscribe("joint_state", JointState, states)  # in the motion service's order
        motion.subscribe("target", GazeTarget, targets)
        state_pub = actuator.publisher("joint_state", JointState)
        target_pub = reasoner.publisher("target", GazeTarget)
        assert state_pub.wait_for_subscribers(10) and target_pub.wait_for_subscribers(10)
        pumps = [
            _pump(stop, lambda _i: state_pub.put(JointState(eye=EyePose(), head=HeadPose(), mode="idle")), 0.01),
            _pump(
                stop,
                lambda i: target_pub.put(
                    GazeTarget(cycle=i, category="person", label="alice", point_3d=(1.0, 0.2, 0.1))
                ),
                0.05,
            ),
        ]
        try:
            assert states.wait_for(AFTER_EACH) and targets.wait_for(AFTER_EACH)
            for _ in range(ROUNDS):
                old = router["procs"]["router"]
                old.send_signal(signal.SIGKILL)
                old.wait(10)
                router["procs"]["router"] = _router(router["endpoint"])
                seen_states, seen_targets = states.count, targets.count
                assert states.wait_for(seen_states + AFTER_EACH), "joint states did not come back"
                assert targets.wait_for(seen_targets + AFTER_EACH), "targets did not come back"
        finally:
            stop.set()
            for pump in pumps:
                pump.join(timeout=2)
        beat = motion.health.beat(1.0)
    assert states.kinds == {"JointState"} and states.keys == {"rgs/head/joint/state"}
    assert targets.kinds == {"GazeTarget"} and targets.keys == {"rgs/head/gaze/target"}
    for topic in ("joint_state", "target"):
        assert beat.topics[topic].bad == 0, f"{topic}: {beat.topics[topic].bad} samples of another kind"
    assert not [r for r in caplog.records if "dropped" in r.getMessage()]
