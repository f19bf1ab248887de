"""The motion commands through the real `rgs` entry point (tiny training runs)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from services.cli import main
from services.motion.data import read_csv
from services.motion.model import ModelConfig

REQUIRED = (
    "recon_mgd_eye_deg",
    "recon_mgd_head_deg",
    "prior_mgd_eye_deg",
    "prior_mgd_head_deg",
    "best_of_10_mgd_eye_deg",
    "best_of_10_mgd_head_deg",
    "regression_mgd_eye_deg",
    "regression_mgd_head_deg",
    "codes_used",
    "train_seconds",
    "nmi_code_style",
)


@pytest.fixture(scope="module")
def trained(tmp_path_factory) -> tuple[Path, Path]:
    root = tmp_path_factory.mktemp("motion")
    data, ck = root / "shifts.csv", root / "ck"
    assert main(["dataset", "motion", "--out", str(data), "--samples", "160", "--seed", "2"]) == 0
    assert (
        main(
            [
                "train",
                "motion",
                "--data",
                str(data),
                "--out",
                str(ck),
                "--epochs",
                "4",
                "--prior-epochs",
                "2",
                "--no-progress",
            ]
        )
        == 0
    )
    return data, ck


def test_dataset_and_train_write_their_files(trained):
    data, ck = trained
    assert len(read_csv(data)) == 160
    metrics = json.loads((ck / "metrics.json").read_text())
    assert all(k in metrics for k in REQUIRED)
    assert metrics["train_samples"] == 128 and metrics["val_samples"] == 32
    assert (ck / "curves.png").read_bytes()[:4] == b"\x89PNG"
    assert (ck / "command.txt").read_text().startswith("rgs train motion --out")
    curves = json.loads((ck / "curves.json").read_text())
    assert len(curves["stage1"]) == 4 and len(curves["stage2"]) == 2 and len(curves["baseline"]) == 4


def test_eval_prints_the_metrics_as_json(trained, capsys):
    data, ck = trained
    capsys.readouterr()
    assert main(["eval", "motion", "--checkpoint", str(ck), "--data", str(data), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert all(k in out for k in REQUIRED if k != "train_seconds")
    assert out["samples"] == 160 and "gaze_error_deg" in out and "gaze_error_refined_deg" in out


def test_sample_prints_probabilities_and_decoded_codes(trained, capsys):
    _, ck = trained
    capsys.readouterr()
    assert (
        main(
            [
                "sample",
                "motion",
                "--checkpoint",
                str(ck),
                "--eye",
                "0",
                "0",
                "--head",
                "0",
                "5",
                "0",
                "--degrees",
                "--target",
                "1",
                "1",
                "0.1",
                "--n",
                "20",
                "--seed",
                "3",
                "--json",
            ]
        )
        == 0
    )
    out = json.loads(capsys.readouterr().out)
    assert len(out["samples"]) == 20 and sum(out["probs"]) == pytest.approx(1.0, abs=1e-6)
    k = ModelConfig().codes  # the checkpoint was trained with the default sizes
    assert {s["code"] for s in out["samples"]} <= set(range(k)) and len(out["codes"]) == k


def test_plot_draws_the_diversity_figure(trained, tmp_path):
    _, ck = trained
    png = tmp_path / "fig6.png"
    assert main(["plot", "motion", "--checkpoint", str(ck), "--out", str(png)]) == 0
    assert png.read_bytes()[:4] == b"\x89PNG"
    again = tmp_path / "fig5.png"
    assert main(["plot", "motion", "--curves", str(ck / "curves.json"), "--out", str(again)]) == 0
    assert again.exists()


def test_a_broken_checkpoint_is_a_clear_error(tmp_path, capsys, trained):
    data, _ = trained
    (tmp_path / "model.pt").write_bytes(b"garbage")
    assert main(["eval", "motion", "--checkpoint", str(tmp_path), "--data", str(data)]) == 2
    assert "not a readable torch checkpoint" in capsys.readouterr().err
