"""The robot model file: joint limits, eye-centre offset, servo map, camera extrinsics.

One YAML file per robot under ``deploy/robots/<name>.yaml``, validated at start-up. Angles in
the file are degrees (``*_deg``) because people calibrate in degrees; the model exposes radians.
"""

from __future__ import annotations

import math
import os
from importlib import resources
from pathlib import Path
from typing import Literal

import numpy as np
import yaml
from numpy.typing import NDArray
from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from common.errors import RobotModelError, describe_validation
from common.geometry import PinholeCamera, camera_pose
from common.keys import check_name

JOINTS: tuple[str, ...] = ("eye_yaw", "eye_pitch", "head_yaw", "head_pitch", "head_roll")
EYE_JOINTS = JOINTS[:2]
HEAD_JOINTS = JOINTS[2:]
ROBOTS_DIR = Path(str(resources.files("deploy") / "robots"))  # package data: works from a wheel too


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)


class ServoSpec(_Strict):
    """How one joint maps to one servo: ticks = zero_ticks + direction·ticks_per_rad·angle."""

    id: int = Field(ge=0, le=252)
    zero_ticks: int = 2048
    direction: Literal[1, -1] = 1
    ticks_per_rev: int = Field(4096, gt=0)

    @property
    def ticks_per_rad(self) -> float:
        return self.ticks_per_rev / (2.0 * math.pi)

    def to_ticks(self, angle_rad: float) -> int:
        return int(round(self.zero_ticks + self.direction * self.ticks_per_rad * angle_rad))

    def to_rad(self, ticks: int) -> float:
        return (ticks - self.zero_ticks) / (self.direction * self.ticks_per_rad)


class JointSpec(_Strict):
    """Limits and dynamics of one joint (degrees in the file)."""

    min_deg: float
    max_deg: float
    rest_deg: float = 0.0
    max_velocity_deg_s: float = Field(gt=0)
    max_accel_deg_s2: float = Field(gt=0)
    servo: ServoSpec

    @model_validator(mode="after")
    def _ordered(self) -> JointSpec:
        if not self.min_deg < self.max_deg:
            raise ValueError(f"min_deg ({self.min_deg}) must be below max_deg ({self.max_deg})")
        if not self.min_deg <= self.rest_deg <= self.max_deg:
            raise ValueError(f"rest_deg ({self.rest_deg}) must lie within [min_deg, max_deg]")
        return self

    @property
    def limits_rad(self) -> tuple[float, float]:
        return math.radians(self.min_deg), math.radians(self.max_deg)

    @property
    def rest_rad(self) -> float:
        return math.radians(self.rest_deg)

    def clamp(self, angle_rad: float) -> float:
        lo, hi = self.limits_rad
        return min(max(angle_rad, lo), hi)


class CameraSpec(_Strict):
    """Fixed camera: pose of its viewing axis in the base frame and default intrinsics."""

    position_m: tuple[float, float, float]
    yaw_deg: float = 0.0
    pitch_deg: float = 0.0  # positive = looking down
    roll_deg: float = 0.0
    width: int = Field(640, gt=0)
    height: int = Field(480, gt=0)
    fx: float = Field(600.0, gt=0)
    fy: float = Field(600.0, gt=0)
    cx: float = 320.0
    cy: float = 240.0
    depth_scale: float = Field(0.001, gt=0)

    def T_base_cam(self) -> NDArray[np.float64]:
        return camera_pose(
            self.position_m, math.radians(self.yaw_deg), math.radians(self.pitch_deg), math.radians(self.roll_deg)
        )

    def pinhole(self, width: int | None = None, height: int | None = None) -> PinholeCamera:
        """The camera as a PinholeCamera, intrinsics scaled to ``width`` × ``height`` when given."""
        cam = PinholeCamera(
            self.width, self.height, self.fx, self.fy, self.cx, self.cy, self.T_base_cam(), self.depth_scale
        )
        return cam.scaled(width or self.width, height or self.height)


class BusSpec(_Strict):
    """Default servo bus of the robot."""

    protocol: Literal["feetech", "dynamixel"] = "feetech"
    port: str = "/dev/ttyUSB0"
    baudrate: int = Field(1_000_000, gt=0)


class RobotModel(_Strict):
    """A robot head: 2-DoF eyes, 3-DoF head, a fixed camera and a servo bus."""

    name: str
    eye_offset_m: tuple[float, float, float]
    joints: dict[str, JointSpec]
    camera: CameraSpec
    bus: BusSpec = BusSpec()

    @model_validator(mode="after")
    def _complete(self) -> RobotModel:
        check_name(self.name)
        missing = [j for j in JOINTS if j not in self.joints]
        extra = [j for j in self.joints if j not in JOINTS]
        if missing or extra:
            raise ValueError(f"joints must be exactly {list(JOINTS)}; missing {missing}, unknown {extra}")
        ids = [self.joints[j].servo.id for j in JOINTS]
        if len(set(ids)) != len(ids):
            raise ValueError(f"servo ids must be distinct, got {ids}")
        return self

    def limits_rad(self, joint: str) -> tuple[float, float]:
        return self.joints[joint].limits_rad

    def rest_pose(self) -> tuple[tuple[float, float], tuple[float, float, float]]:
        """(eye, head) rest pose in radians."""
        rest = [self.joints[j].rest_rad for j in JOINTS]
        return (rest[0], rest[1]), (rest[2], rest[3], rest[4])

    def clamp(
        self, eye: tuple[float, float], head: tuple[float, float, float]
    ) -> tuple[tuple[float, float], tuple[float, float, float], list[str]]:
        """Clamp a pose to the joint limits; also return the joints that were clamped."""
        values = list(eye) + list(head)
        out, clamped = [], []
        for name, value in zip(JOINTS, values):
            c = self.joints[name].clamp(value)
            if abs(c - value) > 1e-12:
                clamped.append(name)
            out.append(c)
        return (out[0], out[1]), (out[2], out[3], out[4]), clamped


def robot_path(name_or_path: str) -> Path:
    """Path of a robot file: an existing path, or ``<name>.yaml`` in $RGS_ROBOTS_DIR or deploy/robots."""
    candidate = Path(name_or_path)
    if candidate.suffix in (".yaml", ".yml") and candidate.exists():
        return candidate
    check_name(name_or_path)
    for folder in (os.environ.get("RGS_ROBOTS_DIR"), ROBOTS_DIR):
        if folder and (Path(folder) / f"{name_or_path}.yaml").exists():
            return Path(folder) / f"{name_or_path}.yaml"
    raise RobotModelError(f"unknown robot {name_or_path!r}: no {name_or_path}.yaml in $RGS_ROBOTS_DIR or {ROBOTS_DIR}")


def load_robot(name_or_path: str = "head") -> RobotModel:
    """Load and validate a robot model; errors name the file and the field."""
    path = robot_path(name_or_path)
    try:
        data = yaml.safe_load(path.read_text())
    except yaml.YAMLError as exc:
        raise RobotModelError(f"{path}: not valid YAML: {exc}") from None
    if not isinstance(data, dict):
        raise RobotModelError(f"{path}: expected a mapping at top level")
    try:
        return RobotModel.model_validate(data)
    except ValidationError as exc:
        raise RobotModelError(f"{path}: {describe_validation(exc)}") from None
