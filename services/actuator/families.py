"""Registry of servo-bus families: protocol name → bus class."""

from __future__ import annotations

from common.errors import ConfigError
from services.actuator.dynamixel import DynamixelBus
from services.actuator.feetech import FeetechBus
from services.actuator.servo_bus import ServoBus

BUSES: dict[str, type[ServoBus]] = {"feetech": FeetechBus, "dynamixel": DynamixelBus}


def make_bus(
    protocol: str, port: str, baudrate: int = 1_000_000, timeout_s: float = 0.01, retries: int = 1
) -> ServoBus:
    """An unopened bus of ``protocol`` on ``port`` (a device path, pty path or pyserial URL)."""
    try:
        cls = BUSES[protocol]
    except KeyError:
        raise ConfigError(f"unknown servo protocol {protocol!r}; known: {sorted(BUSES)}") from None
    return cls(port, baudrate=baudrate, timeout_s=timeout_s, retries=retries)


def open_bus(
    protocol: str, port: str, baudrate: int = 1_000_000, timeout_s: float = 0.01, retries: int = 1
) -> ServoBus:
    """An opened bus (see ``make_bus``)."""
    return make_bus(protocol, port, baudrate, timeout_s, retries).open()
