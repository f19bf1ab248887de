"""``rgs bench system``: a short real run writes every figure it promises."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]


def test_the_bench_scene_has_something_happen_in_every_cycle_but_the_first():
    from services.system_bench import bench_scenario

    scene = bench_scenario(12, 1.0)
    assert scene.cycle_s == 1.0 and sorted(ev.cycle for ev in scene.events) == list(range(1, 12))


@pytest.mark.slow
def test_a_short_bench_writes_latency_lost_cycles_and_the_transport_cost(tmp_path):
    out = tmp_path / "system.json"
    cmd = [sys.executable, "-m", "services", "bench", "system", "--cycles", "3", "--pairs", "5", "--out", str(out)]
    done = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=240)
    assert done.returncode == 0, done.stdout[-2000:] + done.stderr[-2000:]
    result = json.loads(out.read_text())
    pipeline, transport = result["pipeline"], result["transport"]
    assert set(pipeline["latency"]) == {"perception", "reasoner", "motion", "actuator", "end_to_end"}
    assert pipeline["latency"]["reasoner"]["n"] >= 1 and pipeline["latency"]["reasoner"]["p50_ms"] is not None
    assert isinstance(pipeline["lost_cycles"], int) and len(pipeline["per_cycle"]) == 3
    assert transport["project"]["n"] + transport["lost"]["project"] == 5
    assert transport["raw_zenoh"]["p50_ms"] is not None and "overhead_p50_percent" in transport


def test_two_hosts_bench_is_skipped_with_its_reason_where_namespaces_are_not_allowed(monkeypatch, capsys):
    import services.two_hosts
    from services.cli import main

    monkeypatch.setattr(services.two_hosts, "unavailable", lambda: "needs root to make network namespaces")
    assert main(["bench", "system", "--two-hosts", "--json"]) == 0
    assert json.loads(capsys.readouterr().out.strip().splitlines()[-1]) == {
        "skipped": "needs root to make network namespaces"
    }
