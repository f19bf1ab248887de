"""The numpy export the service runs: written with every checkpoint, equal to the torch model,
used only when it matches its model.pt, clear errors for broken files, and no torch in the service."""

from __future__ import annotations

import json
import logging
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from common.errors import ModelError
from common.robot import load_robot
from services.motion.evaluate import tensors
from services.motion.inference import (
    DEFAULT_DIR,
    INFERENCE_FILE,
    NumpyMotion,
    load_inference,
    sha256,
)
from services.motion.model import CHECKPOINT_FILE, ModelConfig, MotionModel, RobotInfo, save_checkpoint
from services.motion.synthetic import generate

OFFSET = (0.08, 0.0, 0.10)
ROOT = Path(__file__).resolve().parents[2]


def _model(seed: int) -> MotionModel:
    torch.manual_seed(seed)
    model = MotionModel(ModelConfig(), OFFSET)
    b = tensors(generate(load_robot("head"), 64, seed=seed))
    model.fit_scalers(b["eye"], b["head"], b["target"], b["y"])
    return model.eval()


@pytest.fixture(scope="module")
def conditions():
    rng = np.random.default_rng(2)
    eyes = rng.uniform(-0.3, 0.3, (8, 2))
    heads = np.c_[rng.uniform(-0.5, 0.5, (8, 2)), rng.uniform(-0.1, 0.1, 8)]
    targets = np.c_[rng.uniform(0.8, 3.0, 8), rng.uniform(-1.0, 1.0, (8, 2))]
    return list(zip(eyes, heads, targets))


def _same(a: NumpyMotion, b: NumpyMotion, conditions) -> None:
    for eye, head, target in conditions:
        f = a.features(eye, head, target)
        np.testing.assert_array_equal(f, b.features(eye, head, target))
        np.testing.assert_array_equal(a.probs(f), b.probs(f))
        np.testing.assert_array_equal(a.decode_all(f), b.decode_all(f))


def test_every_checkpoint_carries_its_export_and_it_equals_the_torch_model(tmp_path, conditions):
    model = _model(0)
    save_checkpoint(tmp_path, model, None, RobotInfo("head", OFFSET))
    assert (tmp_path / INFERENCE_FILE).exists()
    exported = load_inference(tmp_path)
    _same(exported, NumpyMotion.from_model(model), conditions)
    with torch.no_grad():
        for eye, head, target in conditions:
            f = exported.features(eye, head, target)
            ft = torch.tensor(f, dtype=torch.float32)[None]
            np.testing.assert_allclose(exported.decode_all(f), model.decode_all(ft)[0].double().numpy(), atol=1e-5)
            torch_probs = torch.softmax(model.logits(ft), -1)[0].double().numpy()
            np.testing.assert_allclose(exported.probs(f), torch_probs, atol=1e-6)
            for code in range(exported.codes):
                np.testing.assert_allclose(exported.decode(f, code), exported.decode_all(f)[code], atol=1e-12)


def test_a_stale_export_is_not_used(tmp_path, conditions, caplog):
    save_checkpoint(tmp_path, _model(0), None, RobotInfo("head", OFFSET))
    stale = (tmp_path / INFERENCE_FILE).read_bytes()
    retrained = _model(1)
    save_checkpoint(tmp_path, retrained, None, RobotInfo("head", OFFSET))
    (tmp_path / INFERENCE_FILE).write_bytes(stale)  # model.pt replaced, its old export left beside it
    with caplog.at_level(logging.WARNING, logger="services.motion.inference"):
        loaded = load_inference(tmp_path)
    assert "was not made from" in caplog.text
    _same(loaded, NumpyMotion.from_model(retrained), conditions)
    (tmp_path / INFERENCE_FILE).unlink()  # an older checkpoint without an export
    _same(load_inference(tmp_path), NumpyMotion.from_model(retrained), conditions)


def test_an_export_alone_runs_without_its_model_file(tmp_path, conditions):
    model = _model(0)
    save_checkpoint(tmp_path, model, None, RobotInfo("head", OFFSET))
    (tmp_path / CHECKPOINT_FILE).unlink()
    _same(load_inference(tmp_path), NumpyMotion.from_model(model), conditions)
    _same(load_inference(tmp_path / INFERENCE_FILE), NumpyMotion.from_model(model), conditions)


def _rewrite(file: Path, **changes) -> None:
    with np.load(file) as npz:
        arrays = {k: npz[k] for k in npz.files}
    arrays.update(changes)
    for key in [k for k, v in changes.items() if v is None]:
        del arrays[key]
    np.savez(file, **arrays)


@pytest.mark.parametrize(
    ("changes", "reason"),
    [
        ({"meta": np.array(json.dumps({"format": "other", "version": 1}))}, "not an RGS motion inference file"),
        (
            {"meta": np.array(json.dumps({"format": "rgs-motion-inference", "version": 7}))},
            "version 7 is not supported",
        ),
        ({"codebook": None}, "missing array.*codebook"),
        ({"prior.1.b": None}, "missing array prior.1.b"),
        ({"decoder.0.b": np.zeros(3)}, r"decoder.0: weight \(\d+, \d+\) and bias \(3,\)"),
        ({"codebook": np.zeros((6, 5))}, "do not chain"),
        ({"prior.2.w": np.zeros((64, 4)), "prior.2.b": np.zeros(4)}, "prior gives 4 probabilities for 6 codes"),
        ({"f_std": np.full(13, np.nan)}, "NaN or infinity in f_std"),
    ],
)
def test_a_broken_export_names_what_is_wrong(tmp_path, changes, reason):
    save_checkpoint(tmp_path, _model(0), None, RobotInfo("head", OFFSET))
    file = tmp_path / INFERENCE_FILE
    (tmp_path / CHECKPOINT_FILE).unlink()
    _rewrite(file, **changes)
    with pytest.raises(ModelError, match=reason):
        load_inference(tmp_path)


def test_an_unreadable_export_is_a_clear_error(tmp_path):
    (tmp_path / INFERENCE_FILE).write_bytes(b"not an archive")
    with pytest.raises(ModelError, match="not a readable numpy archive"):
        load_inference(tmp_path)


def test_the_shipped_export_was_made_from_the_shipped_model():
    meta = json.loads(str(np.load(DEFAULT_DIR / INFERENCE_FILE)["meta"]))
    assert meta["source_sha256"] == sha256(DEFAULT_DIR / CHECKPOINT_FILE)


def test_the_motion_service_runs_without_torch():
    """The service builds and plans a shift with torch never imported: a restart skips its import."""
    code = (
        "import sys\n"
        "from services.motion.node import build_service\n"
        "from services.motion.settings import Settings\n"
        "shift = build_service(Settings()).generator.shift((0, 0), (0, 0.087, 0), (1.0, 0.4, 0.1))\n"
        "print(shift.code is not None, 'torch' in sys.modules)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    assert out.stdout.split() == ["True", "False"]
