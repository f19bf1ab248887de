"""One place to import optional heavy dependencies with an error that says what to install."""

from __future__ import annotations

import importlib
from types import ModuleType

from common.errors import MissingDependency


def require(module: str, install: str) -> ModuleType:
    """Import ``module`` or raise MissingDependency naming the install command ``install``."""
    try:
        return importlib.import_module(module)
    except ImportError as exc:
        raise MissingDependency(f"'{module}' is not installed: {install} ({exc})") from exc


def load_mediapipe() -> ModuleType:
    """Import mediapipe (the legacy ``mp.solutions`` API), or say how to install it."""
    return require("mediapipe", "pip install mediapipe==0.10.21 --no-deps")
