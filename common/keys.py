"""Every Zenoh key expression of RGS is built here, under ``rgs/<robot>/``.

No other module writes a key literal. Several robots share one Zenoh network without
cross-talk because every key carries the robot's name.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

from common.errors import KeyError_

ROOT = "rgs"
DEFAULT_ROBOT = "head"
_NAME = re.compile(r"^[A-Za-z0-9_\-]+$")

# topic name -> path below rgs/<robot>/ (one table; the Keys properties read it)
TOPICS: dict[str, str] = {
    "color": "sensor/color",
    "depth": "sensor/depth",
    "audio": "sensor/audio",
    "info": "sensor/info",
    "scene": "perception/scene",
    "history": "memory/history",
    "target": "gaze/target",
    "shift": "gaze/shift",
    "joint_state": "joint/state",
    "estop": "actuator/estop",
    "tracks": "perception/tracks",
}


def check_name(name: str, what: str = "robot name") -> str:
    """Return ``name`` if it is one key chunk of letters, digits, '-' or '_'."""
    if not isinstance(name, str) or not _NAME.match(name):
        raise KeyError_(f"invalid {what} {name!r}: use letters, digits, '-' or '_'")
    return name


@dataclass(frozen=True)
class Keys:
    """Key expressions of one robot."""

    robot: str = DEFAULT_ROBOT

    def __post_init__(self) -> None:
        check_name(self.robot)

    @property
    def prefix(self) -> str:
        return f"{ROOT}/{self.robot}"

    def topic(self, name: str) -> str:
        """Key of a named topic (see TOPICS)."""
        try:
            return f"{self.prefix}/{TOPICS[name]}"
        except KeyError:
            raise KeyError_(f"unknown topic {name!r}; known: {sorted(TOPICS)}") from None

    color = property(lambda self: self.topic("color"))
    depth = property(lambda self: self.topic("depth"))
    audio = property(lambda self: self.topic("audio"))
    info = property(lambda self: self.topic("info"))
    scene = property(lambda self: self.topic("scene"))
    history = property(lambda self: self.topic("history"))
    target = property(lambda self: self.topic("target"))
    shift = property(lambda self: self.topic("shift"))
    joint_state = property(lambda self: self.topic("joint_state"))
    estop = property(lambda self: self.topic("estop"))
    tracks = property(lambda self: self.topic("tracks"))

    def health(self, service: str) -> str:
        """Liveliness token key of one service."""
        return f"{self.prefix}/health/{check_name(service, 'service name')}"

    @property
    def health_all(self) -> str:
        return f"{self.prefix}/health/*"

    def beat(self, service: str) -> str:
        """Heartbeat key of one service (a Heartbeat put every period, and a queryable for the latest)."""
        return f"{self.health(service)}/beat"

    @property
    def beat_all(self) -> str:
        return f"{self.prefix}/health/*/beat"

    def service_of_beat(self, beat_key: str) -> str:
        """Service name from a heartbeat key built by ``beat``."""
        return str(beat_key).rsplit("/", 2)[-2]

    @property
    def everything(self) -> str:
        return f"{self.prefix}/**"

    def service_of(self, health_key: str) -> str:
        """Service name from a liveliness key built by ``health``."""
        return str(health_key).rsplit("/", 1)[-1]
