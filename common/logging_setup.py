"""Logging set-up shared by the CLI and every service."""

from __future__ import annotations

import logging
import os
import sys
from typing import TextIO

FORMAT = "%(asctime)s %(levelname).1s %(name)s: %(message)s"


class StderrHandler(logging.StreamHandler):  # type: ignore[type-arg]
    """Writes each record to ``sys.stderr`` as it is at that moment, so a stream swapped since
    set-up (a caller capturing output, then closing its capture) is never written to after."""

    @property
    def stream(self) -> TextIO:
        return sys.stderr

    @stream.setter
    def stream(self, _value: TextIO) -> None:
        pass  # always the current sys.stderr


def setup_logging(level: str | int | None = None) -> None:
    """Configure the root logger once; ``level`` falls back to $RGS_LOG_LEVEL, then INFO."""
    chosen = level or os.environ.get("RGS_LOG_LEVEL", "INFO")
    if isinstance(chosen, str):
        chosen = chosen.upper()
    logging.basicConfig(level=chosen, format=FORMAT, handlers=[StderrHandler()], force=True)
