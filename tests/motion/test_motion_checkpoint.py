"""The shipped checkpoint: small, loadable, and its metrics reproduce on the regenerated data."""

from __future__ import annotations

import json

import pytest

from common.robot import load_robot
from services.motion.data import split_indices
from services.motion.evaluate import evaluate
from services.motion.model import DEFAULT_DIR, load_default
from services.motion.pose import limits_tensor
from services.motion.synthetic import generate


@pytest.fixture(scope="module")
def shipped():
    return load_default(), json.loads((DEFAULT_DIR / "metrics.json").read_text())


def test_shipped_files_are_small_and_complete(shipped):
    total = sum(p.stat().st_size for p in DEFAULT_DIR.iterdir())
    assert total < 1_000_000
    assert {"model.pt", "metrics.json", "curves.png", "command.txt"} <= {p.name for p in DEFAULT_DIR.iterdir()}
    ck, metrics = shipped
    assert (DEFAULT_DIR / "command.txt").read_text().strip() == metrics["command"] == ck.meta["command"]
    assert ck.baseline is not None


def test_shipped_metrics_reproduce_on_the_regenerated_validation_split(shipped):
    ck, metrics = shipped
    robot = load_robot("head")
    data = generate(robot, 805, seed=metrics["train_config"]["seed"])
    _, val = split_indices(len(data), metrics["train_config"]["val_fraction"], metrics["train_config"]["seed"])
    again = evaluate(
        ck.model, ck.baseline, data.subset(val), limits_tensor(robot), seed=metrics["train_config"]["seed"]
    )
    for key in (
        "recon_mgd_eye_deg",
        "prior_mgd_head_deg",
        "best_of_10_mgd_eye_deg",
        "regression_mgd_head_deg",
        "nmi_code_style",
        "gaze_error_refined_deg",
    ):
        assert again[key] == pytest.approx(metrics[key], abs=1e-6), key
    assert again["codes_used"] == metrics["codes_used"]
