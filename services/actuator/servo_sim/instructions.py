"""Instruction handling of the simulated servos: ping, read, write, reg write/action, sync read/write.

Both families share the instruction codes; they differ in address width (STS 1 byte,
Dynamixel 2), status-return levels, error bytes (STS: alarm bits; Dynamixel: alert bit and a
result code) and write checks (Dynamixel refuses read-only bytes, a locked EEPROM and a goal
outside the position limits). A broadcast write or action gets no reply.
"""

from __future__ import annotations

from collections.abc import Callable

from services.actuator import dynamixel
from services.actuator.servo_bus import BROADCAST_ID
from services.actuator.servo_sim.framing import Framing
from services.actuator.servo_sim.servo import SimServo


class Instructions:
    """Answers one decoded packet with the (servo id, status packet) replies to send, in order.

    ``servos`` and ``vanished`` are the simulator's own (it holds its lock while a packet is handled).
    """

    def __init__(self, protocol: str, framing: Framing, servos: dict[int, SimServo], vanished: set[int]):
        self.protocol = protocol
        self.framing = framing
        self.servos = servos
        self.vanished = vanished

    def _present(self, servo_id: int) -> SimServo | None:
        return None if servo_id in self.vanished else self.servos.get(servo_id)

    def _targets(self, servo_id: int) -> list[SimServo]:
        if servo_id == BROADCAST_ID:
            return [s for i, s in self.servos.items() if i not in self.vanished]
        servo = self._present(servo_id)
        return [servo] if servo else []

    def handle(self, servo_id: int, instruction: int, params: bytes) -> list[tuple[int, bytes]]:
        handlers = FEETECH_HANDLERS if self.protocol == "feetech" else DYNAMIXEL_HANDLERS
        handler = handlers.get(instruction)
        if handler is None:
            return self._unknown(servo_id, instruction)
        return handler(self, servo_id, params)

    def _unknown(self, servo_id: int, instruction: int) -> list[tuple[int, bytes]]:
        if self.protocol == "feetech" or servo_id == BROADCAST_ID or not self._present(servo_id):
            return []
        code = 0x03 if instruction == -1 else 0x02  # CRC error / instruction error
        return [(servo_id, self.framing.status(servo_id, code, b""))]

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
        return [(servo.id, self.framing.status(servo.id, self._error_byte(servo, result), params))]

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


Handler = Callable[[Instructions, int, bytes], list[tuple[int, bytes]]]
_COMMON: dict[int, Handler] = {
    0x01: Instructions._ping,
    0x02: Instructions._read,
    0x03: Instructions._write_instr,
    0x04: Instructions._reg_write,
    0x05: Instructions._action,
    0x82: Instructions._sync_read,
    0x83: Instructions._sync_write,
}
FEETECH_HANDLERS: dict[int, Handler] = dict(_COMMON)
DYNAMIXEL_HANDLERS: dict[int, Handler] = dict(_COMMON)
