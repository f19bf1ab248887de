"""The quick start's first command: ``rgs demo`` runs the whole system and writes its report."""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap

import pytest

SCENE = textwrap.dedent(
    """
    name: demo-smoke
    regularity: H2
    cycles: 4
    people:
      - {id: alice, head: [1.25, 0.30, 0.12]}
      - {id: bob, head: [1.35, -0.36, 0.14], present_from: 2}
    objects:
      - {id: cup, label: red cup, position: [0.65, -0.12, -0.25]}
    events:
      - {cycle: 1, actor: alice, action: speak, text: "hello robot"}
    expect: {t0: 2, target: bob}
    """
)


@pytest.mark.slow
def test_demo_runs_end_to_end_and_writes_its_report(tmp_path):
    scenario = tmp_path / "scene.yaml"
    scenario.write_text(SCENE)
    out = tmp_path / "demo"
    result = subprocess.run(
        [sys.executable, "-m", "services", "demo", "--scenario", str(scenario), "--out", str(out)],
        capture_output=True,
        text=True,
        timeout=240,
    )
    assert result.returncode == 0, result.stderr[-2000:]
    assert f"output written to {out.resolve()}" in result.stdout
    rows = [json.loads(line) for line in (out / "timeline.jsonl").read_text().splitlines()]
    assert [r["cycle"] for r in rows] == [0, 1, 2, 3]
    for row in rows:
        assert row["target"]["source"] in ("rules", "hold")
        assert (out / row["frame"]).exists()
    # the motion model planned shifts from codes: a cycle's own, or the reflex layer's between cycles
    # (a newcomer the reflex already turned to is only fixated by the cycle's decision)
    codes = [r["shift"]["code"] for r in rows if "shift" in r]
    codes += [b["code"] for r in rows for b in r.get("between", []) if b["kind"] == "shift"]
    assert any(code is not None for code in codes), rows
    assert (out / "joints.png").exists() and len((out / "joints.csv").read_text().splitlines()) > 50
    assert "| cycle |" in (out / "summary.md").read_text()
