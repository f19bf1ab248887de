"""Settings of the perception service: config section ``perception``, env
``RGS_PERCEPTION_<FIELD>`` (nested sections as JSON), flags (``--speech-vad`` for ``speech.vad``)."""

from __future__ import annotations

from pydantic import BaseModel, ConfigDict, Field

from services.perception.models.pipeline import ModelSettings
from services.perception.speech import SpeechSettings


class Settings(BaseModel):
    """Settings of the perception service (config section ``perception``)."""

    model_config = ConfigDict(extra="forbid")
    cycle_s: float = Field(1.5, gt=0, description="cycle (window) length, in s")
    sample_hz: float = Field(10.0, gt=0, description="frames per second the people models run on, in Hz")
    grace_s: float = Field(0.05, ge=0, description="wait this long past a window's end for late frames, in s")
    depth_match_s: float = Field(
        0.1, ge=0, description="largest stamp difference of the final colour and depth frames, in s"
    )
    jpeg_quality: int = Field(80, ge=10, le=100, description="JPEG quality of the marked image, 10-100")
    announce_initial: bool = Field(False, description="'entered' events for people already there in the first cycle")
    every_frame: bool = Field(
        False,
        description="analyse every colour frame given, in order (queued while busy, never skipped), each window's "
        "image side built at its end: for a replay of the frames a recorded perception sampled; off (live): the "
        "newest frame is sampled, never a backlog",
    )
    look_max_deg: float = Field(
        20.0, gt=0, description="a person looks at the candidate nearest their facing within this angle, in deg"
    )
    look_eye_lead_deg: float = Field(
        25.0,
        ge=0,
        description="how much further than the head's turn the eyes may carry a look, in deg "
        "(eye-only range 16-20 deg, eyes saturating near 35 deg; 0: the head's facing only)",
    )
    point_max_deg: float = Field(
        15.0, gt=0, description="a person points at the candidate nearest their arm's ray within this angle, in deg"
    )
    min_event_fraction: float = Field(
        0.4, gt=0, le=1, description="share of a person's samples in the window an event must hold in, 0-1"
    )
    point_min_samples: int = Field(
        3,
        ge=1,
        description="a point must be held for at least this many sampled frames at sample_hz (fewer where a "
        "window was sampled more slowly: as many as fit in point_min_hold_s, never under 2)",
    )
    point_min_hold_s: float = Field(
        0.2, ge=0, description="and those samples must span at least this long (3 samples at 10 Hz: 0.2 s), in s"
    )
    point_carry_s: float = Field(
        1.5,
        ge=0,
        description="a point held at a window's end goes on in the next on one sighting of its arm at its target "
        "this soon after the last (0: every window holds its own), in s",
    )
    wave_min_amplitude: float = Field(
        0.25, gt=0, description="smallest side-to-side hand movement that is a wave, in shoulder widths"
    )
    info_timeout_s: float = Field(0.5, gt=0, description="timeout of one GET of sensor/info, in s")
    info_retry_s: float = Field(1.0, gt=0, description="pause between GETs of sensor/info until it answers, in s")
    source: str = Field("perception", description="source name the scenes carry")
    models: ModelSettings = Field(default_factory=ModelSettings, description="which model plays each role")
    speech: SpeechSettings = Field(default_factory=SpeechSettings, description="voice activity and speech recognition")
