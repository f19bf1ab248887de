"""``rgs bench motion``: per-shift latency at batch 1 and training wall time, each beside the
regression baseline measured in the same run."""

from __future__ import annotations

import gc
import os
import platform
import time
from collections.abc import Callable
from typing import Any

import numpy as np
import torch

from common.messages import EyePose, GazeShift, HeadPose
from common.robot import RobotModel
from services.motion.inference import NumpyMLP, as_array, final_pose_np, limits_array, numpy_features
from services.motion.model import Checkpoint, RegressionBaseline, RobotInfo
from services.motion.pose import limits_tensor
from services.motion.shift import MotionGenerator, ShiftSettings
from services.motion.synthetic import generate
from services.motion.train import TrainConfig, train_all


class RegressionShift:
    """The baseline as a service would run it: same features, numpy MLP, limits, refinement, message."""

    def __init__(self, baseline: RegressionBaseline, robot: RobotModel, refine: bool = True):
        self.f_mean, self.f_std = as_array(baseline.features.mean), as_array(baseline.features.std)
        self.y_mean, self.y_std = as_array(baseline.scaler.mean), as_array(baseline.scaler.std)
        self.net = NumpyMLP.from_torch(baseline.net)
        self.f_offset = as_array(baseline.features.eye_offset)
        self.limits = limits_array(robot)
        self.eye_offset = np.asarray(robot.eye_offset_m, dtype=np.float64)
        self.refine = refine

    def shift(self, eye: np.ndarray, head: np.ndarray, target: np.ndarray) -> GazeShift:
        start = time.perf_counter()
        e, h, t = (np.asarray(a, dtype=np.float64) for a in (eye, head, target))
        y = self.net(numpy_features(e, h, t, self.f_offset, self.f_mean, self.f_std)) * self.y_std + self.y_mean
        e_f, h_f, _ = final_pose_np(e, h, t, y, self.limits, self.eye_offset, self.refine)
        return GazeShift(
            target_point=tuple(t.tolist()),
            eye_start=EyePose(yaw=e[0], pitch=e[1]),
            head_start=HeadPose(yaw=h[0], pitch=h[1], roll=h[2]),
            d_eye=EyePose(yaw=e_f[0] - e[0], pitch=e_f[1] - e[1]),
            d_head=HeadPose(yaw=h_f[0] - h[0], pitch=h_f[1] - h[1], roll=h_f[2] - h[2]),
            eye_final=EyePose(yaw=e_f[0], pitch=e_f[1]),
            head_final=HeadPose(yaw=h_f[0], pitch=h_f[1], roll=h_f[2]),
            refined=self.refine,
            latency_s=time.perf_counter() - start,
        )


def _p50_p99(row: dict) -> str:
    return f"{row['p50_ms']:.3f} / {row['p99_ms']:.3f}"


def time_calls(fn: Callable[[int], Any], n: int, warmup: int = 200) -> dict[str, float]:
    """p50 / p99 / mean (ms) of ``fn(i)`` over ``n`` calls after ``warmup``."""
    for i in range(warmup):
        fn(i)
    gc.collect()
    times = np.empty(n)
    for i in range(n):
        start = time.perf_counter()
        fn(i)
        times[i] = time.perf_counter() - start
    ms = times * 1e3
    return {"p50_ms": float(np.median(ms)), "p99_ms": float(np.percentile(ms, 99)), "mean_ms": float(ms.mean()), "n": n}


def latency(checkpoint: Checkpoint, robot: RobotModel, n: int, seed: int) -> dict[str, Any]:
    """Batch-1 latency of the motion model (sample and arg-max) and of the regression baseline."""
    torch.set_num_threads(1)
    data = generate(robot, 500, seed + 1000)
    conds = [(data.eye[i], data.head[i], data.target[i]) for i in range(len(data))]
    pick = lambda i: conds[i % len(conds)]  # noqa: E731
    sample = MotionGenerator.from_checkpoint(checkpoint, robot, ShiftSettings(seed=seed))
    argmax = MotionGenerator.from_checkpoint(checkpoint, robot, ShiftSettings(mode="argmax", refine_eyes=False))
    out = {
        "motion_sample_refined": time_calls(lambda i: sample.shift(*pick(i)), n),
        "motion_argmax_raw": time_calls(lambda i: argmax.shift(*pick(i)), n),
    }
    if checkpoint.baseline is not None:
        reg = RegressionShift(checkpoint.baseline, robot)
        out["regression_refined"] = time_calls(lambda i: reg.shift(*pick(i)), n)
        out["ratio_p50_motion_vs_regression"] = (
            out["motion_sample_refined"]["p50_ms"] / out["regression_refined"]["p50_ms"]
        )
        out["ratio_p99_motion_vs_regression"] = (
            out["motion_sample_refined"]["p99_ms"] / out["regression_refined"]["p99_ms"]
        )
    return out


def training(robot: RobotModel, epochs: int, prior_epochs: int, samples: int, seed: int) -> dict[str, Any]:
    """Wall time of both stages and of the regression baseline (same data, split, epochs)."""
    data = generate(robot, samples, seed)
    cfg = TrainConfig(epochs=epochs, prior_epochs=prior_epochs, seed=seed)
    result = train_all(
        data, RobotInfo(robot.name, tuple(robot.eye_offset_m)), limits_tensor(robot), cfg, progress=False
    )
    m = result.metrics
    return {
        "epochs": epochs,
        "prior_epochs": prior_epochs,
        "samples": samples,
        "threads": cfg.threads,
        "both_stages_s": m["train_seconds"],
        "stage1_s": m["stage1_seconds"],
        "stage2_s": m["stage2_seconds"],
        "regression_s": m["baseline_seconds"],
        "ratio_vs_regression": m["train_seconds"] / max(m["baseline_seconds"], 1e-9),
        "validation": {
            k: m[k]
            for k in (
                "recon_mgd_eye_deg",
                "recon_mgd_head_deg",
                "prior_mgd_eye_deg",
                "prior_mgd_head_deg",
                "regression_mgd_eye_deg",
                "regression_mgd_head_deg",
            )
        },
    }


def run_bench(
    robot: RobotModel, shifts: int, epochs: int, prior_epochs: int, samples: int, seed: int, checkpoint: Checkpoint
) -> dict[str, Any]:
    lat = latency(checkpoint, robot, shifts, seed)
    tr = training(robot, epochs, prior_epochs, samples, seed)
    summary = [
        "per-shift latency at batch 1 (ms, p50 / p99):",
        f"  motion (sample, refined) {_p50_p99(lat['motion_sample_refined'])}",
        f"  motion (arg-max, raw)    {_p50_p99(lat['motion_argmax_raw'])}",
    ]
    if "regression_refined" in lat:
        summary.append(
            f"  regression (refined)     {_p50_p99(lat['regression_refined'])}   ratio motion/regression "
            f"p50 {lat['ratio_p50_motion_vs_regression']:.2f}, p99 {lat['ratio_p99_motion_vs_regression']:.2f}"
        )
    summary.append(
        f"training wall time: both stages {tr['both_stages_s']:.1f} s (stage 1 {tr['stage1_s']:.1f}, "
        f"stage 2 {tr['stage2_s']:.1f}), regression {tr['regression_s']:.1f} s, ratio {tr['ratio_vs_regression']:.2f}"
    )
    return {
        "latency": lat,
        "training": tr,
        "summary": "\n".join(summary),
        "host": {
            "cpus": os.cpu_count(),
            "python": platform.python_version(),
            "torch": torch.__version__,
            "machine": platform.machine(),
            "stamp": time.strftime("%Y-%m-%d %H:%M:%S"),
        },
    }
