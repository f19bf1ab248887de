"""Control tables of the supported servo families and their value encodings.

A register is (address, size in bytes, encoding). Feetech STS stores signed values as
sign-magnitude (the sign in one bit, bit 15 for positions and velocities); Dynamixel X-series
stores them as two's complement. Both families are little-endian.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

from common.errors import ProtocolError

Encoding = Literal["unsigned", "sign_magnitude", "twos_complement"]


@dataclass(frozen=True)
class Register:
    """One control-table entry; ``sign_bit`` is used by sign-magnitude registers only."""

    address: int
    size: int
    encoding: Encoding = "unsigned"
    sign_bit: int = 15
    writable: bool = True

    def encode(self, value: int) -> bytes:
        """The register bytes (little-endian) for ``value``; raises ProtocolError if it does not fit."""
        raw = _to_raw(int(value), self)
        if not 0 <= raw < 1 << (8 * self.size):
            raise ProtocolError(f"value {value} does not fit a {self.size}-byte {self.encoding} register")
        return raw.to_bytes(self.size, "little")

    def decode(self, data: bytes) -> int:
        """The value held in the register bytes (little-endian)."""
        if len(data) != self.size:
            raise ProtocolError(f"register of {self.size} bytes got {len(data)} bytes")
        return _from_raw(int.from_bytes(data, "little"), self)


def encode_sign_magnitude(value: int, sign_bit: int) -> int:
    """Feetech encoding: magnitude in the low bits, bit ``sign_bit`` set for negatives."""
    magnitude = abs(value)
    if magnitude >= 1 << sign_bit:
        raise ProtocolError(f"|{value}| does not fit below sign bit {sign_bit}")
    return (1 << sign_bit) | magnitude if value < 0 else magnitude


def decode_sign_magnitude(raw: int, sign_bit: int) -> int:
    magnitude = raw & ((1 << sign_bit) - 1)
    return -magnitude if raw & (1 << sign_bit) else magnitude


def _to_raw(value: int, reg: Register) -> int:
    if reg.encoding == "sign_magnitude":
        return encode_sign_magnitude(value, reg.sign_bit)
    if reg.encoding == "twos_complement":
        bits = 8 * reg.size
        if not -(1 << (bits - 1)) <= value < 1 << (bits - 1):
            raise ProtocolError(f"value {value} does not fit a signed {reg.size}-byte register")
        return value & ((1 << bits) - 1)
    return value


def _from_raw(raw: int, reg: Register) -> int:
    if reg.encoding == "sign_magnitude":
        return decode_sign_magnitude(raw, reg.sign_bit)
    if reg.encoding == "twos_complement":
        bits = 8 * reg.size
        return raw - (1 << bits) if raw & (1 << (bits - 1)) else raw
    return raw


@dataclass(frozen=True)
class ControlTable:
    """Named registers of one servo model plus the unit conversions the actuator needs.

    ``velocity_unit_steps_s``: steps/s per unit of the velocity-limit register;
    ``accel_unit_steps_s2``: steps/s² per unit of the acceleration register (0 = maximum on STS).
    """

    model: str
    registers: dict[str, Register]
    memory_size: int
    velocity_limit: str
    accel_limit: str
    velocity_unit_steps_s: float
    accel_unit_steps_s2: float
    model_numbers: dict[str, int] = field(default_factory=dict)
    zero_means_max: bool = True

    def __getitem__(self, name: str) -> Register:
        try:
            return self.registers[name]
        except KeyError:
            raise ProtocolError(f"{self.model} has no register {name!r}; known: {sorted(self.registers)}") from None

    def readonly_spans(self) -> list[tuple[int, int]]:
        """(start, end) address spans that a write may not touch."""
        return [(r.address, r.address + r.size) for r in self.registers.values() if not r.writable]


def _ro(address: int, size: int, encoding: Encoding = "unsigned", sign_bit: int = 15) -> Register:
    return Register(address, size, encoding, sign_bit, writable=False)


# Feetech STS3215 (SCS protocol, STS series memory map), as in the vendor SDK and LeRobot.
STS3215 = ControlTable(
    model="STS3215",
    registers={
        "Firmware_Major_Version": _ro(0, 1),
        "Firmware_Minor_Version": _ro(1, 1),
        "Model_Number": _ro(3, 2),
        "ID": Register(5, 1),
        "Baud_Rate": Register(6, 1),
        "Return_Delay_Time": Register(7, 1),
        "Response_Status_Level": Register(8, 1),
        "Min_Position_Limit": Register(9, 2),
        "Max_Position_Limit": Register(11, 2),
        "Max_Temperature_Limit": Register(13, 1),
        "Max_Voltage_Limit": Register(14, 1),
        "Min_Voltage_Limit": Register(15, 1),
        "Max_Torque_Limit": Register(16, 2),
        "P_Coefficient": Register(21, 1),
        "D_Coefficient": Register(22, 1),
        "I_Coefficient": Register(23, 1),
        "Homing_Offset": Register(31, 2, "sign_magnitude", 11),
        "Operating_Mode": Register(33, 1),
        "Torque_Enable": Register(40, 1),
        "Acceleration": Register(41, 1),
        "Goal_Position": Register(42, 2, "sign_magnitude", 15),
        "Goal_Time": Register(44, 2),
        "Goal_Velocity": Register(46, 2, "sign_magnitude", 15),
        "Torque_Limit": Register(48, 2),
        "Lock": Register(55, 1),
        "Present_Position": _ro(56, 2, "sign_magnitude", 15),
        "Present_Velocity": _ro(58, 2, "sign_magnitude", 15),
        "Present_Load": _ro(60, 2, "sign_magnitude", 10),
        "Present_Voltage": _ro(62, 1),
        "Present_Temperature": _ro(63, 1),
        "Status": _ro(65, 1),
        "Moving": _ro(66, 1),
        "Present_Current": _ro(69, 2, "sign_magnitude", 15),
    },
    memory_size=86,
    velocity_limit="Goal_Velocity",
    accel_limit="Acceleration",
    velocity_unit_steps_s=1.0,
    accel_unit_steps_s2=100.0,
    model_numbers={"STS3215": 777},
)

# Dynamixel X-series (XL330-M288, XL430-W250) control table, Protocol 2.0.
XL_SERIES = ControlTable(
    model="XL",
    registers={
        "Model_Number": _ro(0, 2),
        "Model_Information": _ro(2, 4),
        "Firmware_Version": _ro(6, 1),
        "ID": Register(7, 1),
        "Baud_Rate": Register(8, 1),
        "Return_Delay_Time": Register(9, 1),
        "Drive_Mode": Register(10, 1),
        "Operating_Mode": Register(11, 1),
        "Secondary_ID": Register(12, 1),
        "Homing_Offset": Register(20, 4, "twos_complement"),
        "Moving_Threshold": Register(24, 4),
        "Temperature_Limit": Register(31, 1),
        "Max_Voltage_Limit": Register(32, 2),
        "Min_Voltage_Limit": Register(34, 2),
        "PWM_Limit": Register(36, 2),
        "Velocity_Limit": Register(44, 4),
        "Max_Position_Limit": Register(48, 4),
        "Min_Position_Limit": Register(52, 4),
        "Torque_Enable": Register(64, 1),
        "LED": Register(65, 1),
        "Status_Return_Level": Register(68, 1),
        "Registered_Instruction": _ro(69, 1),
        "Hardware_Error_Status": _ro(70, 1),
        "Bus_Watchdog": Register(98, 1, "twos_complement"),
        "Goal_PWM": Register(100, 2, "twos_complement"),
        "Goal_Velocity": Register(104, 4, "twos_complement"),
        "Profile_Acceleration": Register(108, 4),
        "Profile_Velocity": Register(112, 4),
        "Goal_Position": Register(116, 4, "twos_complement"),
        "Realtime_Tick": _ro(120, 2),
        "Moving": _ro(122, 1),
        "Moving_Status": _ro(123, 1),
        "Present_PWM": _ro(124, 2, "twos_complement"),
        "Present_Current": _ro(126, 2, "twos_complement"),
        "Present_Velocity": _ro(128, 4, "twos_complement"),
        "Present_Position": _ro(132, 4, "twos_complement"),
        "Present_Input_Voltage": _ro(144, 2),
        "Present_Temperature": _ro(146, 1),
    },
    memory_size=148,
    velocity_limit="Profile_Velocity",
    accel_limit="Profile_Acceleration",
    velocity_unit_steps_s=0.229 * 4096 / 60.0,  # 0.229 rev/min
    accel_unit_steps_s2=214.577 * 4096 / 3600.0,  # 214.577 rev/min²
    model_numbers={"XL430-W250": 1060, "XL330-M288": 1200, "XL330-M077": 1190},
)

TABLES: dict[str, ControlTable] = {"feetech": STS3215, "dynamixel": XL_SERIES}
