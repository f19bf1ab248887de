"""One simulated servo: its memory (the real control table) and its position dynamics.

Dynamics: with torque on, the present position moves toward the goal (clamped to the
position-limit registers) at most at the velocity-limit register (0 = the servo's maximum)
and the acceleration register (0 = maximum), braking so that it stops on the goal; with
torque off it stays where it is. Homing offsets are stored but not applied.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from services.actuator.tables import TABLES, ControlTable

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
