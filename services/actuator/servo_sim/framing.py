"""Packet framing of each servo family on the simulator side: cut frames, parse them, build replies."""

from __future__ import annotations

import logging

from common.errors import ProtocolError
from services.actuator import dynamixel, feetech

log = logging.getLogger(__name__)
MAX_FRAME = 1024  # longest instruction packet the simulator accepts (bytes)


class Framing:
    """Framing of one family: ``parse`` gives (servo id, instruction, params), ``status`` a reply."""

    header: bytes
    min_frame: int  # shortest valid packet, bytes

    def frame_length(self, buf: bytearray) -> int | None:
        raise NotImplementedError

    def parse(self, frame: bytes) -> tuple[int, int, bytes] | None:
        raise NotImplementedError

    def status(self, servo_id: int, error: int, params: bytes) -> bytes:
        raise NotImplementedError

    def next_frame(self, buf: bytearray) -> bytes | None:
        """The next complete frame, taken out of ``buf``; noise and absurd lengths are skipped."""
        while True:
            start = buf.find(self.header)
            if start < 0:
                del buf[: max(0, len(buf) - len(self.header) + 1)]
                return None
            del buf[:start]
            length = self.frame_length(buf)
            if length is None:
                return None
            if not self.min_frame <= length <= MAX_FRAME:
                del buf[:1]  # not a real header: resynchronise on the next one
                continue
            if len(buf) < length:
                return None
            frame = bytes(buf[:length])
            del buf[:length]
            return frame


class FeetechFraming(Framing):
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


class DynamixelFraming(Framing):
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


def framing_for(protocol: str) -> Framing:
    return FeetechFraming() if protocol == "feetech" else DynamixelFraming()
