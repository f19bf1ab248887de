"""``rgs train motion --seeds``: one model per seed, mean ± sd over the seeds, a held-out population
(tiny epochs; the figures themselves come from the full run in docs/motion.md)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from services.cli import main
from services.motion.seeds import parse_seeds


def test_seeds_report_mean_and_sd_on_validation_and_a_held_out_population(tmp_path, capsys):
    out = tmp_path / "seeds"
    args = ["train", "motion", "--seeds", "3-4", "--out", str(out), "--samples", "60", "--heldout-samples", "40"]
    assert main(args + ["--epochs", "1", "--prior-epochs", "1", "--heldout-seed", "9", "--json"]) == 0
    printed = capsys.readouterr().out
    summary = json.loads((out / "seeds.json").read_text())
    assert json.loads(printed[: printed.rindex("}") + 1]) == summary
    assert summary["seeds"] == [3, 4] and summary["heldout_seed"] == 9
    per_seed = [json.loads((out / f"seed-{s}" / "heldout.json").read_text()) for s in (3, 4)]
    assert all(m["samples"] == 40 for m in per_seed)
    recon = summary["heldout"]["figures"]["recon_mgd_eye_deg"]
    values = [m["recon_mgd_eye_deg"] for m in per_seed]
    assert recon["mean"] == pytest.approx(np.mean(values)) and recon["sd"] == pytest.approx(np.std(values, ddof=1))
    ratio = summary["validation"]["ratios"]["prior / regression eye"]
    assert ratio["target"] == "<= 1" and len(ratio["per_seed"]) == 2 and isinstance(ratio["met"], bool)
    assert (out / "seed-3" / "model.pt").exists() and (out / "seed-4" / "metrics.json").exists()


def test_seed_lists_and_bad_seed_flags(tmp_path, capsys):
    assert parse_seeds("0-4") == [0, 1, 2, 3, 4] and parse_seeds("0-2,7") == [0, 1, 2, 7]
    for bad in ("4-0", "x", "3", "1,1"):
        assert main(["train", "motion", "--seeds", bad, "--out", str(tmp_path / "x")]) == 2
        assert "--seeds" in capsys.readouterr().err
    assert main(["train", "motion", "--seeds", "6-8", "--out", str(tmp_path / "y")]) == 2
    assert "--heldout-seed 7 is one of the training seeds" in capsys.readouterr().err
