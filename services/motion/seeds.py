"""Training over several seeds: each seed draws its own population and split and trains the
model, its prior and the regression baseline; every model is also scored on a held-out
population drawn with a seed no model trained on. Metrics are reported as mean ± sd over the
seeds, with the issue's targets checked on the mean.

Ratios are taken per seed, then averaged: reconstruction / regression, prior (arg-max) /
regression, best of 10 / reconstruction (eye and head each), and NMI(code, style).
"""

from __future__ import annotations

import json
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from multiprocessing import get_context
from pathlib import Path
from typing import Any

import numpy as np

from common.errors import ConfigError
from services.motion.synthetic import DEFAULT_CODES

# (name, metric, reference metric or None, target: ratio <= value, or NMI >= value)
RATIOS: tuple[tuple[str, str, str | None, str, float], ...] = (
    ("recon / regression eye", "recon_mgd_eye_deg", "regression_mgd_eye_deg", "<=", 0.6),
    ("recon / regression head", "recon_mgd_head_deg", "regression_mgd_head_deg", "<=", 0.6),
    ("prior / regression eye", "prior_mgd_eye_deg", "regression_mgd_eye_deg", "<=", 1.0),
    ("prior / regression head", "prior_mgd_head_deg", "regression_mgd_head_deg", "<=", 1.0),
    ("best of 10 / recon eye", "best_of_10_mgd_eye_deg", "recon_mgd_eye_deg", "<=", 1.1),
    ("best of 10 / recon head", "best_of_10_mgd_head_deg", "recon_mgd_head_deg", "<=", 1.1),
    ("NMI(code, style)", "nmi_code_style", None, ">=", 0.3),
)
FIGURES = (
    "recon_mgd_eye_deg",
    "recon_mgd_head_deg",
    "prior_mgd_eye_deg",
    "prior_mgd_head_deg",
    "regression_mgd_eye_deg",
    "regression_mgd_head_deg",
    "best_of_10_mgd_eye_deg",
    "best_of_10_mgd_head_deg",
    "nmi_code_style",
    "codes_used",
    "gaze_error_refined_deg",
)


def parse_seeds(text: str) -> list[int]:
    """'0-4' → [0, 1, 2, 3, 4]; '0,2,5' → [0, 2, 5]; ranges and lists mix ('0-2,7')."""
    seeds: list[int] = []
    try:
        for part in text.split(","):
            lo, _, hi = part.strip().partition("-")
            a, b = int(lo), int(hi) if hi else int(lo)
            if a < 0 or b < a:
                raise ValueError
            seeds += range(a, b + 1)
    except ValueError:
        raise ConfigError(f"--seeds {text!r}: give seeds >= 0 as a range or a list, e.g. 0-4 or 0,1,5") from None
    if len(seeds) < 2 or len(set(seeds)) != len(seeds):
        raise ConfigError(f"--seeds {text!r}: give at least two different seeds")
    return seeds


@dataclass(frozen=True)
class SeedJob:
    """What one worker trains: everything plain, so it crosses a process boundary."""

    seed: int
    robot: str
    samples: int
    epochs: int
    prior_epochs: int
    heldout_seed: int
    heldout_samples: int
    out: str
    codes: int = DEFAULT_CODES


def train_seed(job: SeedJob) -> dict[str, Any]:
    """Train on the population of ``job.seed``; validation metrics and held-out metrics."""
    import torch

    from common.robot import load_robot
    from services.motion.evaluate import evaluate
    from services.motion.model import RobotInfo, save_checkpoint
    from services.motion.pose import limits_tensor
    from services.motion.synthetic import generate
    from services.motion.train import TrainConfig, train_all

    torch.set_num_threads(1)
    robot = load_robot(job.robot)
    info = RobotInfo(robot.name, tuple(robot.eye_offset_m))
    cfg = TrainConfig(epochs=job.epochs, prior_epochs=job.prior_epochs, seed=job.seed, threads=1)
    from services.motion.model import ModelConfig

    model_cfg = ModelConfig(codes=job.codes)
    result = train_all(
        generate(robot, job.samples, job.seed), info, limits_tensor(robot), cfg, model_cfg, progress=False
    )
    heldout = evaluate(
        result.model, result.baseline, generate(robot, job.heldout_samples, job.heldout_seed), limits_tensor(robot)
    )
    out = Path(job.out) / f"seed-{job.seed}"
    save_checkpoint(out, result.model, result.baseline, info, {"command": f"seed {job.seed} of a seeds run"})
    (out / "metrics.json").write_text(json.dumps(result.metrics, indent=2, sort_keys=True, default=float) + "\n")
    (out / "heldout.json").write_text(json.dumps(heldout, indent=2, sort_keys=True, default=float) + "\n")
    return {"seed": job.seed, "validation": result.metrics, "heldout": heldout}


def mean_sd(values: list[float]) -> dict[str, float]:
    arr = np.asarray(values, dtype=np.float64)
    return {"mean": float(arr.mean()), "sd": float(arr.std(ddof=1)) if len(arr) > 1 else 0.0}


def summarise(runs: list[dict[str, Any]], split: str) -> dict[str, Any]:
    """Mean ± sd over seeds of the figures and the target ratios of one split."""
    figures = {k: mean_sd([r[split][k] for r in runs]) for k in FIGURES if all(k in r[split] for r in runs)}
    ratios = {}
    for name, metric, reference, op, target in RATIOS:
        if not all(metric in r[split] and (reference is None or reference in r[split]) for r in runs):
            continue
        values = [r[split][metric] / (r[split][reference] if reference else 1.0) for r in runs]
        stats = mean_sd(values)
        met = stats["mean"] <= target if op == "<=" else stats["mean"] >= target
        ratios[name] = {**stats, "target": f"{op} {target:g}", "met": bool(met), "per_seed": values}
    return {"figures": figures, "ratios": ratios}


def train_seeds(
    seeds: list[int],
    out: Path,
    robot: str = "head",
    samples: int = 805,
    epochs: int = 200,
    prior_epochs: int = 100,
    heldout_seed: int = 7,
    heldout_samples: int = 805,
    codes: int = 6,
    jobs: int = 1,
    report: Callable[[str], None] = print,
) -> dict[str, Any]:
    """Train every seed (``jobs`` processes at a time) and write ``out/seeds.json``."""
    if heldout_seed in seeds:
        raise ConfigError(f"--heldout-seed {heldout_seed} is one of the training seeds {seeds}: pick another")
    out.mkdir(parents=True, exist_ok=True)
    work = [
        SeedJob(s, robot, samples, epochs, prior_epochs, heldout_seed, heldout_samples, str(out), codes) for s in seeds
    ]
    runs: list[dict[str, Any]] = []
    if jobs <= 1:
        for job in work:
            runs.append(train_seed(job))
            report(f"seed {job.seed}: done ({_line(runs[-1]['validation'])})")
    else:
        with ProcessPoolExecutor(max_workers=jobs, mp_context=get_context("spawn")) as pool:
            for run in pool.map(train_seed, work):
                runs.append(run)
                report(f"seed {run['seed']}: done ({_line(run['validation'])})")
    summary = {
        "seeds": seeds,
        "heldout_seed": heldout_seed,
        "samples": samples,
        "heldout_samples": heldout_samples,
        "epochs": epochs,
        "prior_epochs": prior_epochs,
        "validation": summarise(runs, "validation"),
        "heldout": summarise(runs, "heldout"),
        "train_seconds": mean_sd([r["validation"]["train_seconds"] for r in runs]),
    }
    (out / "seeds.json").write_text(json.dumps(summary, indent=2, sort_keys=True) + "\n")
    return summary


def _line(m: dict[str, Any]) -> str:
    return (
        f"recon {m['recon_mgd_eye_deg']:.2f}/{m['recon_mgd_head_deg']:.2f}, prior {m['prior_mgd_eye_deg']:.2f}/"
        f"{m['prior_mgd_head_deg']:.2f}, regression {m['regression_mgd_eye_deg']:.2f}/{m['regression_mgd_head_deg']:.2f}"
    )


def table(summary: dict[str, Any]) -> str:
    """The summary as text: figures and ratios, mean ± sd, for validation and held-out."""
    lines = [f"seeds {summary['seeds']}, held-out population seed {summary['heldout_seed']} (mean ± sd over seeds)"]
    for split in ("validation", "heldout"):
        part = summary[split]
        lines.append(f"{split}:")
        for name, stats in part["figures"].items():
            lines.append(f"  {name:28s} {stats['mean']:8.3f} ± {stats['sd']:.3f}")
        for name, stats in part["ratios"].items():
            mark = "met" if stats["met"] else "MISSED"
            lines.append(f"  {name:28s} {stats['mean']:8.3f} ± {stats['sd']:.3f}  (target {stats['target']}: {mark})")
    return "\n".join(lines)
