from __future__ import annotations

import json

from services.cli import main


def test_eval_reasoning_prints_table_and_json(capsys, tmp_path):
    out = tmp_path / "details.json"
    assert main(["eval", "reasoning", "--reasoner", "rules", "--noise", "none", "--json", "--out", str(out)]) == 0
    captured = capsys.readouterr()
    table = json.loads(captured.out)
    assert set(table) == {"H1", "H2", "H3", "H4"}
    for row in table.values():
        assert row["clips"] >= 20 and row["correct"] == row["clips"] and row["rate"] == 1.0
    assert "(H3) Turn-taking" in captured.err and "Success rate" in captured.err
    details = json.loads(out.read_text())
    assert len(details["trials"]) == sum(r["clips"] for r in table.values())


def test_eval_vlm_without_endpoint_is_a_config_error(capsys):
    assert main(["eval", "reasoning", "--reasoner", "vlm"]) == 2
    assert "base_url" in capsys.readouterr().err


def test_dataset_simulate_prints_json_lines(capsys):
    from services.reasoner.evaluate import SUITE

    path = sorted((SUITE / "H1").glob("*.yaml"))[0]
    assert main(["dataset", "simulate", str(path), "--noise", "none"]) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    first = json.loads(lines[0])
    assert first["scene"]["kind"] == "SceneObservation" and first["truth"]


def test_memory_dump(tmp_path, capsys):
    from common.messages import SceneObservation
    from services.memory.settings import Settings as MemorySettings
    from services.memory.store import MemoryStore

    log = tmp_path / "h.log"
    store = MemoryStore(MemorySettings(log_path=str(log)))
    store.add(SceneObservation(cycle=3))
    store.close()
    assert main(["memory", "dump", "--log", str(log)]) == 0
    assert json.loads(capsys.readouterr().out.strip())["cycle"] == 3


def test_eval_reasoning_sweeps_seeds_into_a_summary(capsys, tmp_path):
    out = tmp_path / "sweep.json"
    assert (
        main(
            [
                "eval",
                "reasoning",
                "--reasoner",
                "rules",
                "--noise",
                "none",
                "--seeds",
                "0-1",
                "--json",
                "--out",
                str(out),
            ]
        )
        == 0
    )
    data = json.loads(capsys.readouterr().out)
    assert data["seeds"] == [0, 1] and set(data["per_seed"]) == {"0", "1"}
    for row in data["summary"].values():
        assert row["seeds"] == 2 and row["min"] == row["median"] == row["rate"] == 1.0
    assert json.loads(out.read_text())["summary"] == data["summary"]
    assert main(["eval", "reasoning", "--seeds", "x-1"]) == 2


def test_parse_seeds():
    from services.reasoner.evaluate import parse_seeds

    assert parse_seeds("0-3") == [0, 1, 2, 3] and parse_seeds("1,4") == [1, 4] and parse_seeds("7") == [7]
