"""Settings of the reasoner service: config section ``reasoner``, env ``RGS_REASONER_<FIELD>``, flags."""

from __future__ import annotations

import os
from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, SecretStr

from common.errors import ConfigError
from services.reasoner.presets import PRESETS
from services.reasoner.reflex import ReflexSettings
from services.reasoner.rules import RuleSettings


class Settings(BaseModel):
    """Config section ``reasoner`` (env ``RGS_REASONER_<FIELD>``, flags override)."""

    model_config = ConfigDict(extra="forbid")
    backend: Literal["auto", "rules", "vlm"] = Field(
        "auto", description="auto: the VLM when an endpoint is set; rules: the rule reasoner only; vlm: the VLM"
    )
    preset: str | None = Field(None, description=f"VLM endpoint preset: {', '.join(PRESETS)}")
    base_url: str | None = Field(
        None, description="OpenAI-compatible base URL, e.g. http://127.0.0.1:8000/v1 (unset: the preset's)"
    )
    model: str | None = Field(None, description="VLM model name (unset: the preset's)")
    api_key: SecretStr | None = Field(
        None,
        description="the API key itself (a secret, never logged; config file or environment only)",
        json_schema_extra={"cli": False},
    )
    api_key_env: str | None = Field(
        None,
        description="environment variable holding the API key (unset: the preset's)",
        json_schema_extra={"metavar": "VAR"},
    )
    response_format: Literal["auto", "json_schema", "json_object", "none"] | None = Field(
        None, description="structured output of the VLM (unset: the preset's, else auto: steps down on HTTP 400)"
    )
    budget_s: float = Field(1.0, gt=0, description="time for the VLM inside the cycle, from the cycle start, in s")
    max_target_m: float = Field(
        20.0, gt=0, description="candidates farther than this from the head are no gaze targets, in m"
    )
    temperature: float = Field(0.0, ge=0, description="VLM sampling temperature")
    max_tokens: int = Field(200, gt=0, description="longest VLM answer, in tokens")
    image_detail: Literal["low", "high", "auto"] = Field("low", description="detail the VLM sees the marked image at")
    previous_image: bool = Field(False, description="send the previous marked image as well")
    template: str = Field("gaze-v1", description="prompt template version (services/reasoner/templates/)")
    cycle_s: float = Field(1.5, gt=0, description="cycle length the prompt tells the VLM, in s")
    history_timeout_s: float = Field(0.15, gt=0, description="GET memory/history timeout, in s")
    max_depth_age: int = Field(3, ge=0, description="cycles a track's last 3-D point may stand in for missing depth")
    max_stamp_ahead_s: float = Field(
        2.0, gt=0, description="a scene stamped further ahead of this clock is refused, in s"
    )
    max_stamp_age_s: float = Field(30.0, gt=0, description="a scene stamped longer ago is refused, in s")
    max_cycle_jump: int = Field(100, ge=1, description="a scene numbered more cycles from the current one is refused")
    workers: int = Field(2, ge=1, description="concurrent VLM requests (a late one finishes in the background)")
    reflex: ReflexSettings = Field(
        default_factory=ReflexSettings,
        description="the reflex layer between cycles and following a moving person (config file or environment only: "
        "section reasoner.reflex; docs/reasoning.md)",
        json_schema_extra={"cli": False},
    )
    rules: RuleSettings = Field(
        default_factory=RuleSettings,
        description="rule reasoner constants (config file or environment only: section reasoner.rules)",
        json_schema_extra={"cli": False},
    )

    def resolved(self) -> Settings:
        """Settings with the preset's defaults filled in and the key read from its variable."""
        values = self.model_dump()
        values["api_key"] = self.api_key
        if self.preset:
            if self.preset not in PRESETS:
                raise ConfigError(f"reasoner.preset: unknown preset {self.preset!r}; known: {sorted(PRESETS)}")
            p = PRESETS[self.preset]
            values["base_url"] = self.base_url or p.base_url
            values["model"] = self.model or p.model
            values["api_key_env"] = self.api_key_env or p.api_key_env
            values["response_format"] = self.response_format or p.response_format
        if values["api_key"] is None and values["api_key_env"] and os.environ.get(values["api_key_env"]):
            values["api_key"] = SecretStr(os.environ[values["api_key_env"]])
        values["response_format"] = values["response_format"] or "auto"
        return Settings.model_validate(values)

    @property
    def uses_vlm(self) -> bool:
        return self.backend == "vlm" or (self.backend == "auto" and bool(self.base_url))
