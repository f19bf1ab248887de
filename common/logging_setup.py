"""Logging set-up shared by the CLI and every service."""

from __future__ import annotations

import logging
import os

FORMAT = "%(asctime)s %(levelname).1s %(name)s: %(message)s"


def setup_logging(level: str | int | None = None) -> None:
    """Configure the root logger once; ``level`` falls back to $RGS_LOG_LEVEL, then INFO."""
    chosen = level or os.environ.get("RGS_LOG_LEVEL", "INFO")
    if isinstance(chosen, str):
        chosen = chosen.upper()
    logging.basicConfig(level=chosen, format=FORMAT, force=True)
