"""Dynamixel Protocol 2.0 servos (X-series: XL330, XL430) on pyserial.

Frame: ``FF FF FD 00 ID LEN_L LEN_H INSTR P… CRC_L CRC_H`` with LEN = len(P after stuffing) + 3
and a CRC-16 (polynomial 0x8005, initial value 0, not reflected) over every byte from the
header to the last parameter. Byte stuffing: inside INSTR and P, each ``FF FF FD`` is followed
by an extra ``FD`` so the header never appears in a payload. A status reply has INSTR 0x55 then
an ERROR byte: bit 7 = hardware alert (details in Hardware_Error_Status), bits 0–6 = the
instruction's result code. Values are little-endian two's complement.
"""

from __future__ import annotations

from typing import ClassVar

from common.errors import ProtocolError
from services.actuator.servo_bus import PingResult, ServoBus, Status
from services.actuator.tables import XL_SERIES, ControlTable

HEADER = b"\xff\xff\xfd\x00"
STATUS = 0x55
ALERT_BIT = 0x80
RESULT_ERRORS: dict[int, str] = {
    0x01: "result fail",
    0x02: "instruction error",
    0x03: "CRC error",
    0x04: "data range error",
    0x05: "data length error",
    0x06: "data limit error",
    0x07: "access error",
}
HARDWARE_ERROR_BITS: dict[int, str] = {
    0x01: "input voltage",
    0x04: "overheating",
    0x08: "motor encoder",
    0x10: "electrical shock",
    0x20: "overload",
}


def _crc_table() -> list[int]:
    table = []
    for i in range(256):
        crc = i << 8
        for _ in range(8):
            crc = ((crc << 1) ^ 0x8005) if crc & 0x8000 else crc << 1
        table.append(crc & 0xFFFF)
    return table


_TABLE = _crc_table()


def crc16(data: bytes, crc: int = 0) -> int:
    """CRC-16 of Protocol 2.0 (poly 0x8005, init 0, MSB first)."""
    for byte in data:
        crc = ((crc << 8) & 0xFFFF) ^ _TABLE[((crc >> 8) ^ byte) & 0xFF]
    return crc


def stuff(body: bytes) -> bytes:
    """Insert ``FD`` after every ``FF FF FD`` in INSTR + parameters."""
    out = bytearray()
    for byte in body:
        out.append(byte)
        if byte == 0xFD and len(out) >= 3 and out[-3] == 0xFF and out[-2] == 0xFF:
            out.append(0xFD)
    return bytes(out)


def unstuff(body: bytes) -> bytes:
    """Remove the ``FD`` that follows each ``FF FF FD`` (inverse of ``stuff``)."""
    out = bytearray()
    i = 0
    while i < len(body):
        out.append(body[i])
        if body[i] == 0xFD and len(out) >= 3 and out[-3] == 0xFF and out[-2] == 0xFF:
            if i + 1 < len(body) and body[i + 1] == 0xFD:
                i += 1
        i += 1
    return bytes(out)


def build_packet(servo_id: int, instruction: int, params: bytes = b"") -> bytes:
    """An instruction (or, with INSTR 0x55, status) packet with stuffing and CRC."""
    if not 0 <= servo_id <= 0xFE:
        raise ProtocolError(f"servo id {servo_id} is outside 0..254")
    payload = stuff(bytes((instruction,)) + bytes(params))
    length = len(payload) + 2
    if length > 0xFFFF:
        raise ProtocolError("packet too long")
    head = HEADER + bytes((servo_id, length & 0xFF, length >> 8))
    crc = crc16(head + payload)
    return head + payload + bytes((crc & 0xFF, crc >> 8))


def build_status(servo_id: int, error: int, params: bytes = b"") -> bytes:
    """A status packet (what a servo sends back)."""
    return build_packet(servo_id, STATUS, bytes((error,)) + bytes(params))


def parse_packet(packet: bytes) -> tuple[int, int, bytes]:
    """(id, instruction, unstuffed parameters) of one complete packet; verifies length and CRC."""
    if len(packet) < 10 or packet[:4] != HEADER:
        raise ProtocolError(f"not a Protocol 2.0 packet: {packet.hex(' ')}")
    length = packet[5] | packet[6] << 8
    if len(packet) != length + 7:
        raise ProtocolError(f"length field says {length + 7} bytes, packet has {len(packet)}")
    crc = packet[-2] | packet[-1] << 8
    expected = crc16(packet[:-2])
    if crc != expected:
        raise ProtocolError(f"bad CRC {crc:04X} (expected {expected:04X}) in {packet.hex(' ')}")
    payload = unstuff(packet[7:-2])
    return packet[4], payload[0], bytes(payload[1:])


def parse_status(packet: bytes) -> Status:
    """A status packet: its id, error byte and parameters."""
    servo_id, instruction, params = parse_packet(packet)
    if instruction != STATUS or not params:
        raise ProtocolError(f"not a status packet (instruction {instruction:02X})")
    return Status(servo_id, params[0], params[1:])


class DynamixelBus(ServoBus):
    """Dynamixel X-series servos over Protocol 2.0."""

    protocol: ClassVar[str] = "dynamixel"
    table: ClassVar[ControlTable] = XL_SERIES
    ADDR_BYTES: ClassVar[int] = 2

    def _packet(self, servo_id: int, instruction: int, params: bytes) -> bytes:
        return build_packet(servo_id, instruction, params)

    def _read_status(self, what: str) -> Status:
        self._sync_to(HEADER, what)
        servo_id, len_l, len_h = self._read_exact(3, what)
        length = len_l | len_h << 8
        if length < 4:
            raise ProtocolError(f"{what}: servo {servo_id} sent length {length} < 4")
        rest = self._read_exact(length, f"{what} (servo {servo_id})")
        return parse_status(HEADER + bytes((servo_id, len_l, len_h)) + rest)

    def _decode_error(self, error: int) -> tuple[list[str], str | None]:
        alarms = ["hardware alert"] if error & ALERT_BIT else []
        code = error & 0x7F
        if not code:
            return alarms, None
        return alarms, RESULT_ERRORS.get(code, f"error code {code}")

    def _ping_result(self, status: Status) -> PingResult:
        if len(status.params) != 3:
            raise ProtocolError(f"ping reply from servo {status.servo_id} has {len(status.params)} bytes, not 3")
        return PingResult(status.servo_id, status.params[0] | status.params[1] << 8, status.params[2])

    def hardware_errors(self, servo_id: int) -> list[str]:
        """Names of the bits set in Hardware_Error_Status (after a hardware alert)."""
        bits = self.read_register(servo_id, "Hardware_Error_Status")
        return [name for bit, name in HARDWARE_ERROR_BITS.items() if bits & bit]
