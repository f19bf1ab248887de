"""Gaze-shift data: the one file format (CSV) and the train/validation split.

One file format, CSV with a header, radians and metres in the robot base frame::

    eye_yaw,eye_pitch,head_yaw,head_pitch,head_roll,target_x,target_y,target_z,
    d_eye_yaw,d_eye_pitch,d_head_yaw,d_head_pitch,d_head_roll[,style][,subject]

One row is one gaze shift: the pose before it (eye relative to the head, head in the base
frame), the 3-D target, and the joint-space increments (θ_final = θ + Δθ). ``style`` is the
generator's coordination style (``<style>/<pitch habit>``, e.g. ``synergistic/pitch_low``);
``subject`` the synthetic or recorded person. ``synthetic.py`` generates such data,
``importer.py`` converts recordings into it.
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from common.errors import ConfigError

POSE_COLUMNS = ("eye_yaw", "eye_pitch", "head_yaw", "head_pitch", "head_roll")
TARGET_COLUMNS = ("target_x", "target_y", "target_z")
DELTA_COLUMNS = ("d_eye_yaw", "d_eye_pitch", "d_head_yaw", "d_head_pitch", "d_head_roll")
COLUMNS = POSE_COLUMNS + TARGET_COLUMNS + DELTA_COLUMNS
OPTIONAL_COLUMNS = ("style", "subject")


@dataclass
class GazeShiftData:
    """Arrays of N gaze shifts: eye (N,2), head (N,3), target (N,3) m, d_eye (N,2), d_head (N,3) rad."""

    eye: np.ndarray
    head: np.ndarray
    target: np.ndarray
    d_eye: np.ndarray
    d_head: np.ndarray
    style: list[str] = field(default_factory=list)
    subject: list[str] = field(default_factory=list)

    def __len__(self) -> int:
        return int(self.eye.shape[0])

    def subset(self, index: np.ndarray) -> GazeShiftData:
        pick = lambda xs: [xs[i] for i in index] if xs else []  # noqa: E731
        return GazeShiftData(
            self.eye[index],
            self.head[index],
            self.target[index],
            self.d_eye[index],
            self.d_head[index],
            pick(self.style),
            pick(self.subject),
        )

    @property
    def base_style(self) -> list[str]:
        """Style labels without the pitch habit (``synergistic/pitch_low`` → ``synergistic``)."""
        return [s.split("/")[0] for s in self.style]


def write_csv(data: GazeShiftData, path: str | Path) -> Path:
    """Write ``data`` in the one file format (optional columns only when present)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    extra = [c for c, v in (("style", data.style), ("subject", data.subject)) if v]
    numeric = np.concatenate([data.eye, data.head, data.target, data.d_eye, data.d_head], axis=1)
    with path.open("w", newline="") as fh:
        writer = csv.writer(fh)
        writer.writerow(list(COLUMNS) + extra)
        for i, row in enumerate(numeric):
            labels = [data.style[i]] * ("style" in extra) + [data.subject[i]] * ("subject" in extra)
            writer.writerow([repr(float(v)) for v in row] + labels)
    return path


def read_csv(path: str | Path) -> GazeShiftData:
    """Read a data file; errors name the file, the row and the column."""
    path = Path(path)
    if not path.exists():
        raise ConfigError(f"data file {path} does not exist")
    with path.open(newline="") as fh:
        reader = csv.DictReader(fh)
        missing = [c for c in COLUMNS if c not in (reader.fieldnames or [])]
        if missing:
            raise ConfigError(f"{path}: missing columns {missing}; expected {','.join(COLUMNS)}")
        rows = list(reader)
    if not rows:
        raise ConfigError(f"{path}: no rows")
    values = np.array([[parse_number(path, i, r, c) for c in COLUMNS] for i, r in enumerate(rows)], dtype=np.float64)
    has = {c: c in (rows[0].keys()) for c in OPTIONAL_COLUMNS}
    return GazeShiftData(
        values[:, 0:2],
        values[:, 2:5],
        values[:, 5:8],
        values[:, 8:10],
        values[:, 10:13],
        [r["style"] for r in rows] if has["style"] else [],
        [r["subject"] for r in rows] if has["subject"] else [],
    )


def parse_number(path: Path, i: int, row: dict[str, str], column: str) -> float:
    """Cell ``column`` of data row ``i`` as a finite number; errors name the file, row and column."""
    try:
        value = float(row[column])
    except (TypeError, ValueError):
        raise ConfigError(f"{path}: row {i + 2}, column {column}: not a number ({row[column]!r})") from None
    if not math.isfinite(value):
        raise ConfigError(f"{path}: row {i + 2}, column {column}: not finite")
    return value


def split_indices(n: int, val_fraction: float = 0.2, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Random train/validation split (the paper's 8:2), deterministic by ``seed``."""
    order = np.random.default_rng(seed).permutation(n)
    n_val = max(1, int(round(n * val_fraction)))
    return np.sort(order[n_val:]), np.sort(order[:n_val])
