"""Gaze-shift data: the synthetic generator, the CSV file format and an importer.

One file format, CSV with a header, radians and metres in the robot base frame::

    eye_yaw,eye_pitch,head_yaw,head_pitch,head_roll,target_x,target_y,target_z,
    d_eye_yaw,d_eye_pitch,d_head_yaw,d_head_pitch,d_head_roll[,style][,subject]

One row is one gaze shift: the pose before it (eye relative to the head, head in the base
frame), the 3-D target, and the joint-space increments (θ_final = θ + Δθ). ``style`` is the
generator's coordination style (``<style>/<pitch habit>``, e.g. ``synergistic/pitch_low``);
``subject`` the synthetic or recorded person.

The generator follows the eye–head coordination literature (Freedman & Sparks 1997 hinge,
Stahl 1999 eye-only range, Fuller 1992 mover spectrum, Tweed gains, Andrist head alignment):
per subject a style with its parameters, per trial a target, a head contribution from a soft
hinge on the head motor error with trial noise, the robot's joint limits, and the eyes aimed
from their translated centre (parallax). Trials are sequential: each starts where the last
one ended.
"""

from __future__ import annotations

import csv
import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from common.errors import ConfigError
from common.geometry import aim_eyes, direction_angles, head_rotation
from common.robot import RobotModel

POSE_COLUMNS = ("eye_yaw", "eye_pitch", "head_yaw", "head_pitch", "head_roll")
TARGET_COLUMNS = ("target_x", "target_y", "target_z")
DELTA_COLUMNS = ("d_eye_yaw", "d_eye_pitch", "d_head_yaw", "d_head_pitch", "d_head_roll")
COLUMNS = POSE_COLUMNS + TARGET_COLUMNS + DELTA_COLUMNS
OPTIONAL_COLUMNS = ("style", "subject")
DEFAULT_SAMPLES = 805  # the paper's data set size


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

    def subset(self, index: np.ndarray) -> "GazeShiftData":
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


# --------------------------------------------------------------------------- CSV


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
    values = np.array([[_number(path, i, r, c) for c in COLUMNS] for i, r in enumerate(rows)], dtype=np.float64)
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


def _number(path: Path, i: int, row: dict[str, str], column: str) -> float:
    try:
        value = float(row[column])
    except (TypeError, ValueError):
        raise ConfigError(f"{path}: row {i + 2}, column {column}: not a number ({row[column]!r})") from None
    if not math.isfinite(value):
        raise ConfigError(f"{path}: row {i + 2}, column {column}: not finite")
    return value


# --------------------------------------------------------------------------- generator


@dataclass(frozen=True)
class StyleSpec:
    """One coordination style: population share, eye-only range (deg), hinge slope, head alignment."""

    share: float
    eor_deg: tuple[float, float]  # mean, sd
    k: tuple[float, float]  # mean, sd
    alpha: tuple[float, float]  # uniform range
    pitch_habits: tuple[str, ...] = ("pitch_low", "pitch_high")


STYLES: dict[str, StyleSpec] = {
    "eye_only": StyleSpec(0.15, (30.0, 4.0), (0.15, 0.05), (0.0, 0.0)),
    "eye_dominant": StyleSpec(0.25, (20.0, 4.0), (0.40, 0.08), (0.0, 0.1)),
    "synergistic": StyleSpec(0.30, (12.0, 3.0), (0.65, 0.08), (0.0, 0.3)),
    "head_dominant": StyleSpec(0.20, (4.0, 2.0), (0.90, 0.05), (0.3, 0.7)),
    # head_aligned also turns the head fully in pitch: it separates from head_dominant there
    "head_aligned": StyleSpec(0.10, (1.0, 1.0), (0.97, 0.02), (0.8, 1.0), ("pitch_full",)),
}
# k_pitch / k_yaw ratio of each vertical habit (uniform range); Tweed gain ≈ 0.3 vertical
PITCH_HABITS: dict[str, tuple[float, float]] = {
    "pitch_low": (0.25, 0.35),
    "pitch_high": (0.65, 0.75),
    "pitch_full": (0.90, 1.00),
}


@dataclass(frozen=True)
class GeneratorConfig:
    """Knobs of the synthetic population (degrees and metres as named)."""

    trials_per_subject: tuple[int, int] = (10, 30)
    distance_m: tuple[float, float] = (0.5, 3.0)
    azimuth_deg: tuple[float, float] = (-70.0, 70.0)
    table_elevation_deg: tuple[float, float] = (-45.0, -10.0)
    face_elevation_deg: tuple[float, float] = (-5.0, 25.0)
    e_max_deg: tuple[float, float] = (25.0, 40.0)
    trial_cv: tuple[float, float] = (0.10, 0.25)
    eye_noise_deg: float = 0.5
    roll_keep: float = 0.3
    roll_noise_deg: float = 1.0
    eye_margin_deg: float = 3.0  # keep planned eye eccentricity this far inside the robot's limits
    max_tries: int = 50


@dataclass
class Subject:
    """One synthetic person's coordination parameters (radians)."""

    name: str
    style: str
    habit: str
    eor: np.ndarray  # (yaw, pitch)
    k: np.ndarray
    alpha: np.ndarray
    e_max: float
    cv: float

    @property
    def label(self) -> str:
        return f"{self.style}/{self.habit}"


def sample_subject(rng: np.random.Generator, index: int, cfg: GeneratorConfig) -> Subject:
    """Draw a style by its share, then the style's parameters with between-subject spread."""
    names = list(STYLES)
    shares = np.array([STYLES[n].share for n in names])
    style = names[int(rng.choice(len(names), p=shares / shares.sum()))]
    spec = STYLES[style]
    habit = spec.pitch_habits[int(rng.integers(len(spec.pitch_habits)))]
    eor_yaw = max(0.0, rng.normal(*spec.eor_deg))
    k_yaw = float(np.clip(rng.normal(*spec.k), 0.02, 0.995))
    ratio = rng.uniform(*PITCH_HABITS[habit])
    alpha_yaw = rng.uniform(*spec.alpha)
    return Subject(
        name=f"s{index:03d}",
        style=style,
        habit=habit,
        eor=np.radians([eor_yaw, eor_yaw * rng.uniform(0.6, 1.0)]),
        k=np.array([k_yaw, k_yaw * ratio]),
        alpha=np.array([alpha_yaw, alpha_yaw * ratio]),
        e_max=math.radians(rng.uniform(*cfg.e_max_deg)),
        cv=rng.uniform(*cfg.trial_cv),
    )


def sample_target(rng: np.random.Generator, cfg: GeneratorConfig) -> np.ndarray:
    """A target point (m, base frame): half on the table below, half at face height."""
    distance = rng.uniform(*cfg.distance_m)
    azimuth = math.radians(rng.uniform(*cfg.azimuth_deg))
    band = cfg.table_elevation_deg if rng.random() < 0.5 else cfg.face_elevation_deg
    elevation = math.radians(rng.uniform(*band))  # up-positive, as people say it
    return distance * np.array(
        [math.cos(elevation) * math.cos(azimuth), math.cos(elevation) * math.sin(azimuth), math.sin(elevation)]
    )


def eye_reach(robot: RobotModel, subject: Subject, margin: float) -> np.ndarray:
    """Planned maximum eye eccentricity (rad) per axis and sign: [[yaw-, yaw+], [pitch-, pitch+]]."""
    reach = []
    for joint in ("eye_yaw", "eye_pitch"):
        lo, hi = robot.limits_rad(joint)
        reach.append([min(subject.e_max, -lo - margin), min(subject.e_max, hi - margin)])
    return np.maximum(np.array(reach), 0.0)


def head_contribution(T: np.ndarray, subject: Subject, reach: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Head rotation (yaw, pitch) rad for head motor error T (target in the head frame).

    Per axis: hinge k·sgn(T)·max(0, |T| − EOR), at least what keeps the eye inside its reach,
    pulled toward full alignment by α, then scaled by trial noise (1 + cv·N(0, 1)).
    """
    h = subject.k * np.sign(T) * np.maximum(0.0, np.abs(T) - subject.eor)
    limit = np.where(T >= 0, reach[:, 1], reach[:, 0])
    h = np.sign(T) * np.maximum(np.abs(h), np.abs(T) - limit)
    h = h + subject.alpha * (T - h)
    return h * (1.0 + subject.cv * rng.normal(size=2))


def _within(robot: RobotModel, joints: Sequence[str], values: np.ndarray) -> bool:
    return all(robot.limits_rad(j)[0] <= v <= robot.limits_rad(j)[1] for j, v in zip(joints, values))


def _clip(robot: RobotModel, joints: Sequence[str], values: np.ndarray) -> np.ndarray:
    return np.array([robot.joints[j].clamp(float(v)) for j, v in zip(joints, values)])


def one_trial(
    robot: RobotModel,
    subject: Subject,
    eye: np.ndarray,
    head: np.ndarray,
    rng: np.random.Generator,
    cfg: GeneratorConfig,
) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """(target, final eye, final head) of one shift from (eye, head), or None if the eyes cannot reach."""
    offset = np.asarray(robot.eye_offset_m)
    target = sample_target(rng, cfg)
    T = np.array(aim_eyes(head, target, offset))
    h = head_contribution(T, subject, eye_reach(robot, subject, math.radians(cfg.eye_margin_deg)), rng)
    roll = cfg.roll_keep * head[2] + math.radians(cfg.roll_noise_deg) * rng.normal()
    head_final = _clip(robot, ("head_yaw", "head_pitch", "head_roll"), np.array([head[0] + h[0], head[1] + h[1], roll]))
    eye_final = np.array(aim_eyes(head_final, target, offset)) + math.radians(cfg.eye_noise_deg) * rng.normal(size=2)
    if not _within(robot, ("eye_yaw", "eye_pitch"), eye_final):
        return None
    return target, eye_final, head_final


def initial_pose(robot: RobotModel, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """A subject's first pose: head ~ N([0,5,0]°, [10,8,2]°), eyes ~ N(0, 8°), inside the limits."""
    head = _clip(robot, ("head_yaw", "head_pitch", "head_roll"), np.radians(rng.normal([0, 5, 0], [10, 8, 2])))
    eye = _clip(robot, ("eye_yaw", "eye_pitch"), np.radians(rng.normal(0.0, 8.0, size=2)))
    return eye, head


def generate(
    robot: RobotModel, samples: int = DEFAULT_SAMPLES, seed: int = 0, cfg: GeneratorConfig | None = None
) -> GazeShiftData:
    """``samples`` sequential gaze shifts of a synthetic population; deterministic by ``seed``."""
    if samples < 1:
        raise ConfigError(f"samples must be at least 1, got {samples}")
    cfg = cfg or GeneratorConfig()
    rng = np.random.default_rng(seed)
    rows: list[tuple] = []
    subject_index = 0
    while len(rows) < samples:
        subject = sample_subject(rng, subject_index, cfg)
        subject_index += 1
        eye, head = initial_pose(robot, rng)
        for _ in range(int(rng.integers(cfg.trials_per_subject[0], cfg.trials_per_subject[1] + 1))):
            if len(rows) >= samples:
                break
            result = next(
                (r for r in (one_trial(robot, subject, eye, head, rng, cfg) for _ in range(cfg.max_tries)) if r), None
            )
            if result is None:
                break
            target, eye_final, head_final = result
            rows.append((eye, head, target, eye_final - eye, head_final - head, subject.label, subject.name))
            eye, head = eye_final, head_final
    return _stack(rows)


def _stack(rows: Iterable[tuple]) -> GazeShiftData:
    rows = list(rows)
    arr = lambda i: np.array([r[i] for r in rows], dtype=np.float64)  # noqa: E731
    return GazeShiftData(arr(0), arr(1), arr(2), arr(3), arr(4), [r[5] for r in rows], [r[6] for r in rows])


def split_indices(n: int, val_fraction: float = 0.2, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Random train/validation split (the paper's 8:2), deterministic by ``seed``."""
    order = np.random.default_rng(seed).permutation(n)
    n_val = max(1, int(round(n * val_fraction)))
    return np.sort(order[n_val:]), np.sort(order[:n_val])


# --------------------------------------------------------------------------- importer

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
    return {c: np.array([_number(path, i, r, c) for i, r in enumerate(rows)]) for c in names}, rows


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
