"""The memory service against forged cycles and stamps and damaged journals, from outside:
a real ``rgs router`` process, the memory service and ``rgs memory dump`` as processes."""

from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

from common.bus import open_node
from common.config import BusConfig
from common.messages import GazeTarget, InteractionHistory, SceneObservation, now_ns
from services.memory.journal import Journal, read_journal

REPO = Path(__file__).resolve().parents[2]
POISON = 2**62


def scene(cycle: int, stamp_ns: int | None = None) -> SceneObservation:
    return SceneObservation(cycle=cycle, stamp_ns=stamp_ns or now_ns(), description=f"cycle {cycle}")


def target(cycle: int, stamp_ns: int | None = None) -> GazeTarget:
    return GazeTarget(cycle=cycle, stamp_ns=stamp_ns or now_ns(), mark=1, category="person", source="rules")


def rgs(*args: str, timeout: float = 60) -> subprocess.CompletedProcess:
    env = dict(os.environ, PYTHONPATH=str(REPO))
    env.pop("RGS_CONFIG", None)
    return subprocess.run(
        [sys.executable, "-m", "services", *args], env=env, capture_output=True, text=True, timeout=timeout
    )


class MemoryProcess:
    def __init__(self, endpoint: str, log: Path, k: int = 5):
        env = dict(os.environ, PYTHONPATH=str(REPO))
        env.pop("RGS_CONFIG", None)
        cmd = ["run", "memory", "--connect", endpoint, "--log-path", str(log), "--k", str(k)]
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "services", *cmd], env=env, stderr=subprocess.PIPE, text=True
        )

    def stop(self) -> str:
        self.proc.terminate()
        _, err = self.proc.communicate(timeout=20)
        return err


def history_until(node, last: int, timeout_s: float = 10.0, with_target: bool = False) -> InteractionHistory:
    """GET the history until its newest cycle is ``last`` (the service got everything sent) and,
    ``with_target``, that cycle's target too (a scene and its target arrive one after the other)."""
    deadline = time.monotonic() + timeout_s
    hist = None
    while time.monotonic() < deadline:
        hist = node.get("history", InteractionHistory, timeout_s=1.0)
        if hist is not None and hist.last_cycle == last and (not with_target or hist.previous_target is not None):
            return hist
    raise AssertionError(f"history never reached cycle {last}: {hist}")


def test_a_forged_cycle_or_stamp_neither_poisons_the_memory_nor_its_journal(router_process, tmp_path):
    log = tmp_path / "history.log"
    memory = MemoryProcess(router_process, log)
    try:
        with open_node(BusConfig(connect=[router_process]), "tester") as node:
            assert node.wait_for_queryable("history", 20)
            scenes, targets = node.publisher("scene", SceneObservation), node.publisher("target", GazeTarget)
            assert scenes.wait_for_subscribers(5) and targets.wait_for_subscribers(5)
            for c in range(3):
                scenes.put(scene(c))
                targets.put(target(c))
            history_until(node, 2)
            targets.put(target(POISON))  # a cycle far ahead
            targets.put(target(3, stamp_ns=POISON))  # a stamp far in the future
            scenes.put(scene(POISON, stamp_ns=POISON))
            for c in range(3, 8):
                scenes.put(scene(c))
                targets.put(target(c))
            hist = history_until(node, 7, with_target=True)
            assert [e.cycle for e in hist.entries] == [3, 4, 5, 6, 7]
            assert hist.previous_target.stamp_ns < POISON
    finally:
        err = memory.stop()
    assert " W services.memory" in err or " W common.history" in err, err
    assert "rejected a target: cycle" in err
    assert all(m.cycle < 100 and m.stamp_ns < POISON for m in read_journal(log).messages)
    restarted = MemoryProcess(router_process, log)
    try:
        with open_node(BusConfig(connect=[router_process]), "tester") as node:
            assert node.wait_for_queryable("history", 20)
            assert history_until(node, 7).entries[-1].cycle == 7
    finally:
        restarted.stop()


@pytest.mark.parametrize("where", ["first", "middle", "last"])
def test_a_journal_holding_an_outlier_resumes_without_it(router_process, tmp_path, where):
    log = tmp_path / "history.log"
    journal = Journal(log)
    journal.load()
    records = [m for c in range(10) for m in (scene(c), target(c))]
    at = {"first": 0, "middle": 10, "last": len(records)}[where]
    records.insert(at, target(POISON))
    for m in records:
        journal.append(m)
    journal.close()
    memory = MemoryProcess(router_process, log)
    try:
        with open_node(BusConfig(connect=[router_process]), "tester") as node:
            assert node.wait_for_queryable("history", 20)
            assert [e.cycle for e in history_until(node, 9).entries] == [5, 6, 7, 8, 9]
            scenes = node.publisher("scene", SceneObservation)
            assert scenes.wait_for_subscribers(5)
            scenes.put(scene(10))  # later genuine cycles are taken
            assert history_until(node, 10).previous_scene.cycle == 10
    finally:
        err = memory.stop()
    assert "left out 1 of 21 records" in err


def test_one_bit_flip_loses_one_record_only(tmp_path):
    log = tmp_path / "history.log"
    journal = Journal(log, compact_every=10_000)
    journal.load()
    offsets = []
    for c in range(208):
        offsets.append(log.stat().st_size)
        journal.append(scene(c))
    journal.close()
    data = bytearray(log.read_bytes())
    data[offsets[99] + 20] ^= 0x10  # one bit in record 100
    log.write_bytes(bytes(data))
    out = rgs("memory", "dump", "--log", str(log))
    assert out.returncode == 0, out.stderr
    cycles = [int(line.split('"cycle": ')[1].split(",")[0]) for line in out.stdout.splitlines()]
    assert cycles == [c for c in range(208) if c != 99]
    assert '"skipped": 1' in out.stderr and f'"offset": {offsets[99]}' in out.stderr
    for flip in (offsets[50], offsets[50] + 5):  # in the sync marker, in the length
        data2 = bytearray(data)
        data2[flip] ^= 0x01
        log.write_bytes(bytes(data2))
        assert len(read_journal(log).messages) == 206


def test_a_file_that_is_not_a_journal_is_refused_and_left_alone(router_process, tmp_path):
    notes = tmp_path / "notes.txt"
    notes.write_text("my notes, not a memory log\n" * 10)
    before = notes.read_bytes()
    out = rgs("run", "memory", "--connect", router_process, "--log-path", str(notes), timeout=60)
    assert out.returncode == 2 and "not a memory log" in out.stderr and "Traceback" not in out.stderr
    assert notes.read_bytes() == before


@pytest.mark.parametrize("what", ["directory", "missing", "garbage", "empty-header"])
def test_memory_dump_of_a_bad_path_is_one_line(tmp_path, what):
    path = tmp_path / "x"
    if what == "directory":
        path.mkdir()
    elif what == "garbage":
        path.write_bytes(os.urandom(300))
    elif what == "empty-header":
        path.write_bytes(b"RGSJRNL1")
    out = rgs("memory", "dump", "--log", str(path))
    if what == "empty-header":
        assert out.returncode == 0 and out.stdout == ""
        return
    assert out.returncode == 2 and "Traceback" not in out.stderr
    assert len(out.stderr.strip().splitlines()) == 1 and str(path) in out.stderr
