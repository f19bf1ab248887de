"""The synthetic gaze-shift population, in the one data format (``data.py``).

The generator follows the eye–head coordination literature (Freedman & Sparks 1997 hinge,
Stahl 1999 eye-only range, Fuller 1992 mover spectrum, Tweed gains, Andrist head alignment):
per subject a style with its parameters, per trial a target, a head contribution from a soft
hinge on the head motor error with trial noise, the robot's joint limits, and the eyes aimed
from their translated centre (parallax). Trials are sequential: each starts where the last
one ended.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass

import numpy as np

from common.errors import ConfigError
from common.geometry import aim_eyes
from common.robot import RobotModel
from services.motion.data import GazeShiftData

DEFAULT_SAMPLES = 805  # the paper's data set size
DEFAULT_CODES = 6  # codebook size K fitted to this population (docs/motion.md; the paper's human data: 10)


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
