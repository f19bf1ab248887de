"""The rule reasoner's tunable constants: cue strengths, windows and thresholds (cycles are inference cycles)."""

from __future__ import annotations

from pydantic import BaseModel, ConfigDict, Field

DEFAULT_STRENGTHS: dict[str, float] = {
    "newcomer": 0.95,
    "reference": 0.90,
    "pointing": 0.85,
    "joint_attention": 0.85,
    "deictic": 0.80,
    "speaker_switch": 0.70,
    "waving": 0.75,
    "speaker": 0.50,
    "gaze_follow": 0.40,
}


class RuleSettings(BaseModel):
    """Tunable constants of the rule reasoner (cycles are inference cycles)."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)

    strengths: dict[str, float] = Field(default_factory=lambda: dict(DEFAULT_STRENGTHS))
    hold_cycles: int = Field(2, ge=0, description="cycles a cue keeps its grip after it was last seen")
    decay: float = Field(0.8, gt=0, le=1, description="strength factor per cycle since the cue was last seen")
    persistence_bonus: float = Field(0.05, ge=0, description="added to the current target's score")
    min_score: float = Field(0.30, ge=0, description="below this, idle behaviour decides")
    stare_limit: int = Field(4, ge=1, description="cycles on one target without a cue before a glance")
    newcomer_min_confidence: float = Field(0.6, ge=0, le=1)
    newcomer_full_confidence: float = Field(
        0.8, gt=0, le=1, description="a newcomer detected less confidently than this is a proportionally weaker cue"
    )
    reid_distance_m: float = Field(0.35, gt=0, description="a new track this close to a lost one is that person")
    reid_pixels: float = Field(45.0, gt=0, description="the same test in the image when depth is missing")
    reid_window: int = Field(3, ge=0, description="cycles a lost track can be re-identified")
    min_joint_lookers: int = Field(2, ge=1)
    look_window: int = Field(2, ge=1, description="cycles over which lookers are counted")
    look_persist: int = Field(2, ge=0, description="cycles a person's last gaze target stands without a new report")
    turn_gap: int = Field(2, ge=1, description="silent cycles after which a speaker 'starts' again")
    return_window: int = Field(
        1,
        ge=0,
        description="cycles after losing the turn in which the previous speaker must be heard twice to retake it",
    )
    speaker_memory: int = Field(8, ge=0, description="cycles a past speaker stays the most engaged person")
    hold_missing: int = Field(1, ge=0, description="cycles a missing chosen target is held at its last place")
    word_similarity: float = Field(0.8, gt=0, le=1)
    min_label_score: float = Field(0.6, gt=0, le=1, description="weighted share of a label's words that must be heard")
