"""``rgs eval system --live``: the real services in real time score a rendered scenario, and a
service that dies fails the run by name."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from tests.scenes import newcomer_scene

SCENE = newcomer_scene("live-smoke", speak_cycle=0)


def _eval_live(tmp_path, *extra: str) -> tuple[subprocess.CompletedProcess, object]:
    suite = tmp_path / "suite"
    suite.mkdir()
    (suite / "live-smoke.yaml").write_text(SCENE)
    out = tmp_path / "live.json"
    cmd = [sys.executable, "-m", "services", "eval", "system", "--live", "--limit", "1", "--suite", str(suite)]
    result = subprocess.run(cmd + ["--out", str(out), *extra], capture_output=True, text=True, timeout=180)
    return result, out


@pytest.mark.slow
def test_live_eval_runs_the_services_in_real_time_and_scores_the_trial(tmp_path):
    result, out = _eval_live(tmp_path)
    assert result.returncode == 0, result.stdout[-2000:] + result.stderr[-2000:]
    assert "[1/1] live-smoke: expected bob at 3/4" in result.stdout
    assert "Social orienting reflex" in result.stdout and "window_to_scene" in result.stdout
    data = json.loads(out.read_text())
    assert data["mode"] == "live" and data["fps"] == 15
    assert data["capture_render"] == "ahead"  # the scenario rendered before its clock started, played in real time
    (trial,) = data["trials"]
    assert len(trial["chosen"]) == 4 and set(trial["sources"]) <= {"rules", "hold"}
    (run,) = data["runs"]
    assert run["scenes"] == 4 and run["targets"] == 4
    for row in run["cycles"]:
        assert row["scene"] and row["target"]
        for key in ("window_to_scene", "scene_received", "target_received", "skipped_color", "dropped_audio"):
            assert key in row, (key, row)
        assert row["timings_ms"]["frames_sampled"] >= 1
    assert data["latency_ms"]["window_to_scene"]["n"] == 4
    assert data["inputs"]["frames_received"] >= 4
    logs = out.with_suffix("") / "01-live-smoke" / "logs"
    assert {p.name for p in logs.iterdir()} == {"capture.log", "memory.log", "perception.log", "reasoner.log"}


@pytest.mark.slow
def test_a_service_that_dies_fails_the_live_eval_by_name(tmp_path):
    config = tmp_path / "rgs.yaml"
    config.write_text("perception: {cycle_s: -1}\n")  # perception refuses its settings and exits
    result, out = _eval_live(tmp_path, "--config", str(config))
    assert result.returncode == 2
    assert "live-smoke: perception exited with code 2" in result.stderr
    assert not out.exists()
