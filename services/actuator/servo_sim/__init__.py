"""A stateful servo simulator that answers on a pseudo-terminal like real servos.

``ServoSimulator(protocol, ids)`` opens a pty (raw mode), and a thread answers Feetech STS or
Dynamixel Protocol 2.0 packets arriving on it: a memory table per id (the real control
table), goal → present dynamics with velocity and acceleration limits, torque state, status
error bits, and fault injection (dropped reply, bad checksum, late reply, a servo that
vanishes). Open ``sim.path`` with ``serial.serial_for_url`` as you would a USB adapter.
Time comes from ``clock`` (seconds), read on each request, so a test can drive it with a
fake clock.

Modules: ``servo.py`` (one servo's memory and dynamics), ``faults.py`` (which replies to
spoil), ``framing.py`` (packet framing per family), ``instructions.py`` (the answers to each
instruction), ``pty_port.py`` (the pty) and ``simulator.py`` (the serving thread).
"""

from services.actuator.servo_sim.faults import FAULTS, FaultPlan
from services.actuator.servo_sim.framing import MAX_FRAME
from services.actuator.servo_sim.instructions import DYNAMIXEL_HANDLERS, FEETECH_HANDLERS
from services.actuator.servo_sim.servo import DEFAULT_MODELS, FIRMWARE, ServoParams, SimServo
from services.actuator.servo_sim.simulator import ServoSimulator

__all__ = [
    "DEFAULT_MODELS",
    "DYNAMIXEL_HANDLERS",
    "FAULTS",
    "FEETECH_HANDLERS",
    "FIRMWARE",
    "MAX_FRAME",
    "FaultPlan",
    "ServoParams",
    "ServoSimulator",
    "SimServo",
]
