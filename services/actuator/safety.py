"""Safety layers of the host: joint-limit clamps, velocity/acceleration limits, a watchdog.

These run on every control tick, after the trajectory and before the sync write, so no
command reaches the servos outside the robot model's limits whatever the planner or an
inbound message asks for. Radians, seconds, joint order ``common.robot.JOINTS``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from common.robot import JOINTS, RobotModel
from services.actuator.trajectory import joint_limits


@dataclass
class Limiter:
    """Clamps setpoints to the joint limits, then limits their velocity and acceleration.

    Holds the last commanded position and velocity; ``reset`` pins it to a measured pose.
    """

    lower: np.ndarray
    upper: np.ndarray
    vmax: np.ndarray
    amax: np.ndarray
    position: np.ndarray = field(default_factory=lambda: np.zeros(len(JOINTS)))
    velocity: np.ndarray = field(default_factory=lambda: np.zeros(len(JOINTS)))
    acceleration: np.ndarray = field(default_factory=lambda: np.zeros(len(JOINTS)))

    @classmethod
    def for_robot(cls, robot: RobotModel) -> Limiter:
        lo, hi, vmax, amax = joint_limits(robot)
        rest_eye, rest_head = robot.rest_pose()
        return cls(lo, hi, vmax, amax, position=np.array([*rest_eye, *rest_head], float))

    def reset(self, position: np.ndarray) -> None:
        """Pin to ``position`` (clamped) at rest: the next setpoints start from there."""
        self.position = np.clip(np.asarray(position, float), self.lower, self.upper)
        self.velocity = np.zeros(len(self.position))
        self.acceleration = np.zeros(len(self.position))

    def clamp(self, desired: np.ndarray) -> tuple[np.ndarray, list[str]]:
        """Desired pose clamped to the limits, and the joints that had to be clamped."""
        desired = np.asarray(desired, float)
        clamped = np.clip(desired, self.lower, self.upper)
        names = [j for j, a, b in zip(JOINTS, desired, clamped) if abs(a - b) > 1e-9]
        return clamped, names

    def step(self, desired: np.ndarray, dt: float) -> tuple[np.ndarray, list[str]]:
        """The next commanded pose toward ``desired`` after ``dt`` seconds; clamped joints."""
        target, clamped = self.clamp(desired)
        if dt <= 0:
            return self.position.copy(), clamped
        wanted = (target - self.position) / dt
        dv = self.amax * dt
        velocity = np.clip(np.clip(wanted, self.velocity - dv, self.velocity + dv), -self.vmax, self.vmax)
        self.acceleration = (velocity - self.velocity) / dt
        self.velocity = velocity
        self.position = np.clip(self.position + velocity * dt, self.lower, self.upper)
        return self.position.copy(), clamped


@dataclass
class Watchdog:
    """Host watchdog: no command for ``hold_after_s`` → hold; for ``rest_after_s`` → rest.

    The STS servos have no bus watchdog, so the host must do this itself.
    """

    hold_after_s: float = 3.0
    rest_after_s: float = 10.0
    last_command: float | None = None

    def feed(self, now: float) -> None:
        self.last_command = now

    def level(self, now: float) -> str:
        """'ok', 'hold' or 'rest' for the time since the last command ('ok' before any)."""
        if self.last_command is None:
            return "ok"
        idle = now - self.last_command
        if idle >= self.rest_after_s:
            return "rest"
        return "hold" if idle >= self.hold_after_s else "ok"
