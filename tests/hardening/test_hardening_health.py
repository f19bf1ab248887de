"""Health beyond liveliness, seen from outside: a real ``rgs router``, real service processes,
and ``rgs status --json`` as an operator runs it.

A process frozen with SIGSTOP keeps its liveliness token (its session's lease has not run out)
but its heartbeat stops: status calls it stalled, and alive again after SIGCONT. A service whose
handler blocks, or one that owes an output and never puts it while its inputs arrive, is
stalled too; the same service with no input is idle, not stalled.

Run as a script, this file is the small service of those tests (``--mode``).
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
RGS = [sys.executable, "-m", "services"]
ENV = {**os.environ, "PYTHONPATH": str(ROOT)}


def status(endpoint: str, *extra: str) -> dict:
    result = subprocess.run(
        RGS + ["status", "--json", "--connect", endpoint, *extra], capture_output=True, text=True, timeout=60, env=ENV
    )
    assert result.returncode == 0, result.stderr
    return json.loads(result.stdout)


def wait_state(endpoint: str, service: str, state: str, tries: int = 6) -> dict:
    """Run status until ``service`` is in ``state`` (each run waits on the bus, never a sleep here)."""
    seen = []
    for _ in range(tries):
        report = status(endpoint)
        entry = report["services"].get(service, {"state": "gone"})
        seen.append((entry["state"], entry.get("reasons")))
        if entry["state"] == state:
            return entry
    raise AssertionError(f"{service} never {state}: {seen}")


def start(cmd: list[str]) -> subprocess.Popen:
    return subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=ENV)


def stop(proc: subprocess.Popen) -> None:
    if proc.poll() is None:
        os.kill(proc.pid, signal.SIGCONT)
        proc.terminate()
        try:
            proc.wait(timeout=3)  # a probe whose handler blocks may not close its session
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


@pytest.fixture
def processes() -> Iterator[Callable[[list[str]], subprocess.Popen]]:
    procs: list[subprocess.Popen] = []

    def launch(cmd: list[str]) -> subprocess.Popen:
        procs.append(start(cmd))
        return procs[-1]

    yield launch
    for proc in reversed(procs):
        stop(proc)


@pytest.mark.slow
def test_a_real_service_is_alive_with_counts_stalled_when_frozen_and_alive_again(router_process, processes):
    from common.bus import open_node, wait_for_service
    from common.config import BusConfig
    from common.keys import Keys
    from common.messages import Candidate, SceneObservation

    memory = processes(RGS + ["run", "memory", "--connect", router_process, "--log-path", ""])
    with open_node(BusConfig(connect=[router_process]), "tester") as tester:
        assert wait_for_service(tester.session, Keys(), "memory", 30), memory.stderr
        scenes = tester.publisher("scene", SceneObservation)
        assert scenes.wait_for_subscribers(10)
        person = Candidate(mark=1, category="person", track_id="t1", box=(0, 0, 9, 9), point_2d=(5, 5))
        for cycle in range(5):  # stamped long ago, as a replayed suite is: scenes are not age-checked
            scenes.put(SceneObservation(cycle=cycle, stamp_ns=1_000_000 + cycle, candidates=[person]))
        entry = wait_state(router_process, "memory", "alive")
        for _ in range(6):  # the counts arrive with the next heartbeat
            if entry["topics"].get("scene", {}).get("received") == 5:
                break
            entry = wait_state(router_process, "memory", "alive")
        assert entry["topics"]["scene"]["received"] == 5 and entry["pid"] == memory.pid
        assert entry["last_input_ns"] is not None and entry["uptime_s"] > 0

        os.kill(memory.pid, signal.SIGSTOP)
        t0 = time.monotonic()
        frozen = wait_state(router_process, "memory", "stalled")
        assert "heartbeat" in " ".join(frozen["reasons"])
        assert time.monotonic() - t0 < 8  # within about 3 s (the heartbeat window) of the stop
        assert "memory" not in status(router_process)["alive"]

        os.kill(memory.pid, signal.SIGCONT)
        wait_state(router_process, "memory", "alive")

    memory.terminate()
    assert memory.wait(timeout=10) == 0
    gone = status(router_process, "--profile", "pc")
    assert gone["services"]["memory"]["state"] == "gone" and "memory" in gone["gone"]


# --------------------------------------------------------------------------- the small service


def serve(mode: str, endpoint: str) -> None:
    """Reads scenes, owes a target for each: ``ok`` answers, ``silent`` never does, ``block``
    never returns from its handler."""
    from common.bus import open_node
    from common.config import BusConfig
    from common.messages import GazeTarget, SceneObservation

    bus = BusConfig(connect=[endpoint], handler_stall_s=1.0)
    with open_node(bus, f"probe-{mode}") as node:
        targets = node.publisher("target", GazeTarget)
        if mode != "block":  # a blocked handler is found with no declaration
            node.health.expect_output("target", within_s=1.0, inputs=("scene",))
        forever = threading.Event()

        def on_scene(scene: SceneObservation, key: str) -> None:
            node.health.note("scenes_seen")
            if mode == "ok":
                targets.put(GazeTarget(cycle=scene.cycle, source="hold"))
            elif mode == "block":
                forever.wait()

        node.subscribe("scene", SceneObservation, on_scene)
        print("ready", flush=True)
        node.wait_until_stopped()


def feed_scenes_until(endpoint: str, service: str, state: str) -> dict:
    """Scenes every 0.1 s from a client while status runs, until ``service`` is in ``state``."""
    from common.bus import open_node
    from common.config import BusConfig
    from common.messages import SceneObservation

    done = threading.Event()
    with open_node(BusConfig(connect=[endpoint]), "feeder") as feeder:
        scenes = feeder.publisher("scene", SceneObservation)
        assert scenes.wait_for_subscribers(10)

        def feed() -> None:
            cycle = 0
            while not done.wait(0.1):
                scenes.put(SceneObservation(cycle=cycle))
                cycle += 1

        thread = threading.Thread(target=feed, daemon=True)
        thread.start()
        try:
            return wait_state(endpoint, service, state)
        finally:
            done.set()
            thread.join()


@pytest.mark.parametrize("mode", ["silent", "block"])
def test_a_service_that_gets_input_and_puts_nothing_is_stalled_but_idle_is_alive(router_process, processes, mode):
    probe = processes([sys.executable, __file__, "--mode", mode, "--connect", router_process])
    assert probe.stdout.readline().strip() == "ready", probe.stderr.read()
    name = f"probe-{mode}"
    idle = wait_state(router_process, name, "alive")  # no input: nothing owed
    assert idle["stalled"] == []
    entry = feed_scenes_until(router_process, name, "stalled")
    reasons = " ".join(entry["reasons"])
    if mode == "silent":
        assert "no target" in reasons and "scene" in reasons
        assert entry["notes"]["scenes_seen"] >= 1
    else:
        assert "handler for scene busy" in reasons


def test_a_service_that_answers_stays_alive_under_input(router_process, processes):
    probe = processes([sys.executable, __file__, "--mode", "ok", "--connect", router_process])
    assert probe.stdout.readline().strip() == "ready", probe.stderr.read()
    from common.bus import open_node
    from common.config import BusConfig
    from common.messages import SceneObservation

    with open_node(BusConfig(connect=[router_process]), "feeder") as feeder:
        scenes = feeder.publisher("scene", SceneObservation)
        assert scenes.wait_for_subscribers(10)
        for cycle in range(20):
            scenes.put(SceneObservation(cycle=cycle))
        entry = wait_state(router_process, "probe-ok", "alive")
        for _ in range(8):  # a heartbeat sent before the scenes came has no target yet
            if entry["topics"].get("target", {}).get("published") == 20:
                break
            entry = wait_state(router_process, "probe-ok", "alive")
    assert entry["topics"]["scene"]["received"] == 20
    assert entry["topics"].get("target", {}).get("published") == 20, entry["topics"]


if __name__ == "__main__":
    parser = argparse.ArgumentParser()
    parser.add_argument("--mode", choices=["ok", "silent", "block"], required=True)
    parser.add_argument("--connect", required=True)
    cli = parser.parse_args()
    serve(cli.mode, cli.connect)
