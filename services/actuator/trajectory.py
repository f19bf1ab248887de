"""Human-like gaze-shift trajectories: a main-sequence saccade, a minimum-jerk head, VOR.

Times are seconds from the start of the shift, angles radians, joint order ``common.robot.JOINTS``
(eye yaw, eye pitch, head yaw, head pitch, head roll).

* Eyes: a saccade of amplitude A (degrees) lasts D = 2.2·A + 21 ms (the main sequence: the
  time its velocity is above 30°/s, the criterion such durations are measured with), stretched
  when the eye joints' velocity or acceleration limits require it. Its velocity profile
  (``SaccadeShape``) rises faster than it falls and peaks at Vp = η·(1 − e^(−A/c)), η = 500°/s
  (saturating), held as a plateau where the duration asks for more than that. It lands on the
  gaze target as seen from where the head will be at landing time.
* Head: a quintic from the current pose, velocity and acceleration to the final pose at rest
  (minimum jerk when starting at rest); its duration grows with amplitude
  (``head_base_s + head_slope_s_per_deg·A``) and is stretched to the head joints' limits.
* After the eyes land and while the head still moves, the eyes counter-rotate so the gaze
  stays on the target (vestibulo-ocular reflex): eye(t) = aim_eyes(head(t), target) plus the
  difference between the commanded final eye pose and the exact aim, blended in with the head's
  progress, so the motion ends exactly at the commanded final poses. Without a usable target
  point the counter-rotation is the joint-space one (eye yaw/pitch minus the head's yaw/pitch
  still to go).
* Smooth pursuit (``plan_pursuit``): a target moving at a known velocity is followed without a
  saccade: the eyes aim at the moving point, target + velocity·t (up to ``pursuit_horizon_s``),
  from wherever the head is (the same VOR-like compensation), blending in from their present
  pose over ``pursuit_blend_s`` (minimum jerk), while the head's quintic turns it towards the
  final pose from its present velocity; each new pursuit command re-plans from there.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from common.geometry import aim_eyes, eye_centre
from common.robot import JOINTS, RobotModel

MIN_JERK_PEAK_VEL = 1.875  # peak of d/dτ (10τ³ − 15τ⁴ + 6τ⁵)
MIN_JERK_PEAK_ACC = 10.0 / math.sqrt(3.0)  # peak of d²/dτ²


class TrajectorySettings(BaseModel):
    """Shape of gaze shifts (defaults from human data; see docs/actuator.md)."""

    model_config = ConfigDict(extra="forbid")
    saccade_slope_s_per_deg: float = Field(0.0022, ge=0)
    saccade_intercept_s: float = Field(0.021, gt=0)
    # main_sequence: skewed profile with a saturating peak velocity; min_jerk: the symmetric
    # minimum-jerk profile lasting the main sequence's duration exactly (earlier versions)
    saccade_profile: Literal["main_sequence", "min_jerk"] = "main_sequence"
    saccade_peak_velocity_deg_s: float = Field(500.0, gt=0)  # η: the peak velocity large saccades saturate at
    saccade_velocity_scale_deg: float = Field(6.0, gt=0)  # c in Vp = η·(1 − e^(−A/c))
    saccade_accel_share: float = Field(0.4, gt=0.05, le=0.5)  # acceleration's share of the non-plateau time
    # the main sequence's durations count the time the eye moves faster than this (deg/s); a
    # main_sequence saccade lasts longer by its slower start and end (0: exactly D)
    saccade_threshold_deg_s: float = Field(30.0, ge=0)
    head_base_s: float = Field(0.2, gt=0)
    head_slope_s_per_deg: float = Field(0.005, ge=0)
    limit_margin: float = Field(0.95, gt=0, le=1.0)  # plan within this fraction of the joint limits
    min_target_distance_m: float = Field(0.05, gt=0)  # nearer target points are not aimed at
    pursuit_horizon_s: float = Field(0.4, gt=0)  # a pursued point is extrapolated at most this far
    pursuit_blend_s: float = Field(0.1, gt=0)  # the eyes join the pursued point over this long


def min_jerk(tau: float) -> float:
    """10τ³ − 15τ⁴ + 6τ⁵ on [0, 1], clipped outside."""
    t = min(max(tau, 0.0), 1.0)
    return t * t * t * (10.0 + t * (-15.0 + 6.0 * t))


def saccade_duration(amplitude_deg: float, settings: TrajectorySettings | None = None) -> float:
    """Main-sequence duration (s) of a saccade of ``amplitude_deg`` degrees."""
    s = settings or TrajectorySettings()
    return s.saccade_intercept_s + s.saccade_slope_s_per_deg * abs(amplitude_deg)


def head_duration(amplitude_deg: float, settings: TrajectorySettings | None = None) -> float:
    """Nominal head-movement duration (s) for an amplitude in degrees."""
    s = settings or TrajectorySettings()
    return s.head_base_s + s.head_slope_s_per_deg * abs(amplitude_deg)


@dataclass(frozen=True)
class SaccadeShape:
    """Normalised saccade position s(τ) on τ ∈ [0, 1] (s(0) = 0, s(1) = 1).

    Velocity: a raised-cosine rise on [0, rise], a plateau at ``peak`` up to 1 − fall, then a
    raised-cosine fall; zero velocity and acceleration at both ends. rise = fall is symmetric;
    rise < fall accelerates faster than it decelerates, as human saccades do.
    """

    rise: float
    fall: float

    @property
    def peak(self) -> float:
        """Peak of ds/dτ: 1 / (plateau + (rise + fall)/2)."""
        return 1.0 / (1.0 - 0.5 * (self.rise + self.fall))

    @property
    def peak_accel(self) -> float:
        """Peak of d²s/dτ² (during the rise)."""
        return self.peak * math.pi / (2.0 * self.rise)

    @property
    def peak_decel(self) -> float:
        """Peak of −d²s/dτ² (during the fall)."""
        return self.peak * math.pi / (2.0 * self.fall)

    def __call__(self, tau: float) -> float:
        t = min(max(tau, 0.0), 1.0)
        vp, a, f = self.peak, self.rise, self.fall
        b = 1.0 - f
        if t < a:
            return vp * (0.5 * t - a / (2.0 * math.pi) * math.sin(math.pi * t / a))
        if t <= b:
            return vp * (0.5 * a + (t - a))
        u = t - b
        return min(1.0, vp * (0.5 * a + (b - a) + 0.5 * u + f / (2.0 * math.pi) * math.sin(math.pi * u / f)))

    def above(self, level: float) -> float:
        """Fraction of the duration with ds/dτ above ``level``."""
        if level <= 0:
            return 1.0
        if level >= self.peak:
            return 0.0
        return 1.0 - (self.rise + self.fall) / math.pi * math.acos(1.0 - 2.0 * level / self.peak)

    def limited_duration(self, delta: np.ndarray, vmax: np.ndarray, amax: np.ndarray) -> float:
        """Shortest duration of this shape keeping each joint within its velocity/accel limit."""
        d = np.abs(delta)
        by_vel = self.peak * d / vmax
        by_acc = np.sqrt(max(self.peak_accel, self.peak_decel) * d / amax)
        return float(max(by_vel.max(initial=0.0), by_acc.max(initial=0.0)))


class MinJerkShape:
    """The symmetric minimum-jerk profile 10τ³ − 15τ⁴ + 6τ⁵ as a saccade shape."""

    peak = MIN_JERK_PEAK_VEL
    peak_accel = MIN_JERK_PEAK_ACC
    peak_decel = MIN_JERK_PEAK_ACC

    def __call__(self, tau: float) -> float:
        return min_jerk(tau)

    def limited_duration(self, delta: np.ndarray, vmax: np.ndarray, amax: np.ndarray) -> float:
        return limited_duration(delta, vmax, amax)


Shape = SaccadeShape | MinJerkShape


def saccade_peak_velocity(amplitude_deg: float, settings: TrajectorySettings | None = None) -> float:
    """Main-sequence peak velocity (deg/s): η·(1 − e^(−A/c)), saturating at η."""
    s = settings or TrajectorySettings()
    return s.saccade_peak_velocity_deg_s * -math.expm1(-abs(amplitude_deg) / s.saccade_velocity_scale_deg)


def saccade_shape(amplitude_deg: float, duration_s: float, settings: TrajectorySettings | None = None) -> Shape:
    """The velocity profile of a saccade of ``amplitude_deg`` lasting ``duration_s`` in all.

    A plateau holds the peak velocity at the main sequence's Vp where the duration asks for more
    than the profile without one gives (peak 2·A/D); the rest is split ``saccade_accel_share`` :
    1 − share between acceleration and deceleration.
    """
    s = settings or TrajectorySettings()
    if s.saccade_profile == "min_jerk":
        return MinJerkShape()
    amplitude = max(abs(amplitude_deg), 1e-9)
    ratio = saccade_peak_velocity(amplitude, s) * duration_s / amplitude  # Vp / mean velocity
    plateau = min(max(2.0 / ratio - 1.0, 0.0), 0.8) if ratio > 0 else 0.0
    ramps = 1.0 - plateau
    return SaccadeShape(rise=ramps * s.saccade_accel_share, fall=ramps * (1.0 - s.saccade_accel_share))


def planned_saccade(amplitude_deg: float, settings: TrajectorySettings | None = None) -> tuple[float, Shape]:
    """(total duration s, shape) of a saccade whose velocity stays above ``saccade_threshold_deg_s``
    for the main sequence's ``saccade_duration`` (min_jerk: lasting that duration in all)."""
    s = settings or TrajectorySettings()
    amplitude = abs(amplitude_deg)
    measured = saccade_duration(amplitude, s)
    duration, shape = measured, saccade_shape(amplitude, measured, s)
    if not isinstance(shape, SaccadeShape) or amplitude <= 0 or s.saccade_threshold_deg_s <= 0:
        return duration, shape
    for _ in range(8):  # the tails depend on the shape, the shape on the duration
        fraction = shape.above(s.saccade_threshold_deg_s * duration / amplitude)
        duration = min(measured / max(fraction, 1e-9), 2.0 * measured)
        shape = saccade_shape(amplitude, duration, s)
    return duration, shape


def limited_duration(delta: np.ndarray, vmax: np.ndarray, amax: np.ndarray) -> float:
    """Shortest minimum-jerk duration that keeps each joint within its velocity/accel limit."""
    d = np.abs(delta)
    by_vel = MIN_JERK_PEAK_VEL * d / vmax
    by_acc = np.sqrt(MIN_JERK_PEAK_ACC * d / amax)
    return float(max(by_vel.max(initial=0.0), by_acc.max(initial=0.0)))


@dataclass(frozen=True)
class Quintic:
    """Per-joint quintic p(t) on [0, T] with given start (p, v, a) and end (p, 0, 0)."""

    coeffs: np.ndarray  # (6, n): p(t) = Σ c_k t^k
    duration: float
    end: np.ndarray

    @classmethod
    def fit(
        cls, p0: np.ndarray, p1: np.ndarray, T: float, v0: np.ndarray | None = None, a0: np.ndarray | None = None
    ) -> Quintic:
        p0, p1 = np.asarray(p0, float), np.asarray(p1, float)
        v0 = np.zeros_like(p0) if v0 is None else np.asarray(v0, float)
        a0 = np.zeros_like(p0) if a0 is None else np.asarray(a0, float)
        T = max(T, 1e-6)
        d = p1 - p0
        c3 = (10.0 * d + (-6.0 * v0 - 1.5 * a0 * T) * T) / T**3
        c4 = (-15.0 * d + (8.0 * v0 + 1.5 * a0 * T) * T) / T**4
        c5 = (6.0 * d + (-3.0 * v0 - 0.5 * a0 * T) * T) / T**5
        return cls(np.stack([p0, v0, 0.5 * a0, c3, c4, c5]), T, p1)

    def at(self, t: float) -> np.ndarray:
        if t >= self.duration:
            return self.end.copy()
        t = max(t, 0.0)
        c = self.coeffs
        return c[0] + t * (c[1] + t * (c[2] + t * (c[3] + t * (c[4] + t * c[5]))))


@dataclass
class ShiftPlan:
    """A planned gaze shift; ``pose_at(t)`` gives (eye[2], head[3]) at t seconds after start."""

    eye_start: np.ndarray
    eye_final: np.ndarray
    head: Quintic
    eye_duration: float
    target: np.ndarray | None
    eye_offset: np.ndarray
    vor: bool
    aim_correction: np.ndarray
    eye_lower: np.ndarray = field(default_factory=lambda: np.full(2, -np.inf))
    eye_upper: np.ndarray = field(default_factory=lambda: np.full(2, np.inf))
    eye_shape: Shape = field(default_factory=MinJerkShape)
    target_velocity: np.ndarray | None = None  # pursuit: the target moves at this velocity (m/s)
    horizon: float = 0.0  # pursuit: extrapolated this long at most (s)
    blend: float = 0.0  # pursuit: the eyes join the aim over this long (s)
    blend_offset: np.ndarray = field(default_factory=lambda: np.zeros(2))

    @property
    def pursuit(self) -> bool:
        return self.target_velocity is not None

    def target_at(self, t: float) -> np.ndarray | None:
        """The target point at t (a pursued one moves on, up to the horizon)."""
        if self.target is None or self.target_velocity is None:
            return self.target
        return self.target + self.target_velocity * min(max(t, 0.0), self.horizon)

    @property
    def head_duration(self) -> float:
        return self.head.duration

    @property
    def duration(self) -> float:
        """Time (s) after which both eyes and head are at their final poses."""
        return max(self.eye_duration, self.head.duration)

    def head_at(self, t: float) -> np.ndarray:
        return self.head.at(t)

    def _progress(self, t: float) -> float:
        start, end = self.head.coeffs[0], self.head.end
        span = float(np.abs(end - start).max())
        if span < 1e-9 or t >= self.head.duration:
            return 1.0
        return float(np.clip(1.0 - np.abs(end - self.head.at(t)).max() / span, 0.0, 1.0))

    def wanted_eye(self, t: float) -> np.ndarray:
        """Eye pose that keeps the gaze on the target for the head pose at t (VOR), unclamped."""
        head = self.head_at(t)
        if not self.vor:
            return self.eye_final.copy()
        if self.target is None:
            return self.eye_final - (head[:2] - self.head.end[:2])
        aim = np.array(aim_eyes(head, self.target_at(t), self.eye_offset))
        return aim + self._progress(t) * self.aim_correction

    def stabilised_eye(self, t: float) -> np.ndarray:
        """``wanted_eye`` held within the eye joints' range (the eyes wait at the limit)."""
        return np.clip(self.wanted_eye(t), self.eye_lower, self.eye_upper)

    def eye_at_limit(self, t: float) -> list[bool]:
        """Per eye joint: whether the counter-rotation is held at a joint limit at t."""
        if t >= self.duration or t < self.eye_duration:
            return [False, False]
        wanted = self.wanted_eye(t)
        return [bool(abs(w - c) > 1e-9) for w, c in zip(wanted, self.stabilised_eye(t))]

    def eye_at(self, t: float) -> np.ndarray:
        if self.pursuit:
            eye = self.wanted_eye(min(t, self.duration))
            if t < self.blend:
                eye = eye + (1.0 - min_jerk(t / self.blend)) * self.blend_offset
            return np.clip(eye, self.eye_lower, self.eye_upper)
        if t >= self.duration:
            return self.eye_final.copy()
        landing = self.stabilised_eye(t)
        if t >= self.eye_duration:
            return landing
        return self.eye_start + self.eye_shape(t / self.eye_duration) * (landing - self.eye_start)

    def pose_at(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        return self.eye_at(t), self.head_at(t)

    def joints_at(self, t: float) -> np.ndarray:
        """All five joints at t, in JOINTS order."""
        eye, head = self.pose_at(t)
        return np.concatenate([eye, head])


def joint_limits(robot: RobotModel) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(lower, upper, max velocity, max acceleration) per joint in radians, JOINTS order."""
    specs = [robot.joints[j] for j in JOINTS]
    lo = np.array([s.limits_rad[0] for s in specs])
    hi = np.array([s.limits_rad[1] for s in specs])
    vmax = np.radians([s.max_velocity_deg_s for s in specs])
    amax = np.radians([s.max_accel_deg_s2 for s in specs])
    return lo, hi, vmax, amax


def _usable_target(
    target: np.ndarray | None, head: np.ndarray, robot: RobotModel, settings: TrajectorySettings
) -> bool:
    if target is None or not np.all(np.isfinite(target)):
        return False
    distance = float(np.linalg.norm(target - eye_centre(head, robot.eye_offset_m)))
    return distance >= settings.min_target_distance_m


def plan_shift(
    robot: RobotModel,
    eye_start: np.ndarray,
    head_start: np.ndarray,
    eye_final: np.ndarray,
    head_final: np.ndarray,
    target: np.ndarray | None,
    settings: TrajectorySettings | None = None,
    head_velocity: np.ndarray | None = None,
    head_accel: np.ndarray | None = None,
    min_head_duration_s: float = 0.0,
    vor: bool = True,
) -> ShiftPlan:
    """Plan a shift from the current pose (and head velocity/accel) to the final poses.

    Final poses are used as given: clamp them to the joint limits before calling.
    """
    s = settings or TrajectorySettings()
    lower, upper, vmax, amax = joint_limits(robot)
    vmax, amax = vmax * s.limit_margin, amax * s.limit_margin
    eye_start, head_start = np.asarray(eye_start, float), np.asarray(head_start, float)
    eye_final, head_final = np.asarray(eye_final, float), np.asarray(head_final, float)
    head_delta = head_final - head_start
    T_head = max(
        head_duration(math.degrees(float(np.linalg.norm(head_delta))), s),
        limited_duration(head_delta, vmax[2:], amax[2:]),
        min_head_duration_s,
    )
    head = Quintic.fit(head_start, head_final, T_head, head_velocity, head_accel)
    target_arr = None if target is None else np.asarray(target, float)
    usable = _usable_target(target_arr, head_final, robot, s)
    offset = np.asarray(robot.eye_offset_m, float)
    correction = np.zeros(2)
    if vor and usable:
        correction = eye_final - np.array(aim_eyes(head_final, target_arr, offset))
    plan = ShiftPlan(
        eye_start, eye_final, head, 0.0, target_arr if usable else None, offset, vor, correction, lower[:2], upper[:2]
    )
    plan.eye_duration, plan.eye_shape = _eye_duration(plan, vmax[:2], amax[:2], s)
    return plan


def plan_pursuit(
    robot: RobotModel,
    eye_start: np.ndarray,
    head_start: np.ndarray,
    head_final: np.ndarray,
    target: np.ndarray,
    velocity: np.ndarray,
    settings: TrajectorySettings | None = None,
    head_velocity: np.ndarray | None = None,
    head_accel: np.ndarray | None = None,
) -> ShiftPlan:
    """Smooth pursuit of ``target`` moving at ``velocity`` (see the module doc). ValueError when
    the target is not usable (too near, not finite)."""
    s = settings or TrajectorySettings()
    lower, upper, vmax, amax = joint_limits(robot)
    vmax, amax = vmax * s.limit_margin, amax * s.limit_margin
    eye_start, head_start = np.asarray(eye_start, float), np.asarray(head_start, float)
    head_final = np.asarray(head_final, float)
    target_arr, v = np.asarray(target, float), np.asarray(velocity, float)
    if not (_usable_target(target_arr, head_final, robot, s) and np.all(np.isfinite(v))):
        raise ValueError("pursuit target not usable")
    head_delta = head_final - head_start
    T_head = max(
        head_duration(math.degrees(float(np.linalg.norm(head_delta))), s),
        limited_duration(head_delta, vmax[2:], amax[2:]),
    )
    head = Quintic.fit(head_start, head_final, T_head, head_velocity, head_accel)
    offset = np.asarray(robot.eye_offset_m, float)
    eye_end = np.array(aim_eyes(head_final, target_arr + v * s.pursuit_horizon_s, offset))
    plan = ShiftPlan(
        eye_start,
        np.clip(eye_end, lower[:2], upper[:2]),
        head,
        s.pursuit_horizon_s,
        target_arr,
        offset,
        True,
        np.zeros(2),
        lower[:2],
        upper[:2],
        target_velocity=v,
        horizon=s.pursuit_horizon_s,
        blend=s.pursuit_blend_s,
    )
    plan.blend_offset = eye_start - plan.wanted_eye(0.0)
    return plan


def _eye_duration(plan: ShiftPlan, vmax: np.ndarray, amax: np.ndarray, s: TrajectorySettings) -> tuple[float, Shape]:
    """Main-sequence duration and shape of the saccade to where the gaze lands (fixed point, 3 rounds)."""
    duration = s.saccade_intercept_s
    shape: Shape = MinJerkShape()
    for _ in range(3):
        delta = plan.stabilised_eye(duration) - plan.eye_start
        amplitude = math.degrees(float(np.linalg.norm(delta)))
        nominal, shape = planned_saccade(amplitude, s)
        duration = max(nominal, shape.limited_duration(delta, vmax, amax))
    return duration, shape
