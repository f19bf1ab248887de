"""Packet framing against the protocol documents: golden packets, checksums, CRC, stuffing."""

from __future__ import annotations

import pytest
import serial
from hypothesis import given
from hypothesis import strategies as st

from common.errors import ProtocolError
from services.actuator import dynamixel, feetech
from services.actuator.families import make_bus
from services.actuator.tables import STS3215, XL_SERIES, decode_sign_magnitude, encode_sign_magnitude

# ------------------------------------------------------------------ Feetech STS (SCS protocol)


def test_feetech_ping_packet_and_reply_are_the_documented_bytes():
    assert feetech.build_packet(1, 0x01) == bytes.fromhex("FF FF 01 02 01 FB")
    reply = feetech.parse_packet(bytes.fromhex("FF FF 01 02 00 FC"))
    assert (reply.servo_id, reply.error, reply.params) == (1, 0, b"")


def test_feetech_read_present_position_packet():
    # READ id 1, address 0x38 (Present_Position), 2 bytes: CHK = ~(1+4+2+0x38+2) = 0xBE
    assert feetech.build_packet(1, 0x02, bytes([0x38, 0x02])) == bytes.fromhex("FF FF 01 04 02 38 02 BE")


def test_feetech_sync_write_length_follows_the_rule():
    # LEN = (L + 1)·N + 4 for N servos of L data bytes each
    params = bytes([42, 2, 1, 0x00, 0x08, 2, 0x00, 0x08])
    packet = feetech.build_packet(0xFE, 0x83, params)
    assert packet[3] == (2 + 1) * 2 + 4
    assert packet[-1] == (~sum(packet[2:-1])) & 0xFF


def test_feetech_rejects_a_bad_checksum_and_a_bad_length():
    with pytest.raises(ProtocolError, match="checksum"):
        feetech.parse_packet(bytes.fromhex("FF FF 01 02 00 FD"))
    with pytest.raises(ProtocolError, match="length"):
        feetech.parse_packet(bytes.fromhex("FF FF 01 03 00 FC"))


def test_sts_sign_magnitude_uses_bit_15_for_positions_and_velocities():
    assert STS3215["Goal_Position"].encode(-100) == bytes([0x64, 0x80])
    assert STS3215["Present_Velocity"].decode(bytes([0x10, 0x80])) == -16
    assert STS3215["Goal_Position"].encode(2048) == bytes([0x00, 0x08])  # little-endian
    assert STS3215["Homing_Offset"].encode(-5) == bytes([0x05, 0x08])  # sign in bit 11
    with pytest.raises(ProtocolError):
        STS3215["Goal_Position"].encode(1 << 15)


@given(st.integers(-(1 << 15) + 1, (1 << 15) - 1))
def test_sign_magnitude_round_trip(value):
    assert decode_sign_magnitude(encode_sign_magnitude(value, 15), 15) == value


# ------------------------------------------------------------------ Dynamixel Protocol 2.0

# Examples of the Protocol 2.0 e-manual (ROBOTIS): instruction and status packets.
EMANUAL = [
    ((1, 0x01, ""), "FF FF FD 00 01 03 00 01 19 4E"),  # ping ID 1
    ((1, 0x02, "84 00 04 00"), "FF FF FD 00 01 07 00 02 84 00 04 00 1D 15"),  # read Present_Position
    ((1, 0x03, "74 00 00 02 00 00"), "FF FF FD 00 01 09 00 03 74 00 00 02 00 00 CA 89"),  # write goal 512
    ((0xFE, 0x82, "84 00 04 00 01 02"), "FF FF FD 00 FE 09 00 82 84 00 04 00 01 02 CE FA"),  # sync read
    (
        (0xFE, 0x83, "74 00 04 00 01 96 00 00 00 02 AA 00 00 00"),
        "FF FF FD 00 FE 11 00 83 74 00 04 00 01 96 00 00 00 02 AA 00 00 00 82 87",
    ),  # sync write goals 150, 170
]
EMANUAL_STATUS = [
    ((1, 0, "06 04 26"), "FF FF FD 00 01 07 00 55 00 06 04 26 65 5D"),  # ping reply, model 1030, fw 38
    ((1, 0, "A6 00 00 00"), "FF FF FD 00 01 08 00 55 00 A6 00 00 00 8C C0"),  # read reply, position 166
    ((1, 0, ""), "FF FF FD 00 01 04 00 55 00 A1 0C"),  # write reply
]


@pytest.mark.parametrize("args,expected", EMANUAL)
def test_dynamixel_instruction_packets_match_the_emanual(args, expected):
    servo_id, instruction, params = args
    assert dynamixel.build_packet(servo_id, instruction, bytes.fromhex(params)) == bytes.fromhex(expected)


@pytest.mark.parametrize("args,expected", EMANUAL_STATUS)
def test_dynamixel_status_packets_match_the_emanual(args, expected):
    servo_id, error, params = args
    assert dynamixel.build_status(servo_id, error, bytes.fromhex(params)) == bytes.fromhex(expected)
    status = dynamixel.parse_status(bytes.fromhex(expected))
    assert (status.servo_id, status.error, status.params) == (servo_id, error, bytes.fromhex(params))


def crc16_reference(data: bytes) -> int:
    """Bit-by-bit CRC-16 (poly 0x8005, init 0, no reflection), independent of the table."""
    crc = 0
    for byte in data:
        crc ^= byte << 8
        for _ in range(8):
            crc = ((crc << 1) ^ 0x8005) & 0xFFFF if crc & 0x8000 else (crc << 1) & 0xFFFF
    return crc


@given(st.binary(max_size=64))
def test_crc16_table_equals_the_bitwise_definition(data):
    assert dynamixel.crc16(data) == crc16_reference(data)


def test_byte_stuffing_inserts_fd_after_the_header_pattern():
    # write FF FF FD to address 0x0100: the parameters contain the header pattern
    packet = dynamixel.build_packet(1, 0x03, bytes.fromhex("00 01 FF FF FD"))
    assert packet[7:-2] == bytes.fromhex("03 00 01 FF FF FD FD")
    assert packet[5] | packet[6] << 8 == 7 + 2  # LEN counts the stuffed bytes + CRC
    assert dynamixel.parse_packet(packet) == (1, 0x03, bytes.fromhex("00 01 FF FF FD"))


@given(st.binary(max_size=40).map(lambda b: b.replace(b"\x00", b"\xff")))
def test_stuffing_round_trips_and_hides_the_header(params):
    body = b"\x03" + params + b"\xff\xff\xfd"
    stuffed = dynamixel.stuff(body)
    assert dynamixel.unstuff(stuffed) == body
    assert (
        dynamixel.parse_packet(dynamixel.build_packet(7, 0x03, params + b"\xff\xff\xfd"))[2] == params + b"\xff\xff\xfd"
    )


def test_dynamixel_rejects_a_corrupted_packet():
    good = bytearray(bytes.fromhex("FF FF FD 00 01 08 00 55 00 A6 00 00 00 8C C0"))
    good[9] ^= 0x01
    with pytest.raises(ProtocolError, match="CRC"):
        dynamixel.parse_status(bytes(good))


def test_dynamixel_values_are_twos_complement_little_endian():
    assert XL_SERIES["Goal_Position"].encode(-1) == bytes([0xFF, 0xFF, 0xFF, 0xFF])
    assert XL_SERIES["Present_Position"].decode(bytes([0xA6, 0, 0, 0])) == 166
    assert XL_SERIES["Homing_Offset"].decode(bytes([0x00, 0xFC, 0xFF, 0xFF])) == -1024


# ------------------------------------------------------------------ bytes on the wire (loop://)


@pytest.mark.parametrize(
    "protocol,expected",
    [
        ("feetech", "FF FF FE 0A 83 2A 02 01 00 08 02 64 80 {chk}"),
        ("dynamixel", "FF FF FD 00 FE 11 00 83 74 00 04 00 01 96 00 00 00 02 AA 00 00 00 82 87"),
    ],
)
def test_sync_write_puts_exactly_the_packet_on_the_line(protocol, expected):
    bus = make_bus(protocol, "loop://").open()
    try:
        if protocol == "feetech":
            bus.sync_write_register("Goal_Position", {1: 2048, 2: -100})
            body = bytes.fromhex("FE 0A 83 2A 02 01 00 08 02 64 80")
            expected = expected.format(chk=f"{(~sum(body)) & 0xFF:02X}")
        else:
            bus.sync_write_register("Goal_Position", {1: 150, 2: 170})
        port: serial.SerialBase = bus._serial  # loop:// echoes what was written
        assert port.read(64) == bytes.fromhex(expected)
    finally:
        bus.close()
