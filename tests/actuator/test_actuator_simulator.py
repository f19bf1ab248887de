"""The real bus code against the servo simulator on real ptys: round trips, dynamics, faults."""

from __future__ import annotations

import os
import select

import pytest

from common.errors import DeviceError, DeviceTimeout, ProtocolError
from services.actuator.families import open_bus
from services.actuator.servo_sim import ServoSimulator

IDS = [1, 2, 3, 4, 5]


def raw_exchange(path: str, request: bytes, expect: int) -> bytes:
    """Write raw bytes to the pty as any client would and read ``expect`` bytes back."""
    fd = os.open(path, os.O_RDWR | os.O_NOCTTY)
    try:
        os.write(fd, request)
        out = b""
        while len(out) < expect:
            ready, _, _ = select.select([fd], [], [], 2.0)
            if not ready:
                break
            out += os.read(fd, 256)
        return out
    finally:
        os.close(fd)


def test_feetech_sim_answers_the_documented_ping_exactly():
    with ServoSimulator("feetech", IDS) as sim:
        assert raw_exchange(sim.path, bytes.fromhex("FF FF 01 02 01 FB"), 6) == bytes.fromhex("FF FF 01 02 00 FC")


def test_dynamixel_sim_answers_the_documented_ping():
    with ServoSimulator("dynamixel", IDS, model_number=1030) as sim:
        sim.servos[1].set("Firmware_Version", 38)
        reply = raw_exchange(sim.path, bytes.fromhex("FF FF FD 00 01 03 00 01 19 4E"), 14)
    assert reply == bytes.fromhex("FF FF FD 00 01 07 00 55 00 06 04 26 65 5D")  # the e-manual's reply


def test_dynamixel_sim_answers_a_bad_crc_with_a_crc_error():
    with ServoSimulator("dynamixel", IDS) as sim:
        reply = raw_exchange(sim.path, bytes.fromhex("FF FF FD 00 01 03 00 01 19 4F"), 11)
    assert reply[7:9] == bytes([0x55, 0x03])


def test_line_noise_before_a_packet_is_skipped(sim, protocol):
    ping = {"feetech": "FF FF 01 02 01 FB", "dynamixel": "FF FF FD 00 01 03 00 01 19 4E"}[protocol]
    noise = {"feetech": "00 FF 13 FF FF 05 01 ", "dynamixel": "00 FF FF FD 00 01 01 00 "}[protocol]  # bad lengths
    reply = raw_exchange(sim.path, bytes.fromhex(noise + ping), 6)
    assert reply[:2] == b"\xff\xff" and reply[2:3] in (b"\x01", b"\xfd")


def test_ping_scan_read_write_round_trips(sim, protocol):
    with open_bus(protocol, sim.path) as bus:
        assert sorted(bus.scan(range(0, 8))) == IDS
        assert bus.ping(3).model_number == {"feetech": 777, "dynamixel": 1060}[protocol]
        bus.write_register(2, "Goal_Position", 1000)
        assert bus.read_register(2, "Goal_Position") == 1000
        values, failed = bus.sync_read_register("Present_Position", IDS)
        assert values == {i: 2048 for i in IDS} and failed == {}


def test_goal_to_present_dynamics_respect_the_speed_limit(protocol, clock):
    with ServoSimulator(protocol, IDS, clock=clock) as sim, open_bus(protocol, sim.path) as bus:
        table = bus.table
        cap_steps_s = 1000.0
        bus.write_register(1, table.velocity_limit, round(cap_steps_s / table.velocity_unit_steps_s))
        bus.write_register(1, "Torque_Enable", 1)
        bus.write_register(1, "Goal_Position", 2048 + 600)  # has a reply: applied before the clock moves
        clock.advance(0.3)  # 300 steps at most
        moved = bus.read_register(1, "Present_Position") - 2048
        assert 250 <= moved <= 310
        clock.advance(1.0)
        assert bus.read_register(1, "Present_Position") == 2648
        assert bus.read_register(2, "Present_Position") == 2048  # untouched servo stays


def test_torque_off_servo_does_not_move(protocol, clock):
    with ServoSimulator(protocol, IDS, clock=clock) as sim, open_bus(protocol, sim.path) as bus:
        bus.write_register(1, "Goal_Position", 3000)
        clock.advance(1.0)
        assert bus.read_register(1, "Present_Position") == 2048
        bus.torque(IDS, True)
        bus.ping(1)  # barrier: a sync write has no reply; the ping's reply comes after it was applied
        clock.advance(1.0)
        assert bus.read_register(1, "Present_Position") == 3000
        bus.release_all()  # broadcast torque off: no reply expected, every servo acts
        assert all(bus.read_register(i, "Torque_Enable") == 0 for i in IDS)


def test_sim_clamps_goals_to_its_position_limits(clock):
    with ServoSimulator("feetech", IDS, clock=clock) as sim, open_bus("feetech", sim.path) as bus:
        bus.write_register(1, "Max_Position_Limit", 2500)
        bus.write_register(1, "Torque_Enable", 1)
        bus.write_register(1, "Goal_Position", 4000)
        clock.advance(2.0)
        assert bus.read_register(1, "Present_Position") == 2500


def test_dynamixel_instruction_errors_raise_device_error():
    with ServoSimulator("dynamixel", IDS) as sim, open_bus("dynamixel", sim.path) as bus:
        with pytest.raises(DeviceError, match="access error"):
            bus.write_register(1, "Present_Position", 5)  # read-only
        bus.write_register(1, "Max_Position_Limit", 3000)
        with pytest.raises(DeviceError, match="data limit"):
            bus.write_register(1, "Goal_Position", 3500)
        bus.write_register(1, "Torque_Enable", 1)
        with pytest.raises(DeviceError, match="access error"):
            bus.write_register(1, "Max_Position_Limit", 3500)  # EEPROM locked under torque


def test_hardware_alarms_are_surfaced_without_failing_reads(sim, protocol):
    bits = {"feetech": 0x20, "dynamixel": 0x20}[protocol]
    sim.set_alarm(4, bits)
    with open_bus(protocol, sim.path) as bus:
        values, failed = bus.sync_read_register("Present_Position", IDS)
        assert failed == {} and len(values) == 5
        assert bus.alarms[4] == (["overload"] if protocol == "feetech" else ["hardware alert"])
        assert bus.alarms[3] == []
        if protocol == "dynamixel":
            assert bus.hardware_errors(4) == ["overload"]


# ------------------------------------------------------------------ fault injection


def test_dropped_reply_is_retried(sim, protocol):
    with open_bus(protocol, sim.path, timeout_s=0.01, retries=1) as bus:
        sim.inject("drop", 2, count=1)
        assert bus.read_register(2, "Present_Position") == 2048
        sim.inject("drop", 2, count=2)
        with pytest.raises(DeviceTimeout, match="servo 2"):
            bus.read_register(2, "Present_Position")


def test_bad_checksum_is_rejected_and_retried(sim, protocol):
    with open_bus(protocol, sim.path, retries=0) as bus:
        sim.inject("corrupt", 1, count=1)
        with pytest.raises(ProtocolError, match="checksum|CRC"):
            bus.ping(1)
        bus.retries = 1
        sim.inject("corrupt", 1, count=1)
        assert bus.ping(1).servo_id == 1


def test_corrupt_reply_inside_a_sync_read_is_read_again(sim, protocol):
    with open_bus(protocol, sim.path) as bus:
        sim.inject("corrupt", 3, count=1)
        values, failed = bus.sync_read_register("Present_Position", IDS)
        assert failed == {} and values == {i: 2048 for i in IDS}


def test_late_reply_times_out_then_the_bus_recovers(sim, protocol):
    sim.faults.late_s = 0.06
    with open_bus(protocol, sim.path, timeout_s=0.01, retries=1) as bus:
        before = sim.requests
        sim.inject("late", 1, count=1)
        with pytest.raises(DeviceTimeout):
            bus.ping(1)
        assert sim.wait_requests(before + 2)  # the late reply and the retry's reply are out
        assert bus.read_register(1, "Present_Position") == 2048  # stale bytes are not taken as this answer
        assert bus.ping(2).servo_id == 2


def test_slightly_late_reply_is_caught_by_the_retry(sim, protocol):
    sim.faults.late_s = 0.015
    with open_bus(protocol, sim.path, timeout_s=0.01, retries=2) as bus:
        sim.inject("late", 5, count=1)
        assert bus.read_register(5, "Present_Position") == 2048


def test_vanished_servo_fails_alone_and_comes_back(sim, protocol):
    with open_bus(protocol, sim.path, timeout_s=0.01) as bus:
        sim.inject("vanish", 3)
        with pytest.raises(DeviceTimeout, match="servo 3"):
            bus.ping(3)
        values, failed = bus.sync_read_register("Present_Position", IDS)
        assert sorted(values) == [1, 2, 4, 5] and list(failed) == [3]
        bus.sync_write_register("Goal_Position", {i: 2100 for i in IDS})  # ignored by the vanished one
        bus.ping(1)  # barrier: the sync write has been handled
        sim.restore(3)
        assert bus.read_register(3, "Goal_Position") == 2048
        assert bus.read_register(2, "Goal_Position") == 2100


def test_closed_port_raises_bus_disconnected(protocol):
    from services.actuator.servo_bus import BusDisconnected

    sim = ServoSimulator(protocol, IDS).start()
    bus = open_bus(protocol, sim.path)
    sim.stop()
    with pytest.raises(BusDisconnected):
        for _ in range(3):
            bus.ping(1)
    bus.close()
    with pytest.raises(BusDisconnected, match="cannot open"):
        open_bus(protocol, "/nonexistent/ttyRGS")
