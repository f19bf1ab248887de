"""A command counts only on its own key: a put on a key expression that covers it is dropped by
the subscriber too (the board's access control denies it first; this holds without it)."""

from __future__ import annotations

import threading

import pytest

from common.codec import encode
from common.messages import EmergencyStop, GazeTarget


@pytest.mark.parametrize("cover", ["rgs/head/gaze/*", "rgs/head/**", "rgs/*/gaze/target", "**", "rgs/head/gaze/tar$*"])
def test_a_wildcard_put_is_no_command(make_node, caplog, cover):
    receiver, sender = make_node("motion"), make_node("intruder")
    got: list[GazeTarget] = []
    done = threading.Event()
    receiver.subscribe("target", GazeTarget, lambda m, k: (got.append(m), done.set()))
    pub = sender.publisher("target", GazeTarget)
    assert pub.wait_for_subscribers(5)
    sender.session.put(cover, encode(GazeTarget(cycle=1, reason="forged")))
    pub.put(GazeTarget(cycle=2, reason="real"))
    assert done.wait(10)
    assert [m.reason for m in got] == ["real"]
    # where Zenoh delivers the covering put at all, it is dropped with one line and counted
    dropped = receiver.health.beat(1.0).topics["target"].bad
    logged = [r for r in caplog.records if "dropped a command put on" in r.getMessage()]
    assert dropped == len(logged) <= 1


def test_sensor_and_state_topics_still_take_any_matching_put(make_node):
    receiver, sender = make_node("viewer"), make_node("actuator")
    got: list[EmergencyStop] = []
    done = threading.Event()
    receiver.subscribe("estop", EmergencyStop, lambda m, k: (got.append(m), done.set()))
    pub = sender.publisher("estop", EmergencyStop)
    assert pub.wait_for_subscribers(5)
    pub.put(EmergencyStop(reason="exact key"))
    assert done.wait(10) and got[0].reason == "exact key"
