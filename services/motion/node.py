"""The motion service: gaze/target + joint/state → gaze/shift.

On each GazeTarget with a 3-D point, the condition c is built from the latest JointState
(the robot's rest pose, flagged ``rest_pose_assumed``, until one arrives); a code is drawn
from the prior and decoded; the result is held inside the joint limits, optionally eye-refined,
and published. A target without a point (a 'hold') produces no shift. Bad input is logged
and dropped; the service keeps running.
"""

from __future__ import annotations

import argparse
import logging
import threading
from pathlib import Path
from typing import Literal

from pydantic import BaseModel, ConfigDict, Field

from common.errors import RejectedInput
from common.messages import GazeShift, GazeTarget, JointState

log = logging.getLogger(__name__)


class MotionSettings(BaseModel):
    """Section ``motion`` of the config file; env RGS_MOTION_<FIELD>; flags."""

    model_config = ConfigDict(extra="forbid")
    robot_model: str | None = None  # robot file name or path (default: the bus robot's name)
    checkpoint: str | None = None  # checkpoint directory (default: the shipped one)
    code_mode: Literal["sample", "argmax"] = "sample"  # draw codes from the prior, or the arg-max (deterministic)
    temperature: float = Field(1.0, gt=0.0)
    refine_eyes: bool = True
    seed: int | None = None
    min_distance_m: float = Field(0.15, gt=0.0)
    threads: int = Field(1, ge=1)


class MotionService:
    """The service's logic without Zenoh: state (last joint state) and one handler per topic."""

    def __init__(self, generator, rest_pose: tuple[tuple[float, float], tuple[float, float, float]]):
        self.generator = generator
        self._rest = rest_pose
        self._lock = threading.Lock()
        self._joint: JointState | None = None

    def on_joint_state(self, msg: JointState, key: str = "") -> None:
        with self._lock:
            self._joint = msg

    def current_pose(self) -> tuple[tuple[float, float], tuple[float, float, float], bool]:
        """(eye, head, rest_pose_assumed) from the latest joint state."""
        with self._lock:
            joint = self._joint
        if joint is None:
            return self._rest[0], self._rest[1], True
        return joint.eye.as_tuple(), joint.head.as_tuple(), False

    def on_target(self, msg: GazeTarget, key: str = "") -> GazeShift | None:
        """The shift for one target, or None (hold, or rejected with a logged reason)."""
        if msg.point_3d is None:
            log.debug("cycle %d: target without a 3-D point (source %s): holding", msg.cycle, msg.source)
            return None
        eye, head, rest = self.current_pose()
        try:
            shift = self.generator.shift(eye, head, msg.point_3d, cycle=msg.cycle, rest_pose_assumed=rest)
        except RejectedInput as exc:
            log.warning("cycle %d: rejected target from %s: %s", msg.cycle, key or "gaze/target", exc)
            return None
        log.info(
            "cycle %d: code %s (p=%.2f) d_eye=(%.1f, %.1f) d_head=(%.1f, %.1f, %.1f) deg%s%s",
            msg.cycle,
            shift.code,
            shift.code_probs[shift.code],
            *_deg(shift.d_eye.as_tuple()),
            *_deg(shift.d_head.as_tuple()),
            " clamped " + ",".join(shift.clamped) if shift.clamped else "",
            " (rest pose assumed)" if rest else "",
        )
        return shift


def _deg(values: tuple[float, ...]) -> list[float]:
    return [v * 57.29577951308232 for v in values]


def build_service(settings: MotionSettings, robot_name: str = "head") -> MotionService:
    """Load the robot and the checkpoint; RobotModelError / ModelError name what is wrong."""
    import torch

    from common.robot import load_robot
    from services.motion.model import load_checkpoint, load_default
    from services.motion.shift import MotionGenerator, ShiftSettings

    torch.set_num_threads(settings.threads)
    robot = load_robot(settings.robot_model or robot_name)
    checkpoint = load_checkpoint(Path(settings.checkpoint)) if settings.checkpoint else load_default()
    shift_settings = ShiftSettings(
        mode=settings.code_mode,
        temperature=settings.temperature,
        refine_eyes=settings.refine_eyes,
        seed=settings.seed,
        min_distance_m=settings.min_distance_m,
    )
    return MotionService(MotionGenerator.from_checkpoint(checkpoint, robot, shift_settings), robot.rest_pose())


def serve(node, service: MotionService):
    """Wire the service to a Node: subscribe target and joint state; returns the shift publisher."""
    publisher = node.publisher("shift", GazeShift)

    def on_target(msg: GazeTarget, key: str) -> None:
        shift = service.on_target(msg, key)
        if shift is not None:
            publisher.put(shift)

    node.subscribe("joint_state", JointState, service.on_joint_state)
    node.subscribe("target", GazeTarget, on_target)
    return publisher


def add_arguments(parser: argparse.ArgumentParser) -> None:
    g = parser.add_argument_group("motion")
    g.add_argument("--robot-model", dest="robot_model", help="robot model file name or path (default: --robot)")
    g.add_argument("--checkpoint", help="checkpoint directory (default: the shipped model)")
    g.add_argument(
        "--code-mode",
        dest="code_mode",
        choices=["sample", "argmax"],
        help="sample codes from the prior, or take the arg-max (deterministic)",
    )
    g.add_argument("--temperature", type=float, help="sampling temperature on top of the calibrated prior (default 1)")
    g.add_argument(
        "--refine-eyes",
        dest="refine_eyes",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="re-aim the eyes so the gaze lands exactly on the target (default on)",
    )
    g.add_argument("--seed", type=int, help="seed of the code sampler")


def main(args: argparse.Namespace) -> int:
    from common.bus import open_node
    from common.cli import bus_config, file_config
    from common.config import load_settings

    settings = load_settings(MotionSettings, "motion", file_config(args), vars(args))
    bus = bus_config(args)
    service = build_service(settings, bus.robot)
    with open_node(bus, "motion") as node:
        serve(node, service)
        log.info(
            "motion ready (mode %s, temperature %.2f, refine_eyes %s)",
            settings.code_mode,
            settings.temperature,
            settings.refine_eyes,
        )
        node.wait_until_stopped()
    return 0
