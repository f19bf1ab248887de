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
    max_cycle_jump: int = Field(
        50,
        ge=1,
        description="reject a cycle this far ahead of the newest held (beyond what the time between their stamps "
        "allows at min_cycle_s per cycle) or this far behind it (unless it starts a new epoch); at least k",
    )
    min_cycle_s: float = Field(0.05, gt=0, description="the shortest cycle perception can run (bounds a cycle jump)")
    max_stamp_ahead_s: float | None = Field(
        10.0, ge=0, description="reject a stamp this far ahead of this machine's clock; null: no check"
    )
    max_stamp_behind_s: float | None = Field(
        3600.0, ge=0, description="reject a stamp this far behind the newest stamp held; null: no check"
    )
