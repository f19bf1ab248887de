"""Settings of the motion service: config section ``motion``, env ``RGS_MOTION_<FIELD>``, flags."""

from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, ConfigDict, Field


class Settings(BaseModel):
    """Section ``motion`` of the config file; env RGS_MOTION_<FIELD>; flags."""

    model_config = ConfigDict(extra="forbid")
    robot_model: str | None = Field(
        None, description="robot model file name or path (unset: the bus robot's name, --robot)"
    )
    checkpoint: str | None = Field(
        None, description="checkpoint directory (unset: the shipped model)", json_schema_extra={"metavar": "DIR"}
    )
    code_mode: Literal["sample", "argmax"] = Field(
        "sample", description="draw codes from the prior, or take the arg-max (deterministic)"
    )
    temperature: float = Field(1.0, gt=0.0, description="sampling temperature on top of the calibrated prior (p^(1/T))")
    refine_eyes: bool = Field(True, description="re-aim the eyes so the gaze lands exactly on the target")
    fixation_tolerance_deg: float = Field(
        5.0,
        ge=0.0,
        le=20.0,
        description="a target this close to the current gaze is fixated: the head stays, the eyes correct (0: off), in deg",
    )
    pursuit_tolerance_deg: float = Field(
        10.0,
        ge=0.0,
        le=30.0,
        description="a pursuit target this close to the current gaze is followed smoothly, farther a saccade catches "
        "up (0: pursuit off), in deg",
    )
    pursuit_head_share: float = Field(
        0.8,
        ge=0.0,
        le=1.0,
        description="share of the way the head turns towards a pursued target (the eyes do the rest)",
    )
    pursuit_lead_s: float = Field(0.3, ge=0.0, le=2.0, description="the head aims where a pursued target will be, in s")
    seed: int | None = Field(None, description="seed of the code sampler (unset: a fresh one)")
    min_distance_m: float = Field(0.15, gt=0.0, description="targets closer than this are inside the head, in m")
    max_distance_m: float = Field(
        20.0, gt=0.0, description="targets farther than this from the head are refused (beyond its reach), in m"
    )
    max_stamp_ahead_s: float = Field(
        2.0, gt=0, description="a target or joint state stamped further ahead of this clock is refused, in s"
    )
    max_stamp_age_s: float = Field(
        30.0, gt=0, description="a target or joint state stamped longer ago is refused, in s"
    )
    max_cycle_jump: int = Field(100, ge=1, description="a target numbered more cycles from the current one is refused")
