"""Typed errors. Every error RGS raises on purpose derives from RgsError."""

from __future__ import annotations

from typing import Any


class RgsError(Exception):
    """Base class of all RGS errors."""


class ConfigError(RgsError):
    """A configuration file, variable or flag is invalid; the message names the field."""


class DecodeError(RgsError):
    """A payload could not be decoded or validated as an RGS message."""

    def __init__(self, message: str, key: str | None = None):
        self.key = key
        super().__init__(f"{key}: {message}" if key else message)


class KeyError_(RgsError):
    """A key expression or robot name is invalid."""


class RobotModelError(ConfigError):
    """The robot model file is missing or invalid."""


class MissingDependency(RgsError):
    """An optional dependency is not installed; the message names what to install."""


class ProtocolError(RgsError):
    """A servo or network peer broke its protocol (bad header, checksum, length)."""


class DeviceTimeout(RgsError):
    """A device did not answer within its timeout."""


class DeviceError(RgsError):
    """A device reported an error status (error bits are in the message)."""


class ModelError(RgsError):
    """A model checkpoint or model file is missing, of the wrong version or shape."""


class RejectedInput(RgsError):
    """An inbound request is well-formed but cannot be served (NaN, unreachable target...)."""


def describe_validation(exc: Any, limit: int = 1) -> str:
    """ "field 'a.b': message" for the first ``limit`` errors of a pydantic ValidationError."""
    parts = []
    for err in exc.errors()[:limit]:
        loc = ".".join(str(p) for p in err["loc"]) or "(top level)"
        parts.append(f"field '{loc}': {err['msg']}")
    return "; ".join(parts)
