"""The simulator's perception noise: ``NoiseConfig``, documented field by field, and its presets.

``NoiseConfig.preset`` gives ``none``, ``default``, ``heavy`` and ``perception``.
"""

from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, ConfigDict, Field


class NoiseConfig(BaseModel):
    """Perception noise of the simulator. Probabilities are per entity (or event) and cycle."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)

    miss_person: float = Field(0.03, ge=0, le=1, description="a present person is not detected in the final frame")
    miss_object: float = Field(0.06, ge=0, le=1, description="a visible object is not detected (depth segmentation)")
    box_jitter_px: float = Field(4.0, ge=0, description="std-dev of box corner and point noise, pixels")
    depth_noise: float = Field(0.01, ge=0, description="std-dev of the range error, as a fraction of the range")
    depth_missing: float = Field(0.03, ge=0, le=1, description="a candidate has no valid depth (point_3d None)")
    late_onset: float = Field(0.15, ge=0, le=1, description="an event (or an entrance) is perceived one cycle late")
    miss_event: float = Field(0.05, ge=0, le=1, description="an active event is not perceived in a cycle")
    target_confusion: float = Field(
        0.10, ge=0, le=1, description="a pointing/looking target is taken for the angularly nearest other candidate"
    )
    speaker_confusion: float = Field(0.05, ge=0, le=1, description="speech is attributed to another present person")
    asr_wer: float = Field(
        0.12, ge=0, le=1, description="ASR word error rate (60% substitutions, 25% deletions, 15% insertions)"
    )
    spurious_person: float = Field(0.03, ge=0, le=1, description="a false person detection appears for one cycle")
    spurious_object: float = Field(0.05, ge=0, le=1, description="a false object detection appears for one cycle")
    spurious_look: float = Field(0.03, ge=0, le=1, description="a person is reported looking at a random candidate")
    track_switch: float = Field(0.02, ge=0, le=1, description="the tracker gives a person a new track id")
    person_confidence: tuple[float, float] = (0.70, 0.99)
    object_confidence: tuple[float, float] = (0.55, 0.95)
    spurious_confidence: tuple[float, float] = (0.25, 0.65)
    names_known: bool = Field(
        True, description="person candidates carry their names (face recognition of enrolled people)"
    )
    label_style: Literal["scenario", "perception"] = Field(
        "scenario", description="scenario labels and names, or perception's colour/size and clothing-colour labels"
    )
    colour_confusion: float = Field(
        0.05, ge=0, le=1, description="perception style: a colour is named as a neighbouring one (per entity and cycle)"
    )
    size_noise: float = Field(0.15, ge=0, description="perception style: relative error of an object's measured size")
    transcript_late: float = Field(0.0, ge=0, le=1, description="words arrive one cycle after their speaking event")
    speaker_unknown: float = Field(
        0.0, ge=0, le=1, description="words arrive without a speaking event (transcript only)"
    )

    @classmethod
    def preset(cls, name: str) -> NoiseConfig:
        """``none`` (perfect perception), ``default``, ``heavy`` (every rate doubled) or ``perception``
        (the default noise with perception-style labels and speech timing)."""
        return NOISE_PRESETS[name]()


def _no_noise() -> NoiseConfig:
    rates = {n: 0.0 for n, f in NoiseConfig.model_fields.items() if f.annotation is float}
    return NoiseConfig(**rates, person_confidence=(0.95, 0.95), object_confidence=(0.9, 0.9))


def _heavy_noise() -> NoiseConfig:
    base = NoiseConfig()
    rates = {n: min(1.0, 2 * getattr(base, n)) for n, f in NoiseConfig.model_fields.items() if f.annotation is float}
    rates["box_jitter_px"] = 2 * base.box_jitter_px
    return NoiseConfig(**rates)


def _perception_noise() -> NoiseConfig:
    """The default noise with perception-style labels and speech timing."""
    return NoiseConfig(label_style="perception", names_known=False, transcript_late=0.25, speaker_unknown=0.10)


NOISE_PRESETS = {"none": _no_noise, "default": NoiseConfig, "heavy": _heavy_noise, "perception": _perception_noise}
