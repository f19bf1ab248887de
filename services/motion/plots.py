"""Figures: validation curves of the two stages (paper Fig. 5) and code diversity (paper Fig. 6)."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from common.geometry import gaze_ray, head_rotation

# Fixed conditions for Fig. 6: (name, eye (yaw, pitch) deg, head (yaw, pitch, roll) deg, target m)
SCENES: list[tuple[str, tuple[float, float], tuple[float, float, float], tuple[float, float, float]]] = [
    ("person to the left", (0.0, 0.0), (0.0, 5.0, 0.0), (1.0, 1.0, 0.1)),
    ("object on the table, right", (5.0, 0.0), (10.0, 5.0, 0.0), (0.6, -0.4, -0.35)),
    ("newcomer far right", (-10.0, 0.0), (15.0, 0.0, 0.0), (1.2, -2.0, 0.2)),
    ("face ahead, up", (10.0, 5.0), (-20.0, 10.0, 0.0), (1.5, 0.2, 0.4)),
]


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def plot_curves(
    stage1: Sequence[Sequence[float]],
    stage2: Sequence[Sequence[float]],
    baseline: Sequence[Sequence[float]],
    out: str | Path,
) -> Path:
    """Validation MGD per epoch: (a) stage 1 reconstruction, (b) stage 2 prior (arg-max code)."""
    plt = _pyplot()
    fig, axes = plt.subplots(1, 2, figsize=(9, 3.4))
    for ax, curve, title in (
        (axes[0], stage1, "(a) stage 1: VQ-VAE reconstruction"),
        (axes[1], stage2, "(b) stage 2: prior (arg-max code)"),
    ):
        c = np.asarray(curve)
        epochs = np.arange(1, len(c) + 1)
        ax.plot(epochs, c[:, 0], label="eye")
        ax.plot(epochs, c[:, 1], label="head")
        if len(baseline):
            b = np.asarray(baseline)
            best = b[np.argmin(b.sum(1))]
            ax.axhline(best[0], color="C0", ls=":", lw=1, label="regression eye")
            ax.axhline(best[1], color="C1", ls=":", lw=1, label="regression head")
        ax.set_title(title, fontsize=9)
        ax.set_xlabel("epoch")
        ax.set_ylabel("validation MGD (deg)")
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=7)
    fig.tight_layout()
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=80)
    plt.close(fig)
    return out


def _draw_top_view(
    ax, eye: np.ndarray, head: np.ndarray, target: np.ndarray, offset: np.ndarray, colour: str, ls: str
) -> None:
    """Top view (x forward up the page, y left): head axis and gaze ray."""
    nose = head_rotation(*head)[:, 0] * 0.5 * float(np.linalg.norm(target))  # head axis, half-way to the target
    origin, gaze = gaze_ray(eye, head, offset)
    reach = np.linalg.norm(target - origin)
    ax.plot([0, nose[1]], [0, nose[0]], color=colour, ls=ls, lw=3, alpha=0.7)
    ax.plot(
        [origin[1], origin[1] + reach * gaze[1]], [origin[0], origin[0] + reach * gaze[0]], color=colour, ls=ls, lw=1
    )


def plot_diversity(generator, out: str | Path, min_prob: float = 0.05, scenes: Sequence[tuple] = SCENES) -> Path:
    """For each fixed condition, every code with prior probability > ``min_prob`` side by side."""
    plt = _pyplot()
    rows = []
    for name, eye_d, head_d, target in scenes:
        eye, head = np.radians(eye_d), np.radians(head_d)
        probs, ys = generator.all_codes(eye, head, target)
        keep = [int(k) for k in np.argsort(-probs) if probs[k] > min_prob]
        rows.append((name, eye, head, np.asarray(target, dtype=float), probs, ys, keep))
    cols = max(len(r[-1]) for r in rows)
    fig, axes = plt.subplots(len(rows), cols, figsize=(2.2 * cols, 2.4 * len(rows)), squeeze=False)
    offset = np.asarray(generator.robot.eye_offset_m)
    for i, (name, eye, head, target, probs, ys, keep) in enumerate(rows):
        for j in range(cols):
            ax = axes[i][j]
            ax.set_xticks([]), ax.set_yticks([])
            if j >= len(keep):
                ax.axis("off")
                continue
            k = keep[j]
            e_f, h_f = eye + ys[k, :2], head + ys[k, 2:]
            _draw_top_view(ax, eye, head, target, offset, "0.6", "--")
            _draw_top_view(ax, e_f, h_f, target, offset, "C3", "-")
            ax.plot(target[1], target[0], "k*", ms=8)
            ax.invert_xaxis()  # y (left) points left on the page
            ax.set_aspect("equal")
            ax.text(0.02, 0.98, f"code {k}\nP={probs[k]:.2f}", transform=ax.transAxes, va="top", fontsize=7, color="C3")
            e_yaw, e_pitch, h_yaw, h_pitch = np.degrees(ys[k, [0, 1, 2, 3]])
            ax.set_xlabel(f"Δeye {e_yaw:.0f}/{e_pitch:.0f}  Δhead {h_yaw:.0f}/{h_pitch:.0f}°", fontsize=6)
            if j == 0:
                ax.set_ylabel(name, fontsize=7)
    fig.suptitle(f"codes with prior probability > {min_prob:.0%} (top view; grey: start, red: decoded)", fontsize=8)
    fig.tight_layout()
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=70)
    plt.close(fig)
    return out
