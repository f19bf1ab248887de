"""Settings of the capture service: config section ``capture``, env ``RGS_CAPTURE_<FIELD>``, flags."""

from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, ConfigDict, Field


class Settings(BaseModel):
    """Settings of the capture service (section ``capture`` of the config file)."""

    model_config = ConfigDict(extra="forbid")
    source: str = Field("scenario", description="frame source: realsense | orbbec | opencv | replay | scenario")
    scenario: str | None = Field(
        None,
        description="scenario YAML for source scenario (unset: the bundled demo scene)",
        json_schema_extra={"metavar": "FILE"},
    )
    recording: str | None = Field(
        None, description="recording folder for source replay", json_schema_extra={"metavar": "DIR"}
    )
    bag: str | None = Field(
        None, description="RealSense .bag file to play instead of a device", json_schema_extra={"metavar": "FILE"}
    )
    device: str | None = Field(None, description="OpenCV camera index / video file / URL, or RealSense serial")
    width: int = Field(640, gt=0, description="frame width, in pixels")
    height: int = Field(480, gt=0, description="frame height, in pixels")
    fps: float = Field(15.0, gt=0, description="frame rate, in frames per second", json_schema_extra={"metavar": "FPS"})
    audio: str = Field(
        "auto",
        description="audio source: auto (the frame source's, else the microphone) | source | microphone | wav | none",
    )
    wav: str | None = Field(None, description="WAV file for audio wav", json_schema_extra={"metavar": "FILE"})
    audio_device: str | None = Field(None, description="sounddevice input device (unset: the default input)")
    chunk_ms: int = Field(40, ge=20, le=100, description="audio chunk length, 20-100 ms")
    color_encoding: Literal["jpeg", "png", "rgb8"] = Field("jpeg", description="encoding of the colour frames")
    jpeg_quality: int = Field(90, ge=1, le=100, description="JPEG quality of the colour frames, 1-100")
    depth_encoding: Literal["raw16", "png16"] = Field(
        "raw16", description="encoding of the depth frames: raw16 (raw rows) | png16 (lossless, for a narrow link)"
    )
    depth_decimation: int = Field(
        1, ge=1, le=4, description="shrink depth this many times each way (block median, as a sensor's filter), 1-4"
    )
    realtime: bool = Field(True, description="pace offline sources in real time (--no-realtime: as fast as possible)")
    prerender: bool = Field(
        False,
        description="source scenario: render every frame before the clock starts, then play them back "
        "(the host's cores stay free, as beside a camera; rendering costs about a core at 15 fps)",
    )
    loop: bool = Field(False, description="loop offline sources")
    seed: int = Field(0, description="scenario renderer seed")
    robot_model: str = Field("head", description="robot model for the camera extrinsics")
    max_frames: int = Field(0, ge=0, description="stop after this many frames (0: when the source ends)")
    wait_subscribers_s: float = Field(
        0.0,
        ge=0,
        description="wait up to this long for subscribers before the first frame, in s",
        json_schema_extra={"flag": "--wait-subscribers"},
    )
    shm_pool_mb: int = Field(64, gt=0, description="shared-memory pool for the frames (with --shared-memory), in MB")
