"""The servo-bus interface shared by the Feetech and Dynamixel implementations.

A bus owns one half-duplex serial line opened with ``serial.serial_for_url`` (a device path,
a pty path or a pyserial URL such as ``loop://``). A family implements packet framing
(``_packet``, ``_read_status``), parameter layout and error-byte decoding; this base class
does transactions, retries, register access by name and the error policy:

* every reply's checksum/CRC is verified; a bad one is a ProtocolError (retried);
* no reply within ``timeout_s`` is a DeviceTimeout naming the servo (retried);
* an instruction error reported by a servo (Dynamixel low 7 bits) is a DeviceError;
* hardware alarm bits (overload, overheat, voltage...) do not fail a read: they are kept per
  servo in ``alarms`` so the controller can report them;
* a failing serial port (unplugged, closed) raises BusDisconnected; ``reopen()`` retries it.
"""

from __future__ import annotations

import logging
from abc import ABC, abstractmethod
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from typing import ClassVar

import serial

from common.errors import DeviceError, DeviceTimeout, ProtocolError
from services.actuator.tables import ControlTable

log = logging.getLogger(__name__)
BROADCAST_ID = 0xFE
try:  # a pty whose other end closed fails tcflush with termios.error, not OSError
    import termios

    PORT_ERRORS: tuple[type[BaseException], ...] = (serial.SerialException, OSError, termios.error)
except ImportError:  # not POSIX
    PORT_ERRORS = (serial.SerialException, OSError)


class BusDisconnected(DeviceError):
    """The serial port failed (unplugged, closed by the other end); reopen the bus."""


@dataclass(frozen=True)
class Status:
    """One decoded status (reply) packet."""

    servo_id: int
    error: int
    params: bytes


@dataclass(frozen=True)
class PingResult:
    servo_id: int
    model_number: int
    firmware: int | None = None


@dataclass
class SyncReadResult:
    """Per-servo register bytes; ``failed`` maps ids that gave no valid reply to the reason."""

    data: dict[int, bytes] = field(default_factory=dict)
    failed: dict[int, str] = field(default_factory=dict)


class ServoBus(ABC):
    """A servo bus of one protocol family (see the module docstring for the error policy)."""

    protocol: ClassVar[str]
    table: ClassVar[ControlTable]
    PING: ClassVar[int] = 0x01
    READ: ClassVar[int] = 0x02
    WRITE: ClassVar[int] = 0x03
    SYNC_READ: ClassVar[int] = 0x82
    SYNC_WRITE: ClassVar[int] = 0x83
    ADDR_BYTES: ClassVar[int] = 1  # width of address and length parameters

    def __init__(self, port: str, baudrate: int = 1_000_000, timeout_s: float = 0.01, retries: int = 1):
        self.port = port
        self.baudrate = baudrate
        self.timeout_s = timeout_s
        self.retries = retries
        self.alarms: dict[int, list[str]] = {}
        self._serial: serial.SerialBase | None = None

    # ----------------------------------------------------------------- family layer
    @abstractmethod
    def _packet(self, servo_id: int, instruction: int, params: bytes) -> bytes:
        """A complete instruction packet."""

    @abstractmethod
    def _read_status(self, what: str) -> Status:
        """Read one status packet from the line, verifying its checksum; ``what`` names the request in errors."""

    @abstractmethod
    def _decode_error(self, error: int) -> tuple[list[str], str | None]:
        """(hardware alarms, instruction error or None) of a status error byte."""

    @abstractmethod
    def _ping_result(self, status: Status) -> PingResult:
        """Model number and firmware from a ping reply (may read registers)."""

    # ----------------------------------------------------------------- port
    def open(self) -> ServoBus:
        try:
            self._serial = serial.serial_for_url(
                self.port, baudrate=self.baudrate, timeout=self.timeout_s, write_timeout=max(0.1, self.timeout_s)
            )
        except (serial.SerialException, OSError, ValueError) as exc:
            raise BusDisconnected(f"cannot open servo bus {self.port}: {exc}") from None
        log.debug("opened %s bus on %s", self.protocol, self.port)
        return self

    def close(self) -> None:
        if self._serial is not None:
            try:
                self._serial.close()
            except PORT_ERRORS:
                log.debug("closing %s failed", self.port, exc_info=True)
            self._serial = None

    def reopen(self) -> None:
        self.close()
        self.open()

    @property
    def is_open(self) -> bool:
        return self._serial is not None and self._serial.is_open

    def __enter__(self) -> ServoBus:
        return self if self.is_open else self.open()

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _port(self) -> serial.SerialBase:
        if self._serial is None:
            raise BusDisconnected(f"servo bus {self.port} is not open")
        return self._serial

    def _send(self, packet: bytes) -> None:
        port = self._port()
        try:
            port.reset_input_buffer()  # stale bytes (a late reply) must not be read as this answer
            port.write(packet)
        except PORT_ERRORS as exc:
            raise BusDisconnected(f"servo bus {self.port}: write failed: {exc}") from None

    def _read_exact(self, n: int, what: str) -> bytes:
        try:
            data = self._port().read(n)
        except PORT_ERRORS as exc:
            raise BusDisconnected(f"servo bus {self.port}: read failed: {exc}") from None
        if len(data) < n:
            raise DeviceTimeout(f"{what}: no reply within {self.timeout_s * 1000:.0f} ms ({len(data)}/{n} bytes)")
        return data

    def _sync_to(self, header: bytes, what: str, max_garbage: int = 256) -> None:
        """Consume bytes until ``header`` has been read (skipping line noise)."""
        window = self._read_exact(len(header), what)
        skipped = 0
        while window != header:
            skipped += 1
            if skipped > max_garbage:
                raise ProtocolError(f"{what}: no packet header in {max_garbage} bytes")
            window = window[1:] + self._read_exact(1, what)

    # ----------------------------------------------------------------- transactions
    def _check(self, status: Status, expected_id: int) -> Status:
        if status.servo_id != expected_id:
            raise ProtocolError(f"reply from servo {status.servo_id}, expected {expected_id}")
        alarms, instruction_error = self._decode_error(status.error)
        self.alarms[expected_id] = alarms
        if alarms:
            log.debug("servo %d alarms: %s", expected_id, alarms)
        if instruction_error:
            raise DeviceError(f"servo {expected_id} reported: {instruction_error}")
        return status

    def _transact(self, servo_id: int, instruction: int, params: bytes, what: str) -> Status:
        packet = self._packet(servo_id, instruction, params)
        last: Exception | None = None
        for attempt in range(self.retries + 1):
            self._send(packet)
            try:
                return self._check(self._read_status_for(servo_id, what), servo_id)
            except (DeviceTimeout, ProtocolError) as exc:
                last = exc
                log.debug("%s (attempt %d/%d): %s", what, attempt + 1, self.retries + 1, exc)
        raise last if last is not None else DeviceTimeout(what)

    def _read_status_for(self, servo_id: int, what: str) -> Status:
        """The next status packet from ``servo_id``, skipping valid packets from other ids."""
        for _ in range(8):
            status = self._read_status(what)
            if status.servo_id == servo_id:
                return status
            log.debug("%s: skipped a reply from servo %d", what, status.servo_id)
        raise ProtocolError(f"{what}: replies from the wrong servo")

    def ping(self, servo_id: int) -> PingResult:
        status = self._transact(servo_id, self.PING, b"", f"ping servo {servo_id}")
        return self._ping_result(status)

    def scan(self, ids: Iterable[int]) -> dict[int, PingResult]:
        """Ping each id; the ones that answered."""
        found: dict[int, PingResult] = {}
        for servo_id in ids:
            try:
                found[servo_id] = self.ping(servo_id)
            except (DeviceTimeout, ProtocolError, DeviceError):
                continue
        return found

    def read(self, servo_id: int, address: int, size: int) -> bytes:
        status = self._transact(servo_id, self.READ, self._addr_len(address, size), f"read servo {servo_id} @{address}")
        if len(status.params) != size:
            raise ProtocolError(f"servo {servo_id} returned {len(status.params)} bytes for a {size}-byte read")
        return status.params

    def write(self, servo_id: int, address: int, data: bytes) -> None:
        """Write and wait for the status reply (none for the broadcast id)."""
        params = address.to_bytes(self.ADDR_BYTES, "little") + bytes(data)
        if servo_id == BROADCAST_ID:
            self._send(self._packet(servo_id, self.WRITE, params))
            return
        self._transact(servo_id, self.WRITE, params, f"write servo {servo_id} @{address}")

    def sync_write(self, address: int, size: int, values: Mapping[int, bytes]) -> None:
        """One packet writing ``size`` bytes at ``address`` of each servo; no reply."""
        body = bytearray(self._addr_len(address, size))
        for servo_id, data in values.items():
            if len(data) != size:
                raise ProtocolError(f"sync write of {size} bytes got {len(data)} for servo {servo_id}")
            body.append(servo_id)
            body += data
        self._send(self._packet(BROADCAST_ID, self.SYNC_WRITE, bytes(body)))

    def sync_read(self, address: int, size: int, ids: Iterable[int]) -> SyncReadResult:
        """One packet asking each servo for ``size`` bytes at ``address``; replies in id order.

        A servo whose reply was corrupt is read again on its own (with retries); a servo
        that did not answer in time is reported in ``failed`` without waiting again.
        """
        ids = list(ids)
        result = SyncReadResult()
        if not ids:
            return result
        self._send(self._packet(BROADCAST_ID, self.SYNC_READ, self._addr_len(address, size) + bytes(ids)))
        corrupt = self._collect(ids, size, result)
        for servo_id in corrupt:
            try:
                result.data[servo_id] = self.read(servo_id, address, size)
                result.failed.pop(servo_id, None)
            except (DeviceTimeout, ProtocolError, DeviceError) as exc:
                result.failed[servo_id] = str(exc)
        return result

    def _collect(self, ids: list[int], size: int, result: SyncReadResult) -> list[int]:
        """Read sync-read replies until all ids answered or the line goes quiet; corrupt ids."""
        pending = set(ids)
        corrupt: list[int] = []
        while pending:
            try:
                status = self._read_status("sync read")
            except DeviceTimeout:
                break
            except ProtocolError as exc:
                log.debug("sync read: corrupt reply: %s", exc)
                victim = next(i for i in ids if i in pending)  # replies come in request order
                pending.discard(victim)
                corrupt.append(victim)
                result.failed[victim] = str(exc)
                continue
            if status.servo_id not in pending:
                continue
            pending.discard(status.servo_id)
            try:
                self._check(status, status.servo_id)
            except DeviceError as exc:
                result.failed[status.servo_id] = str(exc)
                continue
            if len(status.params) != size:
                result.failed[status.servo_id] = f"{len(status.params)} bytes instead of {size}"
                continue
            result.data[status.servo_id] = status.params
        for servo_id in pending:
            result.failed[servo_id] = f"no reply from servo {servo_id} within {self.timeout_s * 1000:.0f} ms"
        return corrupt

    def _addr_len(self, address: int, size: int) -> bytes:
        """Address and length parameters, little-endian, ADDR_BYTES wide each."""
        return address.to_bytes(self.ADDR_BYTES, "little") + size.to_bytes(self.ADDR_BYTES, "little")

    # ----------------------------------------------------------------- registers by name
    def read_register(self, servo_id: int, name: str) -> int:
        reg = self.table[name]
        return reg.decode(self.read(servo_id, reg.address, reg.size))

    def write_register(self, servo_id: int, name: str, value: int) -> None:
        reg = self.table[name]
        self.write(servo_id, reg.address, reg.encode(value))

    def sync_read_register(self, name: str, ids: Iterable[int]) -> tuple[dict[int, int], dict[int, str]]:
        """(values by id, failures by id) of one register."""
        reg = self.table[name]
        result = self.sync_read(reg.address, reg.size, ids)
        return {i: reg.decode(b) for i, b in result.data.items()}, result.failed

    def sync_write_register(self, name: str, values: Mapping[int, int]) -> None:
        reg = self.table[name]
        self.sync_write(reg.address, reg.size, {i: reg.encode(v) for i, v in values.items()})

    def torque(self, ids: Iterable[int], on: bool) -> None:
        """Enable or release torque on ``ids`` with one sync write."""
        self.sync_write_register("Torque_Enable", {i: int(on) for i in ids})

    def release_all(self) -> None:
        """Emergency release: broadcast Torque_Enable = 0 (every servo acts, none replies)."""
        self.write_register(BROADCAST_ID, "Torque_Enable", 0)
