"""A stateful servo simulator that answers on a pseudo-terminal like real servos.

``ServoSimulator(protocol, ids)`` opens a pty (raw mode), and a thread answers Feetech STS or
Dynamixel Protocol 2.0 packets arriving on it: a memory table per id (the real control
table), goal → present dynamics with velocity and acceleration limits, torque state, status
error bits, and fault injection (dropped reply, bad checksum, late reply, a servo that
vanishes). Open ``sim.path`` with ``serial.serial_for_url`` as you would a USB adapter.

Dynamics: with torque on, the present position moves toward the goal (clamped to the
position-limit registers) at most at the velocity-limit register (0 = the servo's maximum)
and the acceleration register (0 = maximum), braking so that it stops on the goal; with
torque off it stays where it is. Time comes from ``clock`` (seconds), read on each request,
so a test can drive it with a fake clock. Homing offsets are stored but not applied.
"""

from __future__ import annotations

import logging
import math
import os
import random
import select
import threading
import time
import tty
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path

from common.errors import ConfigError, ProtocolError
from services.actuator import dynamixel, feetech
from services.actuator.servo_bus import BROADCAST_ID
from services.actuator.tables import TABLES, ControlTable

log = logging.getLogger(__name__)
FAULTS = ("drop", "corrupt", "late", "vanish")
MAX_FRAME = 1024  # longest instruction packet the simulator accepts (bytes)
DEFAULT_MODELS = {"feetech": 777, "dynamixel": 1060}  # STS3215, XL430-W250
FIRMWARE = {"feetech": 3, "dynamixel": 46}


@dataclass
class ServoParams:
    """Physical limits of a simulated servo, in steps."""

    max_speed_steps_s: float = 10_000.0
    max_accel_steps_s2: float = 2_000_000.0
    min_ticks: int = 0
    max_ticks: int = 4095
    start_ticks: int = 2048


class SimServo:
    """One simulated servo: its memory table and its position dynamics."""

    def __init__(self, servo_id: int, protocol: str, model_number: int, params: ServoParams):
        self.id = servo_id
        self.protocol = protocol
        self.table: ControlTable = TABLES[protocol]
        self.params = params
        self.mem = bytearray(self.table.memory_size)
        self.position = float(params.start_ticks)
        self.velocity = 0.0
        self.alarm_bits = 0
        self.pending: tuple[int, bytes] | None = None  # REG_WRITE waiting for ACTION
        self._init_memory(model_number)

    def _init_memory(self, model_number: int) -> None:
        self.set("Model_Number", model_number)
        self.set("ID", self.id)
        self.set("Min_Position_Limit", self.params.min_ticks)
        self.set("Max_Position_Limit", self.params.max_ticks)
        self.set("Goal_Position", self.params.start_ticks)
        self.set("Present_Position", self.params.start_ticks)
        if self.protocol == "feetech":
            self.set("Firmware_Major_Version", FIRMWARE["feetech"])
            self.set("Response_Status_Level", 1)
            self.set("Max_Torque_Limit", 1000)
            self.set("Torque_Limit", 1000)
        else:
            self.set("Firmware_Version", FIRMWARE["dynamixel"])
            self.set("Status_Return_Level", 2)
            self.set("Operating_Mode", 3)
            self.set("Velocity_Limit", 445)
            self.set("Return_Delay_Time", 250)

    # ----------------------------------------------------------------- registers
    def get(self, name: str) -> int:
        reg = self.table[name]
        return reg.decode(bytes(self.mem[reg.address : reg.address + reg.size]))

    def set(self, name: str, value: int) -> None:
        reg = self.table[name]
        self.mem[reg.address : reg.address + reg.size] = reg.encode(value)

    @property
    def torque_on(self) -> bool:
        return self.get("Torque_Enable") in (1, 2) if self.protocol == "feetech" else self.get("Torque_Enable") == 1

    def read(self, address: int, size: int) -> bytes:
        data = bytes(self.mem[address : address + size])
        return data + bytes(size - len(data))

    def touches_readonly(self, address: int, size: int) -> bool:
        return any(address < end and start < address + size for start, end in self.table.readonly_spans())

    def write(self, address: int, data: bytes) -> None:
        """Store bytes; read-only and out-of-table bytes are ignored (as on STS firmware)."""
        spans = self.table.readonly_spans()
        for offset, byte in enumerate(data):
            a = address + offset
            if a < len(self.mem) and not any(start <= a < end for start, end in spans):
                self.mem[a] = byte
        if not self.torque_on:
            self.velocity = 0.0

    # ----------------------------------------------------------------- dynamics
    def _limit(self, name: str, unit: float, maximum: float) -> float:
        raw = self.get(name)
        return maximum if raw == 0 else min(maximum, abs(raw) * unit)

    def advance(self, dt: float) -> None:
        """Integrate the position over ``dt`` seconds (1 ms steps)."""
        if dt > 0 and self.torque_on:
            goal = min(max(self.get("Goal_Position"), self.get("Min_Position_Limit")), self.get("Max_Position_Limit"))
            vmax = self._limit(
                self.table.velocity_limit, self.table.velocity_unit_steps_s, self.params.max_speed_steps_s
            )
            amax = self._limit(self.table.accel_limit, self.table.accel_unit_steps_s2, self.params.max_accel_steps_s2)
            steps = min(2000, max(1, math.ceil(dt / 0.001)))
            for _ in range(steps):
                self._step(goal, vmax, amax, dt / steps)
        elif not self.torque_on:
            self.velocity = 0.0
        self._publish_present()

    def _step(self, goal: float, vmax: float, amax: float, h: float) -> None:
        err = goal - self.position
        if err == 0.0 and self.velocity == 0.0:
            return
        desired = math.copysign(min(vmax, math.sqrt(2.0 * amax * abs(err))), err)
        self.velocity += min(max(desired - self.velocity, -amax * h), amax * h)
        move = self.velocity * h
        if err != 0.0 and move / err >= 1.0:  # would pass the goal within this step: stop on it
            self.position, self.velocity = goal, 0.0
        else:
            self.position += move

    def _publish_present(self) -> None:
        ticks = int(round(self.position))
        self.set("Present_Position", ticks)
        moving = int(abs(self.velocity) > 1.0)
        self.set("Moving", moving)
        if self.protocol == "feetech":
            self.set("Present_Velocity", int(round(self.velocity)))
            self.set("Status", self.alarm_bits)
        else:
            self.set("Present_Velocity", int(round(self.velocity / self.table.velocity_unit_steps_s)))
            self.set("Hardware_Error_Status", self.alarm_bits)


@dataclass
class FaultPlan:
    """Which replies to spoil. Counted faults per id (``None`` count = until cleared) and rates."""

    counted: dict[int, dict[str, int | None]] = field(default_factory=dict)
    rates: dict[str, float] = field(default_factory=dict)
    late_s: float = 0.05
    rng: random.Random = field(default_factory=lambda: random.Random(0))

    def take(self, servo_id: int, kind: str) -> bool:
        """Whether the next reply of ``servo_id`` suffers ``kind`` (consumes one count)."""
        per_id = self.counted.get(servo_id, {})
        if kind in per_id:
            left = per_id[kind]
            if left is None:
                return True
            if left > 0:
                per_id[kind] = left - 1
                if per_id[kind] == 0:
                    del per_id[kind]
                return True
        rate = self.rates.get(kind, 0.0)
        return rate > 0 and self.rng.random() < rate


class _Protocol:
    """Framing of one family on the simulator side."""

    header: bytes
    min_frame: int  # shortest valid packet, bytes

    def frame_length(self, buf: bytearray) -> int | None:
        raise NotImplementedError

    def parse(self, frame: bytes) -> tuple[int, int, bytes] | None:
        raise NotImplementedError

    def status(self, servo_id: int, error: int, params: bytes) -> bytes:
        raise NotImplementedError


class _Feetech(_Protocol):
    header = feetech.HEADER
    min_frame = 6

    def frame_length(self, buf: bytearray) -> int | None:
        return buf[3] + 4 if len(buf) >= 4 else None

    def parse(self, frame: bytes) -> tuple[int, int, bytes] | None:
        try:
            packet = feetech.parse_packet(frame)
        except ProtocolError:
            log.debug("feetech sim: dropped a corrupt packet %s", frame.hex(" "))
            return None  # STS servos ignore a packet with a bad checksum
        return packet.servo_id, packet.error, packet.params

    def status(self, servo_id: int, error: int, params: bytes) -> bytes:
        return feetech.build_packet(servo_id, error, params)


class _Dynamixel(_Protocol):
    header = dynamixel.HEADER
    min_frame = 10

    def frame_length(self, buf: bytearray) -> int | None:
        return (buf[5] | buf[6] << 8) + 7 if len(buf) >= 7 else None

    def parse(self, frame: bytes) -> tuple[int, int, bytes] | None:
        try:
            return dynamixel.parse_packet(frame)
        except ProtocolError:
            log.debug("dynamixel sim: corrupt packet %s", frame.hex(" "))
            return (frame[4], -1, b"")  # instruction -1: answer with a CRC error

    def status(self, servo_id: int, error: int, params: bytes) -> bytes:
        return dynamixel.build_status(servo_id, error, params)


class ServoSimulator:
    """Simulated servos of one protocol on a pty, served by a background thread.

    Use as a context manager or call ``start()``/``stop()``. ``link`` (optional) is a symlink
    kept pointing at the current pty, like a udev ``/dev/serial/by-id`` name.
    """

    def __init__(
        self,
        protocol: str,
        ids: Iterable[int] = (1, 2, 3, 4, 5),
        clock: Callable[[], float] = time.monotonic,
        faults: FaultPlan | None = None,
        params: ServoParams | None = None,
        model_number: int | None = None,
        link: str | os.PathLike | None = None,
    ):
        if protocol not in TABLES:
            raise ConfigError(f"unknown servo protocol {protocol!r}; known: {sorted(TABLES)}")
        self.protocol = protocol
        self._proto: _Protocol = _Feetech() if protocol == "feetech" else _Dynamixel()
        model = model_number or DEFAULT_MODELS[protocol]
        self.servos: dict[int, SimServo] = {
            i: SimServo(i, protocol, model, params or ServoParams()) for i in sorted(set(ids))
        }
        self.vanished: set[int] = set()
        self.faults = faults or FaultPlan()
        self.clock = clock
        self.link = Path(link) if link else None
        self.requests = 0  # packets answered (or deliberately ignored) so far
        self._served = threading.Condition()
        self._last_t = clock()
        self._lock = threading.RLock()
        self._buf = bytearray()
        self._master = self._slave = -1
        self._wake_r = self._wake_w = -1
        self._thread: threading.Thread | None = None
        self._running = False
        self.path = ""

    # ----------------------------------------------------------------- lifetime
    def start(self) -> "ServoSimulator":
        self._master, self._slave = os.openpty()
        tty.setraw(self._slave)  # no echo, no CR/LF or control-character translation
        self.path = os.ttyname(self._slave)
        self._wake_r, self._wake_w = os.pipe()
        if self.link:
            tmp = self.link.with_name(self.link.name + ".tmp")
            tmp.unlink(missing_ok=True)
            os.symlink(self.path, tmp)
            os.replace(tmp, self.link)
        self._running = True
        self._thread = threading.Thread(target=self._serve, name=f"servo-sim-{self.protocol}", daemon=True)
        self._thread.start()
        log.info("%s servo simulator with ids %s on %s", self.protocol, sorted(self.servos), self.path)
        return self

    def stop(self) -> None:
        """Stop serving and close the pty (an open client then sees an I/O error)."""
        if not self._running:
            return
        self._running = False
        os.write(self._wake_w, b"x")
        if self._thread:
            self._thread.join(timeout=2.0)
        for fd in (self._master, self._slave, self._wake_r, self._wake_w):
            try:
                os.close(fd)
            except OSError:
                pass

    def __enter__(self) -> "ServoSimulator":
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    @property
    def port(self) -> str:
        """What a client should open: the link if there is one, else the pty path."""
        return str(self.link) if self.link else self.path

    # ----------------------------------------------------------------- faults and inspection
    def inject(self, kind: str, ids: int | Iterable[int] | None = None, count: int | None = 1) -> None:
        """Spoil the next ``count`` replies (None: all, until cleared) of ``ids`` (None: every id)."""
        if kind not in FAULTS:
            raise ConfigError(f"unknown fault {kind!r}; known: {FAULTS}")
        targets = self._ids(ids)
        with self._lock:
            if kind == "vanish":
                self.vanished.update(targets)
                return
            for servo_id in targets:
                self.faults.counted.setdefault(servo_id, {})[kind] = count

    def restore(self, ids: int | Iterable[int] | None = None) -> None:
        """Bring vanished servos back and clear their counted faults."""
        with self._lock:
            for servo_id in self._ids(ids):
                self.vanished.discard(servo_id)
                self.faults.counted.pop(servo_id, None)

    def set_alarm(self, servo_id: int, bits: int) -> None:
        """Raise hardware alarm bits (STS status byte; Dynamixel Hardware_Error_Status)."""
        with self._lock:
            self.servos[servo_id].alarm_bits = bits

    def _ids(self, ids: int | Iterable[int] | None) -> list[int]:
        if ids is None:
            return list(self.servos)
        return [ids] if isinstance(ids, int) else list(ids)

    def snapshot(self, servo_id: int) -> dict[str, float | bool]:
        """Present position (ticks), goal, torque of one servo, advanced to ``clock()``."""
        with self._lock:
            self._advance()
            s = self.servos[servo_id]
            return {
                "position": s.position,
                "goal": s.get("Goal_Position"),
                "torque": s.torque_on,
                "velocity": s.velocity,
            }

    def _advance(self) -> None:
        now = self.clock()
        dt, self._last_t = now - self._last_t, now
        for servo in self.servos.values():
            servo.advance(dt)

    # ----------------------------------------------------------------- serving
    def _serve(self) -> None:
        while self._running:
            try:
                ready, _, _ = select.select([self._master, self._wake_r], [], [])
                if self._wake_r in ready or not self._running:
                    return
                chunk = os.read(self._master, 4096)
            except OSError:
                return
            self._buf += chunk
            try:
                self._drain()
            except Exception:  # the simulator must keep answering
                log.exception("servo simulator failed on %s", bytes(self._buf).hex(" "))
                self._buf.clear()

    def _drain(self) -> None:
        while True:
            frame = self._next_frame()
            if frame is None:
                return
            parsed = self._proto.parse(frame)
            if parsed is None:
                continue
            with self._lock:
                self._advance()
                replies = self._handle(*parsed)
            self._emit(replies)
            with self._served:
                self.requests += 1
                self._served.notify_all()

    def wait_requests(self, count: int, timeout_s: float = 2.0) -> bool:
        """Block until ``count`` packets have been handled in total (their replies sent)."""
        with self._served:
            return self._served.wait_for(lambda: self.requests >= count, timeout_s)

    def _next_frame(self) -> bytes | None:
        """The next complete frame in the receive buffer; noise and absurd lengths are skipped."""
        header = self._proto.header
        while True:
            start = self._buf.find(header)
            if start < 0:
                del self._buf[: max(0, len(self._buf) - len(header) + 1)]
                return None
            del self._buf[:start]
            length = self._proto.frame_length(self._buf)
            if length is None:
                return None
            if not self._proto.min_frame <= length <= MAX_FRAME:
                del self._buf[:1]  # not a real header: resynchronise on the next one
                continue
            if len(self._buf) < length:
                return None
            frame = bytes(self._buf[:length])
            del self._buf[:length]
            return frame

    def _emit(self, replies: list[tuple[int, bytes]]) -> None:
        out = bytearray()
        for servo_id, packet in replies:
            if self.faults.take(servo_id, "drop"):
                continue
            if self.faults.take(servo_id, "corrupt"):
                packet = packet[:-1] + bytes((packet[-1] ^ 0x5A,))
            if self.faults.take(servo_id, "late"):
                self._write(bytes(out))
                out.clear()
                time.sleep(self.faults.late_s)
            out += packet
        self._write(bytes(out))

    def _write(self, data: bytes) -> None:
        while data:
            try:
                n = os.write(self._master, data)
            except OSError:
                return
            data = data[n:]

    # ----------------------------------------------------------------- instructions
    def _present(self, servo_id: int) -> SimServo | None:
        return None if servo_id in self.vanished else self.servos.get(servo_id)

    def _targets(self, servo_id: int) -> list[SimServo]:
        if servo_id == BROADCAST_ID:
            return [s for i, s in self.servos.items() if i not in self.vanished]
        servo = self._present(servo_id)
        return [servo] if servo else []

    def _handle(self, servo_id: int, instruction: int, params: bytes) -> list[tuple[int, bytes]]:
        handlers = FEETECH_HANDLERS if self.protocol == "feetech" else DYNAMIXEL_HANDLERS
        handler = handlers.get(instruction)
        if handler is None:
            return self._unknown(servo_id, instruction)
        return handler(self, servo_id, params)

    def _unknown(self, servo_id: int, instruction: int) -> list[tuple[int, bytes]]:
        if self.protocol == "feetech" or servo_id == BROADCAST_ID or not self._present(servo_id):
            return []
        code = 0x03 if instruction == -1 else 0x02  # CRC error / instruction error
        return [(servo_id, self._proto.status(servo_id, code, b""))]

    def _error_byte(self, servo: SimServo, result: int = 0) -> int:
        if self.protocol == "feetech":
            return servo.alarm_bits & 0xFF
        return (dynamixel.ALERT_BIT if servo.alarm_bits else 0) | result

    def _reply(self, servo: SimServo, params: bytes = b"", result: int = 0, level: int = 2) -> list[tuple[int, bytes]]:
        """A status reply unless the servo's status-return level suppresses it.

        ``level``: 0 = ping, 1 = read, 2 = other instructions (Dynamixel numbering).
        """
        if self.protocol == "feetech":
            quiet = level == 2 and servo.get("Response_Status_Level") == 0
        else:
            quiet = level > 0 and servo.get("Status_Return_Level") < level
        if quiet:
            return []
        return [(servo.id, self._proto.status(servo.id, self._error_byte(servo, result), params))]

    def _addr_len(self, params: bytes) -> tuple[int, int, bytes]:
        n = 1 if self.protocol == "feetech" else 2
        if len(params) < 2 * n:
            return -1, 0, b""
        return int.from_bytes(params[:n], "little"), int.from_bytes(params[n : 2 * n], "little"), params[2 * n :]

    def _ping(self, servo_id: int, params: bytes) -> list[tuple[int, bytes]]:
        out: list[tuple[int, bytes]] = []
        for servo in self._targets(servo_id):
            body = b"" if self.protocol == "feetech" else servo.read(0, 2) + bytes((servo.get("Firmware_Version"),))
            out += self._reply(servo, body, level=0)
        return out

    def _read(self, servo_id: int, params: bytes) -> list[tuple[int, bytes]]:
        servo = self._present(servo_id)
        address, size, _ = self._addr_len(params)
        if servo is None or address < 0:
            return []
        return self._reply(servo, servo.read(address, size), level=1)

    def _write_instr(self, servo_id: int, params: bytes) -> list[tuple[int, bytes]]:
        n = 1 if self.protocol == "feetech" else 2
        if len(params) < n:
            return []
        address, data = int.from_bytes(params[:n], "little"), params[n:]
        out: list[tuple[int, bytes]] = []
        for servo in self._targets(servo_id):
            result = self._store(servo, address, data)
            if servo_id != BROADCAST_ID:
                out += self._reply(servo, result=result)
        return out

    def _store(self, servo: SimServo, address: int, data: bytes) -> int:
        """Apply a write; the Dynamixel result code (0 = ok) of the attempt."""
        if self.protocol == "dynamixel":
            code = self._dynamixel_check(servo, address, data)
            if code:
                return code
        servo.write(address, data)
        return 0

    def _dynamixel_check(self, servo: SimServo, address: int, data: bytes) -> int:
        if servo.touches_readonly(address, len(data)) or address + len(data) > len(servo.mem):
            return 0x07  # access error
        if address < 64 and servo.torque_on:
            return 0x07  # EEPROM is locked while torque is on
        goal = servo.table["Goal_Position"]
        if address == goal.address and len(data) == goal.size:
            value = goal.decode(data)
            if not servo.get("Min_Position_Limit") <= value <= servo.get("Max_Position_Limit"):
                return 0x06  # data limit error
        return 0

    def _sync_write(self, servo_id: int, params: bytes) -> list[tuple[int, bytes]]:
        address, size, rest = self._addr_len(params)
        if address < 0 or size <= 0 or len(rest) % (size + 1):
            return []
        for i in range(0, len(rest), size + 1):
            servo = self._present(rest[i])
            if servo is not None:
                self._store(servo, address, rest[i + 1 : i + 1 + size])
        return []

    def _sync_read(self, servo_id: int, params: bytes) -> list[tuple[int, bytes]]:
        address, size, ids = self._addr_len(params)
        if address < 0:
            return []
        out: list[tuple[int, bytes]] = []
        for i in ids:
            servo = self._present(i)
            if servo is not None:
                out += self._reply(servo, servo.read(address, size), level=1)
        return out

    def _reg_write(self, servo_id: int, params: bytes) -> list[tuple[int, bytes]]:
        n = 1 if self.protocol == "feetech" else 2
        out: list[tuple[int, bytes]] = []
        for servo in self._targets(servo_id):
            servo.pending = (int.from_bytes(params[:n], "little"), params[n:])
            if servo_id != BROADCAST_ID:
                out += self._reply(servo)
        return out

    def _action(self, servo_id: int, params: bytes) -> list[tuple[int, bytes]]:
        out: list[tuple[int, bytes]] = []
        for servo in self._targets(servo_id):
            if servo.pending:
                self._store(servo, *servo.pending)
                servo.pending = None
            if servo_id != BROADCAST_ID:
                out += self._reply(servo)
        return out


Handler = Callable[[ServoSimulator, int, bytes], list[tuple[int, bytes]]]
_COMMON: dict[int, Handler] = {
    0x01: ServoSimulator._ping,
    0x02: ServoSimulator._read,
    0x03: ServoSimulator._write_instr,
    0x04: ServoSimulator._reg_write,
    0x05: ServoSimulator._action,
    0x82: ServoSimulator._sync_read,
    0x83: ServoSimulator._sync_write,
}
FEETECH_HANDLERS: dict[int, Handler] = dict(_COMMON)
DYNAMIXEL_HANDLERS: dict[int, Handler] = dict(_COMMON)
