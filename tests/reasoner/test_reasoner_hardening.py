"""A real reasoner process through a real ``rgs router`` against hostile input: an endpoint that
echoes the API key, forged and ancient scene cycles, stamps far from its clock."""

from __future__ import annotations

import json
import os
import queue
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import msgpack
import pytest

from common.bus import open_node, wait_for_service
from common.config import BusConfig
from common.messages import GazeTarget, SceneObservation, now_ns, to_plain
from common.scenario import parse_scenario
from services.reasoner.vlm_double import ChatServer, Reply
from simulation.observations import NoiseConfig, simulate

SECRET = "sk-live-9f8e7d6c5b4a-do-not-log"
SCENARIO = parse_scenario(
    {
        "name": "hardening",
        "cycles": 2,
        "people": [{"id": "alice", "head": [1.2, 0.3, 0.1]}],
        "objects": [{"id": "cup", "label": "red cup", "position": [0.6, -0.1, -0.2]}],
    }
)
SCENE = simulate(SCENARIO, NoiseConfig.preset("none"), seed=0)[0].scene


class Reasoner:
    """``rgs run reasoner`` with its log in a file; scenes put as plain maps, targets collected."""

    def __init__(self, endpoint: str, tmp: Path, *flags: str, env: dict | None = None):
        self.log_path = tmp / "reasoner.log"
        self._log = self.log_path.open("w")
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "services", "run", "reasoner", "--connect", endpoint, "--log-level", "INFO", *flags],
            stdout=self._log,
            stderr=subprocess.STDOUT,
            env={**os.environ, **(env or {})},
        )
        self._stack = open_node(BusConfig(connect=[endpoint]), "tester")
        self.node = self._stack.__enter__()
        self.targets: queue.Queue[GazeTarget] = queue.Queue()
        self.node.subscribe("target", GazeTarget, lambda msg, key: self.targets.put(msg))
        assert wait_for_service(self.node.session, self.node.keys, "reasoner", timeout_s=60.0), self.log()
        assert self.node.publisher("scene", SceneObservation).wait_for_subscribers(10.0)

    def put(self, cycle: int, **fields) -> None:
        data = to_plain(SCENE.model_copy(update={"cycle": cycle, "stamp_ns": now_ns()}))
        data.update(fields)
        self.node.session.put(self.node.key("scene"), msgpack.packb(data, use_bin_type=True))

    def target(self) -> GazeTarget:
        try:
            return self.targets.get(timeout=20.0)
        except queue.Empty:
            raise AssertionError(self.log()[-3000:]) from None

    def log(self) -> str:
        self._log.flush()
        return self.log_path.read_text()

    def close(self) -> str:
        self._stack.__exit__(None, None, None)
        self.proc.terminate()
        self.proc.wait(timeout=15)
        self._log.close()
        return self.log_path.read_text()


ECHOES = [
    lambda body: Reply(401, raw=json.dumps({"error": f"invalid key {SECRET}"}).encode()),
    lambda body: Reply(400, raw=f"bad request; headers were Authorization: Bearer {SECRET}".encode()),
    lambda body: Reply(content=f"I cannot answer, your key is {SECRET}"),
    lambda body: Reply(500, raw=json.dumps({"echo": {"authorization": f"Bearer {SECRET}"}}).encode()),
]


def test_an_endpoint_echoing_the_api_key_never_gets_it_logged(router_process):
    turn = iter(range(100))

    def policy(body):
        i = next(turn)
        if i < len(ECHOES):
            return ECHOES[i](body)
        mark = (
            body["response_format"]["json_schema"]["schema"]["properties"]["mark"]["enum"][0]
            if "response_format" in body
            else 1
        )
        return Reply(content=json.dumps({"mark": mark, "category": "person", "reason": f"echo {SECRET}"}))

    with ChatServer(policy) as server, tempfile.TemporaryDirectory() as tmp:
        r = Reasoner(
            router_process,
            Path(tmp),
            "--backend", "vlm", "--base-url", server.base_url, "--model", "m", "--budget-s", "2",
            env={"RGS_REASONER_API_KEY": SECRET},
        )  # fmt: skip
        try:
            reasons = []
            for cycle in range(len(ECHOES) + 2):
                r.put(cycle)
                reasons.append(r.target().reason)
        finally:
            log = r.close()
    assert "falling back" in log  # the faults were logged ...
    assert SECRET not in log and not any(SECRET in reason for reason in reasons)  # ... without the key
    assert "[redacted]" in log


def test_forged_and_ancient_scene_cycles_do_not_poison_the_reasoner(router_process):
    with tempfile.TemporaryDirectory() as tmp:
        r = Reasoner(router_process, Path(tmp), "--backend", "rules", "--history-timeout-s", "0.01")
        try:
            for cycle in (300, 301):
                r.put(cycle)
                assert r.target().cycle == cycle
            hour = 3600 * 10**9
            r.put(2**62)
            r.put(5)
            r.put(302, stamp_ns=time.time_ns() + hour)
            r.put(302, stamp_ns=time.time_ns() - hour)
            for cycle in (302, 303):
                r.put(cycle)
                target = r.target()
                assert target.cycle == cycle and target.source == "rules"
            assert r.targets.empty()
        finally:
            log = r.close()
    warnings = [line for line in log.splitlines() if " W " in line]
    assert any(f"cycle {2**62}" in line for line in warnings) and any("stamp" in line for line in warnings)
    assert "Traceback" not in log


@pytest.mark.parametrize(
    ("args", "flag"),
    [
        (("eval", "reasoning", "--seeds", "x-y"), "seed"),
        (("eval", "reasoning", "--suite", "/nonexistent/suite"), "suite"),
        (("bench", "reasoning", "--per", "0"), "--per"),
        (("dataset", "reasoning-suite", "--per", "-1", "--out", "OUT"), "--per"),
        (("dataset", "simulate", "/nonexistent.yaml"), "nonexistent"),
        (
            ("eval", "reasoning", "--budget-s", "nan", "--reasoner", "vlm", "--base-url", "http://127.0.0.1:9/v1"),
            "budget",
        ),
    ],
)
def test_reasoner_commands_give_one_line_errors(tmp_path, args, flag):
    args = tuple(str(tmp_path / "suite") if a == "OUT" else a for a in args)
    result = subprocess.run([sys.executable, "-m", "services", *args], capture_output=True, text=True, timeout=120)
    lines = result.stderr.strip().splitlines()
    assert result.returncode != 0 and "Traceback" not in result.stderr, result.stderr[-2000:]
    assert len(lines) == 1 and flag in lines[0], result.stderr[-2000:]


def test_a_candidate_beyond_reach_is_never_the_target():
    from common.messages import Candidate, SceneEvent, SceneObservation
    from services.reasoner.core import Reasoner
    from services.reasoner.settings import Settings

    def person(mark: int, track: str, point: tuple[float, float, float]) -> Candidate:
        return Candidate(
            mark=mark, category="person", track_id=track, box=(0, 0, 10, 10), point_2d=(5, 2), point_3d=point
        )

    reasoner = Reasoner(Settings(backend="rules"))
    near, forged = person(1, "p1", (1.3, 0.3, 0.1)), person(2, "p9", (999.0, -999.0, 999.0))
    targets = []
    for cycle in range(4):  # the forged one enters and speaks: H2 and H3 would both pick it
        events = [SceneEvent(type="entered", actor="p9"), SceneEvent(type="speaking", actor="p9", text="hi")]
        scene = SceneObservation(cycle=cycle, candidates=[near, forged], events=events if cycle == 1 else [])
        targets.append(reasoner.reason(scene))
    reasoner.close()
    assert all(t.track_id != "p9" for t in targets)
    assert reasoner.stats["out_of_reach"] == 4
