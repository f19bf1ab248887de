"""Joint backends: the controller's view of the head in joint radians.

``ServoBackend`` drives a real (or simulated-on-a-pty) servo bus through the robot model's
calibration (ticks = zero_ticks + direction·ticks_per_rad·angle); ``KinematicBackend`` is the
in-process ``sim`` backend without serial, whose joints follow the commands exactly.
A servo that stops answering is marked absent after a few missed reads and probed with a
ping once per ``probe_s`` instead of slowing every tick by a timeout; when it answers again
it rejoins with its goal pinned to its present position.
"""

from __future__ import annotations

import logging
import threading
import time
from abc import ABC, abstractmethod
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field

from common.errors import ConfigError, DeviceError, DeviceTimeout, ProtocolError
from common.robot import JOINTS, RobotModel
from services.actuator.families import make_bus
from services.actuator.servo_bus import BusDisconnected, ServoBus

log = logging.getLogger(__name__)


@dataclass
class Reading:
    """One sync read: joints that answered (rad), the ones that did not, alarms, rejoins."""

    positions: dict[str, float] = field(default_factory=dict)
    missing: dict[str, str] = field(default_factory=dict)
    alarms: dict[str, list[str]] = field(default_factory=dict)
    rejoined: list[str] = field(default_factory=list)


class JointBackend(ABC):
    """What the controller drives. Every method may raise BusDisconnected."""

    name: str = ""

    @abstractmethod
    def connect(self) -> None: ...

    @abstractmethod
    def close(self) -> None: ...

    @abstractmethod
    def read(self) -> Reading:
        """Present joint positions (one sync read)."""

    @abstractmethod
    def write(self, positions: Mapping[str, float]) -> None:
        """Goal positions for all joints (one sync write)."""

    @abstractmethod
    def set_torque(self, on: bool) -> None: ...

    @abstractmethod
    def release(self) -> None:
        """Emergency: torque off on every servo at once."""

    def reconnect(self) -> None:
        self.close()
        self.connect()


class KinematicBackend(JointBackend):
    """The ``sim`` backend: joints take each commanded position at once (no serial)."""

    name = "sim"

    def __init__(self, robot: RobotModel, start: Mapping[str, float] | None = None):
        eye, head = robot.rest_pose()
        self.positions: dict[str, float] = dict(zip(JOINTS, (*eye, *head)))
        self.positions.update(start or {})
        self.torque = False
        self.writes = 0
        self._lock = threading.Lock()

    def connect(self) -> None:
        return None

    def close(self) -> None:
        return None

    def read(self) -> Reading:
        with self._lock:
            return Reading(positions=dict(self.positions))

    def write(self, positions: Mapping[str, float]) -> None:
        with self._lock:
            self.writes += 1
            if self.torque:
                self.positions.update({j: float(positions[j]) for j in JOINTS})

    def set_torque(self, on: bool) -> None:
        with self._lock:
            self.torque = on

    def release(self) -> None:
        self.set_torque(False)


class ServoBackend(JointBackend):
    """Joints on a servo bus, mapped by the robot model's servo specs."""

    def __init__(
        self,
        robot: RobotModel,
        bus: ServoBus,
        absent_after: int = 3,
        probe_s: float = 1.0,
        velocity_margin: float = 1.25,
        clock: Callable[[], float] = time.monotonic,
    ):
        self.robot = robot
        self.bus = bus
        self.name = bus.protocol
        self.specs = {j: robot.joints[j].servo for j in JOINTS}
        self.joint_of = {spec.id: j for j, spec in self.specs.items()}
        self.absent_after = absent_after
        self.probe_s = probe_s
        self.velocity_margin = velocity_margin
        self.clock = clock
        self.torque_wanted = False
        self._misses: dict[int, int] = {i: 0 for i in self.joint_of}
        self._absent: dict[int, float] = {}  # id -> next probe time
        self._lock = threading.RLock()

    @property
    def ids(self) -> list[int]:
        return sorted(self.joint_of)

    def connect(self) -> None:
        with self._lock:
            if not self.bus.is_open:
                self.bus.open()
            found = self.bus.scan(self.ids)
            for servo_id in self.ids:
                if servo_id not in found:
                    log.warning("servo %d (%s) does not answer a ping", servo_id, self.joint_of[servo_id])
                    self._absent[servo_id] = self.clock() + self.probe_s
            self._configure(sorted(found))

    def _configure(self, ids: list[int]) -> None:
        """Servo-side velocity cap (second layer) and maximum acceleration (the host profiles)."""
        table = self.bus.table
        caps: dict[int, int] = {}
        for servo_id in ids:
            joint = self.robot.joints[self.joint_of[servo_id]]
            steps_s = joint.max_velocity_deg_s * self.velocity_margin / 360.0 * joint.servo.ticks_per_rev
            caps[servo_id] = max(1, int(round(steps_s / table.velocity_unit_steps_s)))
        if caps:
            self.bus.sync_write_register(table.velocity_limit, caps)
            self.bus.sync_write_register(table.accel_limit, {i: 0 for i in caps})
        self._check_servo_limits(ids)

    def _check_servo_limits(self, ids: list[int]) -> None:
        for servo_id in ids:
            name = self.joint_of[servo_id]
            spec, joint = self.specs[name], self.robot.joints[name]
            try:
                lo = self.bus.read_register(servo_id, "Min_Position_Limit")
                hi = self.bus.read_register(servo_id, "Max_Position_Limit")
            except (DeviceTimeout, ProtocolError, DeviceError) as exc:
                log.warning("cannot read the position limits of servo %d: %s", servo_id, exc)
                continue
            ends = sorted((spec.to_ticks(joint.limits_rad[0]), spec.to_ticks(joint.limits_rad[1])))
            if lo != hi and not (lo <= ends[0] and ends[1] <= hi):
                log.warning("%s: software limits %s ticks exceed the servo's limits [%d, %d]", name, ends, lo, hi)

    def close(self) -> None:
        with self._lock:
            self.bus.close()

    def reconnect(self) -> None:
        with self._lock:
            self.bus.reopen()
            self._misses = {i: 0 for i in self.joint_of}
            self._absent.clear()
            self.connect()

    def read(self) -> Reading:
        with self._lock:
            reading = Reading()
            self._probe_absent(reading)
            present = [i for i in self.ids if i not in self._absent]
            values, failed = self.bus.sync_read_register("Present_Position", present)
            for servo_id, ticks in values.items():
                self._misses[servo_id] = 0
                reading.positions[self.joint_of[servo_id]] = self.specs[self.joint_of[servo_id]].to_rad(ticks)
            for servo_id, reason in failed.items():
                self._miss(servo_id, reason, reading)
            for servo_id in self._absent:
                reading.missing.setdefault(self.joint_of[servo_id], f"servo {servo_id} absent (probing)")
            for servo_id, alarms in self.bus.alarms.items():
                if alarms and servo_id in self.joint_of:
                    reading.alarms[self.joint_of[servo_id]] = list(alarms)
            return reading

    def _miss(self, servo_id: int, reason: str, reading: Reading) -> None:
        self._misses[servo_id] += 1
        reading.missing[self.joint_of[servo_id]] = reason
        if self._misses[servo_id] >= self.absent_after and servo_id not in self._absent:
            log.warning("servo %d (%s) marked absent: %s", servo_id, self.joint_of[servo_id], reason)
            self._absent[servo_id] = self.clock() + self.probe_s

    def _probe_absent(self, reading: Reading) -> None:
        now = self.clock()
        for servo_id, due in list(self._absent.items()):
            if now < due:
                continue
            try:
                self.bus.ping(servo_id)
                self._rejoin(servo_id)
                reading.rejoined.append(self.joint_of[servo_id])
            except (DeviceTimeout, ProtocolError, DeviceError):
                self._absent[servo_id] = now + self.probe_s

    def _rejoin(self, servo_id: int) -> None:
        """A servo is back: pin its goal to where it is, restore its caps and torque."""
        present = self.bus.read_register(servo_id, "Present_Position")
        self.bus.write_register(servo_id, "Goal_Position", present)
        self._configure([servo_id])
        self.bus.write_register(servo_id, "Torque_Enable", int(self.torque_wanted))
        del self._absent[servo_id]
        self._misses[servo_id] = 0
        log.info("servo %d (%s) answers again", servo_id, self.joint_of[servo_id])

    def write(self, positions: Mapping[str, float]) -> None:
        with self._lock:
            goals = {
                spec.id: spec.to_ticks(positions[j]) for j, spec in self.specs.items() if spec.id not in self._absent
            }
            self.bus.sync_write_register("Goal_Position", goals)

    def pin_goals(self, positions: Mapping[str, float]) -> None:
        """Write the goals (e.g. the present pose) and keep them; used before torque on."""
        self.write(positions)

    def set_torque(self, on: bool) -> None:
        with self._lock:
            self.torque_wanted = on
            self.bus.torque([i for i in self.ids if i not in self._absent], on)

    def release(self) -> None:
        with self._lock:
            self.torque_wanted = False
            self.bus.release_all()


BackendFactory = Callable[..., JointBackend]


def _servo_backend(protocol: str) -> BackendFactory:
    def build(
        robot: RobotModel,
        port: str | None = None,
        baudrate: int | None = None,
        timeout_s: float = 0.01,
        retries: int = 1,
        **_: object,
    ) -> JointBackend:
        bus = make_bus(protocol, port or robot.bus.port, baudrate or robot.bus.baudrate, timeout_s, retries)
        return ServoBackend(robot, bus)

    return build


def _kinematic(robot: RobotModel, **_: object) -> JointBackend:
    return KinematicBackend(robot)


BACKENDS: dict[str, BackendFactory] = {
    "feetech": _servo_backend("feetech"),
    "dynamixel": _servo_backend("dynamixel"),
    "sim": _kinematic,
}


def make_backend(name: str, robot: RobotModel, **options: object) -> JointBackend:
    """A backend by name: feetech, dynamixel (serial) or sim (in-process, no serial)."""
    try:
        factory = BACKENDS[name]
    except KeyError:
        raise ConfigError(f"unknown actuator backend {name!r}; known: {sorted(BACKENDS)}") from None
    return factory(robot, **options)


__all__ = ["BACKENDS", "BusDisconnected", "JointBackend", "KinematicBackend", "Reading", "ServoBackend", "make_backend"]
