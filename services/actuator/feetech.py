"""Feetech STS servos (SCS protocol, STS3215 memory map) on pyserial.

Frame: ``FF FF ID LEN INSTR P… CHK`` with LEN = len(P) + 2 and
CHK = ~(ID + LEN + INSTR + ΣP) & 0xFF. A status reply carries the servo's ERROR byte where the
instruction was. Values are little-endian; positions and velocities are sign-magnitude with
the sign in bit 15. The STS has no bus watchdog: the host must hold when commands stop.
"""

from __future__ import annotations

from typing import ClassVar

from common.errors import ProtocolError
from services.actuator.servo_bus import PingResult, ServoBus, Status
from services.actuator.tables import STS3215, ControlTable

HEADER = b"\xff\xff"
# Status error byte of STS/SCS servos: every bit is a hardware alarm.
ALARM_BITS: dict[int, str] = {
    0x01: "input voltage",
    0x02: "angle sensor",
    0x04: "overheating",
    0x08: "overcurrent",
    0x10: "bit 4",
    0x20: "overload",
    0x40: "bit 6",
    0x80: "bit 7",
}


def checksum(body: bytes) -> int:
    """~(ID + LEN + INSTR/ERROR + ΣP) & 0xFF over the bytes after the header."""
    return ~sum(body) & 0xFF


def build_packet(servo_id: int, instruction: int, params: bytes = b"") -> bytes:
    """An instruction packet; raises ProtocolError if it cannot be framed."""
    if not 0 <= servo_id <= 0xFE:
        raise ProtocolError(f"servo id {servo_id} is outside 0..254")
    length = len(params) + 2
    if length > 0xFF:
        raise ProtocolError(f"{len(params)} parameter bytes do not fit one packet")
    body = bytes((servo_id, length, instruction)) + bytes(params)
    return HEADER + body + bytes((checksum(body),))


def parse_packet(packet: bytes) -> Status:
    """Decode one complete packet (instruction or status); verifies header, length, checksum.

    For a status packet ``error`` is the error byte; for an instruction packet it is the
    instruction byte.
    """
    if len(packet) < 6 or packet[:2] != HEADER:
        raise ProtocolError(f"not a Feetech packet: {packet.hex(' ')}")
    servo_id, length = packet[2], packet[3]
    if len(packet) != length + 4:
        raise ProtocolError(f"length byte says {length + 4} bytes, packet has {len(packet)}")
    body = packet[2:-1]
    if checksum(body) != packet[-1]:
        raise ProtocolError(f"bad checksum {packet[-1]:02X} (expected {checksum(body):02X}) in {packet.hex(' ')}")
    return Status(servo_id, packet[4], bytes(packet[5:-1]))


class FeetechBus(ServoBus):
    """STS3215-family servos; SYNC_READ needs STS firmware (SCS servos lack it)."""

    protocol: ClassVar[str] = "feetech"
    table: ClassVar[ControlTable] = STS3215
    ADDR_BYTES: ClassVar[int] = 1

    def _packet(self, servo_id: int, instruction: int, params: bytes) -> bytes:
        return build_packet(servo_id, instruction, params)

    def _read_status(self, what: str) -> Status:
        self._sync_to(HEADER, what)
        servo_id, length = self._read_exact(2, what)
        if length < 2:
            raise ProtocolError(f"{what}: servo {servo_id} sent length {length} < 2")
        rest = self._read_exact(length, f"{what} (servo {servo_id})")
        return parse_packet(HEADER + bytes((servo_id, length)) + rest)

    def _decode_error(self, error: int) -> tuple[list[str], str | None]:
        return [name for bit, name in ALARM_BITS.items() if error & bit], None

    def _ping_result(self, status: Status) -> PingResult:
        model = self.read_register(status.servo_id, "Model_Number")
        return PingResult(status.servo_id, model, None)
