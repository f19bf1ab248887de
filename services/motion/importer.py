"""Recordings of real gaze shifts converted into the one data format (``data.py``).

Two kinds: ``shifts`` (one row per shift: start and end pose) and ``timeseries`` (sampled
eye and head angles, cut into shifts by a speed-threshold detector).
"""

from __future__ import annotations

import csv
import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from common.errors import ConfigError
from common.geometry import direction_angles, head_rotation
from services.motion.data import TARGET_COLUMNS, GazeShiftData, parse_number

SHIFT_COLUMNS = (
    "eye0_yaw",
    "eye0_pitch",
    "head0_yaw",
    "head0_pitch",
    "head0_roll",
    "eye1_yaw",
    "eye1_pitch",
    "head1_yaw",
    "head1_pitch",
    "head1_roll",
)
SERIES_COLUMNS = ("t", "eye_yaw", "eye_pitch", "head_yaw", "head_pitch", "head_roll")


@dataclass(frozen=True)
class ImportConfig:
    """How to read recordings: angle unit, and the shift detector for time series."""

    degrees: bool = False
    onset_deg_s: float = 60.0  # gaze speed that starts a shift
    settle_deg_s: float = 10.0  # gaze and head speed below which a shift has ended
    settle_s: float = 0.1  # how long both must stay below settle_deg_s
    min_amplitude_deg: float = 3.0
    assumed_distance_m: float = 1.0  # when a recording has no target columns
    eye_offset_m: tuple[float, float, float] = (0.08, 0.0, 0.10)


def import_recording(path: str | Path, kind: str, cfg: ImportConfig) -> GazeShiftData:
    """Read a recording of kind 'shifts' or 'timeseries' into the one data format."""
    readers = {"shifts": import_shifts, "timeseries": import_timeseries}
    if kind not in readers:
        raise ConfigError(f"unknown recording kind {kind!r}; known: {sorted(readers)}")
    return readers[kind](Path(path), cfg)


def _read_table(path: Path, required: Sequence[str]) -> tuple[dict[str, np.ndarray], list[dict[str, str]]]:
    if not path.exists():
        raise ConfigError(f"recording {path} does not exist")
    with path.open(newline="") as fh:
        reader = csv.DictReader(fh)
        missing = [c for c in required if c not in (reader.fieldnames or [])]
        if missing:
            raise ConfigError(f"{path}: missing columns {missing}")
        rows = list(reader)
    if not rows:
        raise ConfigError(f"{path}: no rows")
    names = [c for c in rows[0] if c in required or c in TARGET_COLUMNS]
    return {c: np.array([parse_number(path, i, r, c) for i, r in enumerate(rows)]) for c in names}, rows


def _targets_from_gaze(eye: np.ndarray, head: np.ndarray, cfg: ImportConfig) -> np.ndarray:
    """Points at ``assumed_distance_m`` along the final gaze rays (recordings without targets)."""
    out = []
    for e, h in zip(eye, head):
        R = head_rotation(*h)
        direction = R @ (head_rotation(e[0], e[1], 0.0)[:, 0])
        out.append(R @ np.asarray(cfg.eye_offset_m) + cfg.assumed_distance_m * direction)
    return np.array(out)


def import_shifts(path: Path, cfg: ImportConfig) -> GazeShiftData:
    """One row per shift: start pose (eye0_*, head0_*), end pose (eye1_*, head1_*), optional target_*."""
    cols, rows = _read_table(path, SHIFT_COLUMNS)
    scale = math.pi / 180.0 if cfg.degrees else 1.0
    get = lambda names: np.stack([cols[n] * scale for n in names], axis=1)  # noqa: E731
    eye0, head0 = get(SHIFT_COLUMNS[0:2]), get(SHIFT_COLUMNS[2:5])
    eye1, head1 = get(SHIFT_COLUMNS[5:7]), get(SHIFT_COLUMNS[7:10])
    has_target = all(c in cols for c in TARGET_COLUMNS)
    target = np.stack([cols[c] for c in TARGET_COLUMNS], axis=1) if has_target else _targets_from_gaze(eye1, head1, cfg)
    labels = lambda c: [r[c] for r in rows] if c in rows[0] else []  # noqa: E731
    return GazeShiftData(eye0, head0, target, eye1 - eye0, head1 - head0, labels("style"), labels("subject"))


def _gaze_angles(eye: np.ndarray, head: np.ndarray) -> np.ndarray:
    """(N, 2) gaze-in-world (yaw, pitch) of each sample."""
    return np.array(
        [direction_angles(head_rotation(*h) @ head_rotation(e[0], e[1], 0.0)[:, 0]) for e, h in zip(eye, head)]
    )


def _speed_deg_s(angles: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Angular speed (deg/s) between consecutive samples (first sample: 0)."""
    d = np.degrees(np.linalg.norm(np.diff(angles, axis=0), axis=1)) / np.maximum(np.diff(t), 1e-9)
    return np.concatenate([[0.0], d])


def detect_shifts(t: np.ndarray, gaze: np.ndarray, head: np.ndarray, cfg: ImportConfig) -> list[tuple[int, int]]:
    """(onset, end) sample indices of each shift. A shift is found where gaze speed exceeds
    ``onset_deg_s``; its onset is traced back to the last sample still below ``settle_deg_s``;
    it ends at the first sample after which gaze and head stay below ``settle_deg_s`` for ``settle_s``."""
    gaze_speed, head_speed = _speed_deg_s(gaze, t), _speed_deg_s(head[:, :2], t)
    quiet = (gaze_speed < cfg.settle_deg_s) & (head_speed < cfg.settle_deg_s)
    shifts, i, n = [], 1, len(t)
    while i < n:
        if gaze_speed[i] <= cfg.onset_deg_s:
            i += 1
            continue
        onset, j = i - 1, i
        while onset > 0 and gaze_speed[onset] >= cfg.settle_deg_s:  # back to where the movement began
            onset -= 1
        while j < n and not (quiet[j] and _stays_quiet(quiet, t, j, cfg.settle_s)):
            j += 1
        end = min(j, n - 1)
        if np.degrees(np.linalg.norm(gaze[end] - gaze[onset])) >= cfg.min_amplitude_deg:
            shifts.append((onset, end))
        i = j + 1
    return shifts


def _stays_quiet(quiet: np.ndarray, t: np.ndarray, j: int, hold_s: float) -> bool:
    k = j
    while k < len(t) and quiet[k]:
        if t[k] - t[j] >= hold_s:
            return True
        k += 1
    return False


def import_timeseries(path: Path, cfg: ImportConfig) -> GazeShiftData:
    """A time series (t in s, eye_*, head_*, optional target_* of the current target) → shifts."""
    cols, rows = _read_table(path, SERIES_COLUMNS)
    scale = math.pi / 180.0 if cfg.degrees else 1.0
    t = cols["t"]
    eye = np.stack([cols[c] * scale for c in SERIES_COLUMNS[1:3]], axis=1)
    head = np.stack([cols[c] * scale for c in SERIES_COLUMNS[3:6]], axis=1)
    shifts = detect_shifts(t, _gaze_angles(eye, head), head, cfg)
    if not shifts:
        raise ConfigError(f"{path}: no gaze shifts detected (onset {cfg.onset_deg_s} deg/s)")
    a, b = np.array([s[0] for s in shifts]), np.array([s[1] for s in shifts])
    has_target = all(c in cols for c in TARGET_COLUMNS)
    target = (
        np.stack([cols[c][b] for c in TARGET_COLUMNS], axis=1)
        if has_target
        else _targets_from_gaze(eye[b], head[b], cfg)
    )
    subject = [rows[i]["subject"] for i in a] if "subject" in rows[0] else []
    return GazeShiftData(eye[a], head[a], target, eye[b] - eye[a], head[b] - head[a], [], subject)
