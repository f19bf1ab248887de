"""Settings of the memory service: config section ``memory``, env ``RGS_MEMORY_<FIELD>``, flags."""

from __future__ import annotations

from pydantic import BaseModel, ConfigDict, Field


class Settings(BaseModel):
    """Config section ``memory`` (env ``RGS_MEMORY_<FIELD>``)."""

    model_config = ConfigDict(extra="forbid")
    k: int = Field(10, ge=0, description="cycles of history kept (the paper: k = 10, 15 s)")
    log_path: str | None = Field(
        "out/memory/history.log",
        description="append-only log file; empty or null: no log",
        json_schema_extra={"metavar": "FILE"},
    )
    log_images: bool = Field(True, description="keep the marked images in the log")
    compact_every: int = Field(200, ge=1, description="rewrite the log after this many appends")
