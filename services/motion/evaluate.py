"""Metrics of a trained motion model on a data file (validation split or any other data).

MGD (paper Eq. 4) is the mean geodesic distance between predicted and true final poses, in
degrees, computed in float64 with the stable atan2 form. Gaze error is the angle between the
gaze ray of the predicted final pose (held inside the joint limits) and the direction from the
eye centre to the target.
"""

from __future__ import annotations

import math
from collections import Counter
from typing import Any

import numpy as np
import torch
from sklearn.metrics import normalized_mutual_info_score

from services.motion import rotations as rot
from services.motion.data import GazeShiftData
from services.motion.model import MotionModel, RegressionBaseline, pose_mgd
from services.motion.pose import final_pose

Tensor = torch.Tensor
USED_FRACTION = 0.01  # a code counts as used when it takes at least 1% of the samples


def tensors(data: GazeShiftData, dtype: torch.dtype = torch.float32) -> dict[str, Tensor]:
    """The data's arrays as tensors: eye, head, target, y = [Δeye, Δhead]."""
    t = lambda a: torch.as_tensor(a, dtype=dtype)  # noqa: E731
    return {
        "eye": t(data.eye),
        "head": t(data.head),
        "target": t(data.target),
        "y": t(np.concatenate([data.d_eye, data.d_head], axis=1)),
    }


def mgd_deg(eye: Tensor, head: Tensor, y_hat: Tensor, y: Tensor) -> tuple[float, float]:
    """(eye MGD, head MGD) in degrees, evaluated in float64."""
    d_eye, d_head = pose_mgd(eye.double(), head.double(), y_hat.double(), y.double())
    return math.degrees(float(d_eye.mean())), math.degrees(float(d_head.mean()))


def best_of(
    model: MotionModel, b: dict[str, Tensor], f: Tensor, n: int, generator: torch.Generator, temperature: float = 1.0
) -> Tensor:
    """ŷ of the closest (eye + head geodesic) of ``n`` codes sampled from the prior per sample."""
    probs = torch.softmax(model.logits(f) / temperature, dim=-1)
    codes = torch.multinomial(probs, n, replacement=True, generator=generator)
    y_all = model.decode_codes(f, codes)  # (B, n, 5)
    expand = lambda x: x.unsqueeze(1).expand(-1, n, -1)  # noqa: E731
    d_eye, d_head = pose_mgd(
        expand(b["eye"]).double(), expand(b["head"]).double(), y_all.double(), expand(b["y"]).double()
    )
    pick = (d_eye + d_head).argmin(dim=1)
    return y_all[torch.arange(len(pick)), pick]


def usage(codes: Tensor, k: int) -> dict[str, Any]:
    """Codebook usage: counts, codes used (≥ 1% of samples), perplexity."""
    counts = torch.bincount(codes, minlength=k).double()
    p = counts / counts.sum()
    perplexity = float(torch.exp(-(p[p > 0] * p[p > 0].log()).sum()))
    return {
        "code_counts": [int(c) for c in counts],
        "codes_used": int((p >= USED_FRACTION).sum()),
        "codebook_perplexity": perplexity,
    }


def gaze_error_deg(
    eye: Tensor, head: Tensor, target: Tensor, y_hat: Tensor, limits: Tensor, eye_offset: Tensor, refine: bool
) -> np.ndarray:
    """Per-sample gaze error (deg) of the final pose held inside the limits (optionally eye-refined)."""
    e, h, _ = final_pose(
        eye.double(), head.double(), target.double(), y_hat.double(), limits.double(), eye_offset.double(), refine
    )
    return np.degrees(rot.gaze_error(e, h, target.double(), eye_offset.double()).numpy())


def _gaze_summary(prefix: str, err: np.ndarray) -> dict[str, float]:
    return {
        f"{prefix}_deg": float(err.mean()),
        f"{prefix}_p95_deg": float(np.percentile(err, 95)),
        f"{prefix}_max_deg": float(err.max()),
    }


@torch.no_grad()
def evaluate(
    model: MotionModel,
    baseline: RegressionBaseline | None,
    data: GazeShiftData,
    limits: Tensor,
    seed: int = 0,
    n_best: int = 10,
) -> dict[str, Any]:
    """Every figure of the issue's metric list on ``data``."""
    b = tensors(data)
    eye, head, target, y = b["eye"], b["head"], b["target"], b["y"]
    offset = model.features.eye_offset
    out: dict[str, Any] = {"samples": len(data)}
    f = model.features(eye, head, target)
    y_rec, _, q = model.reconstruct(f, model.motion_features(eye, head, target, y))
    out["recon_mgd_eye_deg"], out["recon_mgd_head_deg"] = mgd_deg(eye, head, y_rec, y)
    logits = model.logits(f)
    y_prior = model.decode_codes(f, logits.argmax(-1))
    out["prior_mgd_eye_deg"], out["prior_mgd_head_deg"] = mgd_deg(eye, head, y_prior, y)
    y_best = best_of(model, b, f, n_best, torch.Generator().manual_seed(seed))
    out[f"best_of_{n_best}_mgd_eye_deg"], out[f"best_of_{n_best}_mgd_head_deg"] = mgd_deg(eye, head, y_best, y)
    out["prior_code_accuracy"] = float((logits.argmax(-1) == q.index).double().mean())
    out.update(usage(q.index, model.vq.codes))
    if baseline is not None:
        y_reg = baseline(baseline.features(eye, head, target))
        out["regression_mgd_eye_deg"], out["regression_mgd_head_deg"] = mgd_deg(eye, head, y_reg, y)
        out.update(
            _gaze_summary("regression_gaze_error", gaze_error_deg(eye, head, target, y_reg, limits, offset, False))
        )
    out.update(_gaze_summary("gaze_error", gaze_error_deg(eye, head, target, y_prior, limits, offset, False)))
    out.update(_gaze_summary("gaze_error_refined", gaze_error_deg(eye, head, target, y_prior, limits, offset, True)))
    out.update(_gaze_summary("truth_gaze_error", gaze_error_deg(eye, head, target, y, limits, offset, False)))
    if data.style:
        codes = q.index.numpy()
        out["nmi_code_style"] = float(normalized_mutual_info_score(data.base_style, codes))
        out["nmi_code_mode"] = float(normalized_mutual_info_score(data.style, codes))
        out["code_styles"] = _code_styles(codes, data.base_style)
    return out


def _code_styles(codes: np.ndarray, styles: list[str]) -> dict[str, dict[str, int]]:
    """For each code, how many samples of each style it took."""
    table: dict[str, Counter] = {}
    for c, s in zip(codes, styles):
        table.setdefault(str(int(c)), Counter())[s] += 1
    return {c: dict(sorted(v.items())) for c, v in sorted(table.items(), key=lambda kv: int(kv[0]))}
