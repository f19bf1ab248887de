"""Time from messages is never trusted blindly, seen from outside: a real ``rgs router``, a real
memory process and a small service process, messages from a separate client session.

A message stamped far ahead of the receiver's clock is dropped on every topic; a command stamped
long ago is dropped on the topics that move the servos; each drop is counted in the heartbeat and
logged at most once per key every few seconds. Old stamps elsewhere (replayed suites, the memory's
history) pass, and a subscription or the bus settings can turn a check off.

Run as a script, this file is the small service of those tests.
"""

from __future__ import annotations

import argparse
import json
import os
import queue
import subprocess
import sys
import threading
import time
from pathlib import Path

from common.bus import open_node, wait_for_service
from common.config import BusConfig
from common.keys import Keys
from common.messages import (
    EmergencyStop,
    EyePose,
    GazeTarget,
    HeadPose,
    InteractionHistory,
    JointState,
    SceneObservation,
)

ROOT = Path(__file__).resolve().parents[2]
RGS = [sys.executable, "-m", "services"]
ENV = {**os.environ, "PYTHONPATH": str(ROOT)}
S = 1_000_000_000
DAY = 86_400 * S


def status(endpoint: str) -> dict:
    result = subprocess.run(
        RGS + ["status", "--json", "--connect", endpoint], capture_output=True, text=True, timeout=60, env=ENV
    )
    assert result.returncode == 0, result.stderr
    return json.loads(result.stdout)


def test_memory_drops_what_is_stamped_ahead_keeps_old_history_and_counts(router_process, tmp_path):
    log = tmp_path / "memory.log"  # a file, not a pipe: a pipe nobody reads would block the service
    memory = subprocess.Popen(
        RGS + ["run", "memory", "--connect", router_process, "--no-log"],
        stdout=subprocess.DEVNULL,
        stderr=log.open("w"),
        text=True,
        env=ENV,
    )
    try:
        with open_node(BusConfig(connect=[router_process]), "tester") as tester:
            assert wait_for_service(tester.session, Keys(), "memory", 30)
            scenes = tester.publisher("scene", SceneObservation)
            targets = tester.publisher("target", GazeTarget)
            assert scenes.wait_for_subscribers(10) and targets.wait_for_subscribers(10)
            assert tester.wait_for_queryable("history", 10)
            now = time.time_ns()
            minute_ago = now - 60 * 1_000_000_000  # older than the bus's age limit for commands
            scenes.put(SceneObservation(cycle=0, stamp_ns=minute_ago))  # history, not a command: kept
            for i in range(10):  # a day ahead: dropped, one log line for all
                scenes.put(SceneObservation(cycle=100 + i, stamp_ns=now + DAY))
                targets.put(GazeTarget(cycle=100 + i, stamp_ns=now + DAY, source="hold"))
            scenes.put(SceneObservation(cycle=1))
            targets.put(GazeTarget(cycle=1, source="hold"))
            targets.put(GazeTarget(cycle=0, stamp_ns=minute_ago, source="hold"))  # old history: kept
            history = None
            for _ in range(50):  # the last puts are in once the history says so
                history = tester.get("history", InteractionHistory, timeout_s=2.0)
                if history is not None and history.last_cycle is not None and history.last_cycle >= 1:
                    break
            assert history is not None and history.last_cycle == 1
            assert [e.cycle for e in history.entries] == [0, 1]
            for _ in range(6):  # the next heartbeat carries the counts
                topics = status(router_process)["services"]["memory"]["topics"]
                # a heartbeat sent before the puts has no such topic yet
                if [topics.get(t, {}).get("future") for t in ("scene", "target")] == [10, 10]:
                    break
            assert [topics.get(t, {}).get("future") for t in ("scene", "target")] == [10, 10], topics
            assert topics["scene"]["received"] == 2 and topics["scene"]["stale"] == 0
    finally:
        memory.terminate()
        memory.wait(timeout=10)
    err = log.read_text()
    lines = [line for line in err.splitlines() if "ahead of this clock" in line]
    assert len(lines) == 2, err  # one per key (scene, target), not one per message
    assert any("perception/scene" in line for line in lines) and any("gaze/target" in line for line in lines)


# --------------------------------------------------------------------------- the small service


def serve(endpoint: str) -> None:
    """Prints what passes: estops with the bus's limits, joint states with no stamp check."""
    from common.bus import StampLimits
    from common.cli import bus_config

    bus = bus_config(argparse.Namespace(connect=[endpoint]))  # file, environment, then flags
    lock = threading.Lock()

    def say(line: str) -> None:  # callbacks run on several threads: one whole line at a time
        with lock:
            print(line, flush=True)

    with open_node(bus, "probe-stamps") as node:
        node.subscribe("estop", EmergencyStop, lambda m, k: say(f"estop {m.reason}"))
        node.subscribe("joint_state", JointState, lambda m, k: say(f"state {m.backend}"), StampLimits.off())
        print("ready", flush=True)
        node.wait_until_stopped()


def run_probe(endpoint: str, env: dict[str, str]) -> list[str]:
    """Start the probe, send old, future and current commands; the lines it printed."""
    probe = subprocess.Popen(
        [sys.executable, __file__, "--connect", endpoint],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env={**ENV, **env},
    )
    try:
        assert probe.stdout.readline().strip() == "ready", probe.stderr.read()
        with open_node(BusConfig(connect=[endpoint]), "tester") as tester:
            estop = tester.publisher("estop", EmergencyStop)
            state = tester.publisher("joint_state", JointState)
            assert estop.wait_for_subscribers(10) and state.wait_for_subscribers(10)
            now = time.time_ns()
            pose = {"eye": EyePose(), "head": HeadPose()}
            estop.put(EmergencyStop(engage=False, reason="replayed", stamp_ns=now - 60 * S))
            estop.put(EmergencyStop(engage=False, reason="future", stamp_ns=now + DAY))
            estop.put(EmergencyStop(reason="now"))
            state.put(JointState(**pose, backend="recorded", stamp_ns=now - 3600 * S))
            # a last one of each, on the same key and priority as those before it: it comes after
            # them; sent again until both are in (a state sample may be dropped: sensor-like QoS)
            out: queue.Queue[str] = queue.Queue()
            threading.Thread(target=lambda: [out.put(ln.strip()) for ln in probe.stdout], daemon=True).start()
            lines, last, deadline = [], {"estop last", "state last"}, time.monotonic() + 20
            while last and time.monotonic() < deadline:
                estop.put(EmergencyStop(reason="last"))
                state.put(JointState(**pose, backend="last"))
                try:
                    while True:
                        line = out.get(timeout=0.5)
                        if line in ("estop last", "state last"):
                            last.discard(line)
                        else:
                            lines.append(line)
                except queue.Empty:
                    pass
            assert not last, (lines, probe.poll())
    finally:
        probe.terminate()
        probe.communicate(timeout=10)
    return sorted(lines)


def test_commands_stamped_long_ago_or_ahead_are_dropped_unless_a_check_is_off(router_process):
    assert run_probe(router_process, {}) == ["estop now", "state recorded"]
    # the bus setting from the environment turns the age check off for every subscription
    assert run_probe(router_process, {"RGS_STAMP_AGE_S": "0"}) == ["estop now", "estop replayed", "state recorded"]


if __name__ == "__main__":
    parser = argparse.ArgumentParser()
    parser.add_argument("--connect", required=True)
    serve(parser.parse_args().connect)
