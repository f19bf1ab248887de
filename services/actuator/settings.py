"""Settings of the actuator service: config section ``actuator``, env ``RGS_ACTUATOR_<FIELD>``, flags."""

from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, ConfigDict, Field


class Settings(BaseModel):
    """Config section ``actuator`` (env ``RGS_ACTUATOR_<FIELD>``, flags win)."""

    model_config = ConfigDict(extra="forbid")
    backend: Literal["feetech", "dynamixel", "sim"] = Field(
        "sim", description="servo bus protocol, or sim (an in-process kinematic head, no serial)"
    )
    port: str | None = Field(
        None, description="serial device, pty path or pyserial URL (unset: the robot file's bus port)"
    )
    baudrate: int | None = Field(None, gt=0, description="serial baud rate, in bit/s (unset: the robot file's)")
    robot_model: str = Field("head", description="robot model name or YAML path (deploy/robots/<name>.yaml)")
    rate_hz: float = Field(
        100.0, gt=0, le=1000, description="control rate: one sync read + one sync write per tick, in Hz"
    )
    state_rate_hz: float = Field(50.0, gt=0, description="joint/state publish rate, in Hz")
    timeout_ms: float = Field(10.0, gt=0, description="servo reply timeout per request, in ms")
    retries: int = Field(1, ge=0, description="retries of a request the servos did not answer")
    hold_after_s: float = Field(3.0, gt=0, description="watchdog: hold the pose after this long without shifts, in s")
    rest_after_s: float = Field(
        10.0, gt=0, description="watchdog: go to rest and release torque after this long without shifts, in s"
    )
    torque_on_start: bool = Field(False, description="pin goals and enable torque at start (off: at the first shift)")
    max_shift_s: float = Field(10.0, gt=0, description="a shift asking for a longer head movement is refused, in s")
    max_target_m: float = Field(20.0, gt=0, description="a shift whose target point is farther is refused, in m")
    max_stamp_ahead_s: float = Field(
        2.0, gt=0, description="a shift or e-stop release stamped further ahead of this clock is refused, in s"
    )
    max_stamp_age_s: float = Field(
        30.0, gt=0, description="a shift or e-stop release stamped longer ago is refused, in s"
    )
    max_cycle_jump: int = Field(
        100, ge=1, description="a shift numbered more cycles away from the current cycle is refused"
    )
    realtime_priority: int = Field(
        0,
        ge=0,
        le=99,
        description="SCHED_FIFO priority of the control loop (needs CAP_SYS_NICE); 0 = off",
    )
