"""Settings of the recorder: config section ``recorder``, env ``RGS_RECORDER_<FIELD>``, flags."""

from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, ConfigDict, Field


class Settings(BaseModel):
    """Config section ``recorder`` (env ``RGS_RECORDER_<FIELD>``)."""

    model_config = ConfigDict(extra="forbid")
    out: str | None = Field(
        None,
        description="MCAP file to write (unset: none, e.g. a live view only)",
        json_schema_extra={"metavar": "FILE"},
    )
    overwrite: bool = Field(False, description="replace an existing MCAP file")
    duration_s: float = Field(0.0, ge=0, description="seconds to record, then stop (0: until stopped)")
    port: int | None = Field(
        None, ge=0, le=65535, description="serve a Foxglove WebSocket view on this port (unset: no view; 0: any free)"
    )
    host: str = Field("127.0.0.1", description="address the Foxglove WebSocket view binds to")
    robot_file: str = Field("head", description="robot file (name or path) whose eye offset places the eyes in 3-D")
    scene_hz: float = Field(
        15.0, ge=0, description="most 3-D scene and head transform updates per second (0: every joint state)"
    )
    info_timeout_s: float = Field(
        10.0, gt=0, description="seconds to keep asking sensor/info for the camera calibration"
    )
    compression: Literal["lz4", "zstd", "none"] = Field("lz4", description="MCAP chunk compression")
