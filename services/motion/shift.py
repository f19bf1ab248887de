"""(eye, head, target) → GazeShift: the motion model as a plain in-process API.

The service (``services.motion.node``) and the demo both use ``MotionGenerator``::

    gen = MotionGenerator.from_directory(None, load_robot("head"))  # the shipped model
    shift = gen.shift((0.0, 0.0), (0.0, 0.087, 0.0), (1.0, 0.4, 0.1))

Eye (yaw, pitch) is relative to the head, head (yaw, pitch, roll) in the base frame, radians;
the target is metres in the base frame. The result keeps θ_final = θ + Δθ exactly, after the
joint limits (and the optional eye refinement) have been applied.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from common.errors import RejectedInput
from common.geometry import aim_eyes, direction_angles, gaze_error, head_rotation
from common.messages import EyePose, GazeShift, HeadPose
from common.robot import JOINTS, RobotModel
from services.motion.inference import NumpyMotion, final_pose_np, limits_array, load_inference

if TYPE_CHECKING:  # the torch side, imported only where a Checkpoint is already loaded
    from services.motion.model import Checkpoint

log = logging.getLogger(__name__)
Mode = Literal["sample", "argmax"]


class ShiftSettings(BaseModel):
    """How codes are chosen and results post-processed."""

    model_config = ConfigDict(extra="forbid")
    mode: Mode = "sample"  # sample a code from the prior, or take the arg-max (deterministic)
    temperature: float = Field(1.0, gt=0.0)  # on top of the prior's calibrated temperature
    refine_eyes: bool = True  # re-aim the eyes so the gaze lands exactly on the target
    seed: int | None = None  # seed of the code sampler (None: from the OS)
    min_distance_m: float = Field(0.15, gt=0.0)  # closer to the head's rotation centre = inside the head
    max_distance_m: float = Field(20.0, gt=0.0)  # farther targets are no gaze targets of a robot head


@dataclass
class Decoded:
    """One decoded shift before it becomes a message: code, probabilities and final pose."""

    code: int
    probs: np.ndarray
    eye_final: np.ndarray
    head_final: np.ndarray
    clamped: list[str]


def _finite(name: str, values: Sequence[float], size: int) -> np.ndarray:
    arr = np.asarray(values, dtype=np.float64).reshape(-1)
    if arr.shape != (size,):
        raise RejectedInput(f"{name} must have {size} values, got {arr.shape[0]}")
    if not np.all(np.isfinite(arr)):
        raise RejectedInput(f"{name} contains NaN or infinity: {arr.tolist()}")
    return arr


class MotionGenerator:
    """Samples and decodes gaze shifts for one robot."""

    def __init__(self, motion: NumpyMotion, robot: RobotModel, settings: ShiftSettings | None = None):
        self.fast = motion
        self.robot = robot
        self.settings = settings or ShiftSettings()
        self.limits = limits_array(robot)
        self.eye_offset = np.asarray(robot.eye_offset_m, dtype=np.float64)
        self.rng = np.random.default_rng(self.settings.seed)
        self._reach = self._reach_deg()
        if not np.allclose(motion.eye_offset, robot.eye_offset_m, atol=1e-6):
            log.warning(
                "checkpoint was trained for eye offset %s m, robot %r has %s m: motions follow the checkpoint's geometry, refinement the robot's",
                motion.eye_offset.round(4).tolist(),
                robot.name,
                list(robot.eye_offset_m),
            )

    @classmethod
    def from_checkpoint(
        cls, checkpoint: Checkpoint, robot: RobotModel, settings: ShiftSettings | None = None
    ) -> MotionGenerator:
        """From a loaded torch ``Checkpoint`` (training, evaluation, plots)."""
        return cls(NumpyMotion.from_model(checkpoint.model), robot, settings)

    @classmethod
    def from_directory(
        cls, path: str | Path | None, robot: RobotModel, settings: ShiftSettings | None = None
    ) -> MotionGenerator:
        """From a checkpoint directory (None: the shipped one) through its numpy export: no torch."""
        return cls(load_inference(path), robot, settings)

    # ----------------------------------------------------------------- validation
    def _reach_deg(self) -> dict[str, tuple[float, float]]:
        """Gaze reach (deg) of head + eyes: azimuth (right, left) and elevation (up, down) limits."""
        lim = {j: tuple(math.degrees(v) for v in self.robot.limits_rad(j)) for j in JOINTS}
        return {
            "azimuth": (lim["head_yaw"][0] + lim["eye_yaw"][0], lim["head_yaw"][1] + lim["eye_yaw"][1]),
            "pitch": (lim["head_pitch"][0] + lim["eye_pitch"][0], lim["head_pitch"][1] + lim["eye_pitch"][1]),
        }

    def check_target(self, target: Sequence[float]) -> np.ndarray:
        """The target as an array, or RejectedInput when it is NaN, inside the head or out of reach."""
        t = _finite("target", target, 3)
        distance = math.hypot(*t.tolist())
        if not distance <= self.settings.max_distance_m:
            raise RejectedInput(
                f"target {distance:.3g} m from the head is beyond its reach (at most {self.settings.max_distance_m} m)"
            )
        if distance < self.settings.min_distance_m:
            raise RejectedInput(
                f"target {t.round(3).tolist()} m is inside the head: {distance:.3f} m from its rotation centre "
                f"(minimum {self.settings.min_distance_m} m)"
            )
        azimuth = math.degrees(math.atan2(t[1], t[0]))
        pitch = math.degrees(math.atan2(-t[2], math.hypot(t[0], t[1])))
        lo, hi = self._reach["azimuth"]
        if not lo <= azimuth <= hi:
            raise RejectedInput(
                f"target {t.round(3).tolist()} m is behind the head: azimuth {azimuth:.0f} deg is outside "
                f"the reach of head and eyes [{lo:.0f}, {hi:.0f}] deg"
            )
        lo, hi = self._reach["pitch"]
        if not lo <= pitch <= hi:
            raise RejectedInput(
                f"target {t.round(3).tolist()} m is out of reach: pitch {pitch:.0f} deg (down-positive) "
                f"is outside [{lo:.0f}, {hi:.0f}] deg"
            )
        return t

    # ----------------------------------------------------------------- inference
    def choose(self, probs: np.ndarray) -> int:
        """A code: the arg-max, or a draw from probs^(1/T) (renormalised)."""
        if self.settings.mode == "argmax":
            return int(np.argmax(probs))
        p = probs ** (1.0 / self.settings.temperature) if self.settings.temperature != 1.0 else probs
        cdf = np.cumsum(p)
        return int(min(np.searchsorted(cdf, self.rng.random() * cdf[-1], side="right"), len(p) - 1))

    def decode(self, eye: np.ndarray, head: np.ndarray, target: np.ndarray) -> Decoded:
        """Prior → code → decoder → limits (→ refinement) for one condition (numpy path)."""
        f = self.fast.features(eye, head, target)
        probs = self.fast.probs(f)
        code = self.choose(probs)
        y = self.fast.decode(f, code)
        eye_f, head_f, mask = final_pose_np(
            eye, head, target, y, self.limits, self.eye_offset, self.settings.refine_eyes
        )
        return Decoded(code, probs, eye_f, head_f, [j for j, m in zip(JOINTS, mask) if m])

    def shift(
        self,
        eye: Sequence[float],
        head: Sequence[float],
        target: Sequence[float],
        cycle: int = 0,
        rest_pose_assumed: bool = False,
    ) -> GazeShift:
        """The GazeShift for one target; RejectedInput for NaN or unreachable input."""
        start = time.perf_counter()
        eye_a, head_a = _finite("eye pose", eye, 2), _finite("head pose", head, 3)
        target_a = self.check_target(target)
        with np.errstate(all="ignore"):
            d = self.decode(eye_a, head_a, target_a)
        if not (np.all(np.isfinite(d.eye_final)) and np.all(np.isfinite(d.head_final))):
            raise RejectedInput(f"target {target_a.round(3).tolist()} m gives no finite joint angles")
        return _gaze_shift(
            cycle,
            target_a,
            eye_a,
            head_a,
            d.eye_final,
            d.head_final,
            start,
            code=d.code,
            code_probs=d.probs.tolist(),
            refined=self.settings.refine_eyes,
            clamped=d.clamped,
            rest_pose_assumed=rest_pose_assumed,
        )

    def fixate(
        self,
        eye: Sequence[float],
        head: Sequence[float],
        gaze_eye: Sequence[float],
        gaze_head: Sequence[float],
        target: Sequence[float],
        tolerance_rad: float,
        cycle: int = 0,
        rest_pose_assumed: bool = False,
    ) -> GazeShift | None:
        """A fixation of ``target`` when it lies within ``tolerance_rad`` of the gaze of
        (``gaze_eye``, ``gaze_head``), the pose the head is in or on its way to; else None.

        The head keeps ``gaze_head`` (no new head movement) and the eyes re-aim at the target from
        there: at most a corrective saccade. None too when the eyes cannot reach the target from
        that head pose (the model plans a shift instead). RejectedInput for NaN or unreachable input.
        """
        start = time.perf_counter()
        eye_a, head_a = _finite("eye pose", eye, 2), _finite("head pose", head, 3)
        ref_eye, ref_head = _finite("fixated eye pose", gaze_eye, 2), _finite("fixated head pose", gaze_head, 3)
        target_a = self.check_target(target)
        if not gaze_error(ref_eye, ref_head, target_a, self.eye_offset) <= tolerance_rad:
            return None
        head_f = np.clip(ref_head, self.limits[2:, 0], self.limits[2:, 1])
        with np.errstate(all="ignore"):
            eye_f = np.array(aim_eyes(head_f, target_a, self.eye_offset))
        inside = np.all(eye_f >= self.limits[:2, 0]) and np.all(eye_f <= self.limits[:2, 1])
        if not (np.all(np.isfinite(eye_f)) and inside):
            return None
        return _gaze_shift(
            cycle, target_a, eye_a, head_a, eye_f, head_f, start, refined=True, rest_pose_assumed=rest_pose_assumed
        )

    def gaze_error(self, eye: Sequence[float], head: Sequence[float], target: Sequence[float]) -> float:
        """Angle (rad) between the gaze of (eye, head) and the direction to ``target``."""
        return float(
            gaze_error(np.asarray(eye, float), np.asarray(head, float), np.asarray(target, float), self.eye_offset)
        )

    def pursue(
        self,
        eye: Sequence[float],
        head: Sequence[float],
        gaze_eye: Sequence[float],
        gaze_head: Sequence[float],
        target: Sequence[float],
        velocity: Sequence[float],
        tolerance_rad: float,
        head_share: float = 1.0,
        lead_s: float = 0.3,
        cycle: int = 0,
        rest_pose_assumed: bool = False,
    ) -> GazeShift | None:
        """Smooth pursuit of a target moving at ``velocity`` (m/s, base frame) when it lies within
        ``tolerance_rad`` of the gaze of (``gaze_eye``, ``gaze_head``); else None (a saccade is due).

        The head turns ``head_share`` of the way from ``gaze_head`` towards facing where the target
        will be in ``lead_s`` (the eyes do the rest); the eyes aim at the target from there (the
        actuator makes them follow the moving point, without a saccade)."""
        start = time.perf_counter()
        eye_a, head_a = _finite("eye pose", eye, 2), _finite("head pose", head, 3)
        ref_eye, ref_head = _finite("pursued eye pose", gaze_eye, 2), _finite("pursued head pose", gaze_head, 3)
        target_a = self.check_target(target)
        v = _finite("target velocity", velocity, 3)
        if not gaze_error(ref_eye, ref_head, target_a, self.eye_offset) <= tolerance_rad:
            return None
        ahead = target_a + v * lead_s
        yaw, pitch = direction_angles(ahead - head_rotation(*ref_head) @ self.eye_offset)
        facing = np.array([yaw, pitch, ref_head[2]])
        head_f = np.clip(ref_head + head_share * (facing - ref_head), self.limits[2:, 0], self.limits[2:, 1])
        with np.errstate(all="ignore"):
            eye_f = np.array(aim_eyes(head_f, target_a, self.eye_offset))
        if not np.all(np.isfinite(eye_f)):
            return None
        eye_f = np.clip(eye_f, self.limits[:2, 0], self.limits[:2, 1])
        return _gaze_shift(
            cycle,
            target_a,
            eye_a,
            head_a,
            eye_f,
            head_f,
            start,
            refined=True,
            rest_pose_assumed=rest_pose_assumed,
            pursuit=True,
            target_velocity=tuple(float(x) for x in v),
        )

    def all_codes(
        self, eye: Sequence[float], head: Sequence[float], target: Sequence[float]
    ) -> tuple[np.ndarray, np.ndarray]:
        """(probs (K,), raw decoded increments (K, 5) rad) of every code for one condition;
        RejectedInput for NaN or unreachable input, as ``shift``."""
        eye_a, head_a = _finite("eye pose", eye, 2), _finite("head pose", head, 3)
        target_a = self.check_target(target)
        with np.errstate(all="ignore"):
            f = self.fast.features(eye_a, head_a, target_a)
            return self.fast.probs(f), self.fast.decode_all(f)


def _gaze_shift(cycle, target, eye, head, eye_final, head_final, started: float, **fields) -> GazeShift:
    """A GazeShift from its start and final poses (the increments are their difference)."""
    d_eye, d_head = np.asarray(eye_final) - eye, np.asarray(head_final) - head
    return GazeShift(
        cycle=cycle,
        target_point=tuple(target.tolist()),
        eye_start=EyePose(yaw=eye[0], pitch=eye[1]),
        head_start=HeadPose(yaw=head[0], pitch=head[1], roll=head[2]),
        d_eye=EyePose(yaw=d_eye[0], pitch=d_eye[1]),
        d_head=HeadPose(yaw=d_head[0], pitch=d_head[1], roll=d_head[2]),
        eye_final=EyePose(yaw=eye_final[0], pitch=eye_final[1]),
        head_final=HeadPose(yaw=head_final[0], pitch=head_final[1], roll=head_final[2]),
        latency_s=time.perf_counter() - started,
        **fields,
    )
