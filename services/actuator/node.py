"""The actuator service: ``rgs run actuator --backend feetech|dynamixel|sim --port P``.

Subscribes ``gaze/shift`` and the e-stop key, runs the control loop, publishes ``joint/state``
at ``state_rate_hz`` from the loop's sync reads. On SIGINT/SIGTERM the head goes to rest and
torque is released.
"""

from __future__ import annotations

import argparse
import logging
import time
from typing import Literal

from pydantic import BaseModel, ConfigDict, Field

from common.errors import RejectedInput
from common.messages import EmergencyStop, GazeShift, JointState

log = logging.getLogger(__name__)


class ActuatorSettings(BaseModel):
    """Config section ``actuator`` (env ``RGS_ACTUATOR_<FIELD>``, flags win)."""

    model_config = ConfigDict(extra="forbid")
    backend: Literal["feetech", "dynamixel", "sim"] = "sim"
    port: str | None = None  # default: the robot file's bus port
    baudrate: int | None = Field(None, gt=0)  # default: the robot file's baud rate
    robot_model: str = "head"  # robot model name or path (deploy/robots/<name>.yaml)
    rate_hz: float = Field(100.0, gt=0, le=1000)
    state_rate_hz: float = Field(50.0, gt=0)
    timeout_ms: float = Field(10.0, gt=0)
    retries: int = Field(1, ge=0)
    hold_after_s: float = Field(3.0, gt=0)
    rest_after_s: float = Field(10.0, gt=0)
    torque_on_start: bool = False
    realtime_priority: int = Field(0, ge=0, le=99)  # SCHED_FIFO priority of the control loop; 0 = off


class StateThrottle:
    """Passes on at most one state per ``1/rate_hz`` seconds (always the newest)."""

    def __init__(self, publish, rate_hz: float, clock=time.monotonic):
        self._publish = publish
        self._period = 1.0 / rate_hz
        self._clock = clock
        self._next = 0.0

    def __call__(self, state: JointState) -> None:
        now = self._clock()
        if now >= self._next:
            self._next = now + self._period
            self._publish(state)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    g = parser.add_argument_group("actuator")
    g.add_argument("--backend", choices=["feetech", "dynamixel", "sim"], help="servo bus, or sim (no serial; default)")
    g.add_argument("--port", help="serial device, pty path or pyserial URL (default: the robot file's)")
    g.add_argument("--baudrate", type=int, help="baud rate (default: the robot file's)")
    g.add_argument("--robot-model", dest="robot_model", help="robot model name or YAML path (default head)")
    g.add_argument("--rate-hz", dest="rate_hz", type=float, help="control rate (default 100)")
    g.add_argument("--state-rate-hz", dest="state_rate_hz", type=float, help="joint/state publish rate (default 50)")
    g.add_argument("--timeout-ms", dest="timeout_ms", type=float, help="servo reply timeout (default 10)")
    g.add_argument("--hold-after-s", dest="hold_after_s", type=float, help="watchdog: hold after S s without shifts")
    g.add_argument("--rest-after-s", dest="rest_after_s", type=float, help="watchdog: rest + torque off after S s")
    g.add_argument(
        "--realtime-priority",
        dest="realtime_priority",
        type=int,
        help="run the control loop at SCHED_FIFO priority N (needs CAP_SYS_NICE; default 0 = off)",
    )
    g.add_argument(
        "--torque-on-start",
        dest="torque_on_start",
        action="store_true",
        default=None,
        help="pin goals and enable torque at start (default: at the first shift)",
    )


def build_controller(settings: ActuatorSettings, on_state=None):
    """The controller for ``settings`` (not connected yet)."""
    from common.robot import load_robot
    from services.actuator.controller import Controller, ControlSettings
    from services.actuator.joints import make_backend

    robot = load_robot(settings.robot_model)
    backend = make_backend(
        settings.backend,
        robot,
        port=settings.port,
        baudrate=settings.baudrate,
        timeout_s=settings.timeout_ms / 1000.0,
        retries=settings.retries,
    )
    control = ControlSettings(
        rate_hz=settings.rate_hz,
        hold_after_s=settings.hold_after_s,
        rest_after_s=settings.rest_after_s,
        torque_on_start=settings.torque_on_start,
        realtime_priority=settings.realtime_priority,
    )
    return Controller(robot, backend, control, on_state=on_state)


def serve(settings: ActuatorSettings, node) -> None:
    """Wire a controller to an open Node and run it until the node is stopped."""
    state_pub = node.publisher("joint_state", JointState)
    controller = build_controller(settings, on_state=StateThrottle(state_pub.put, settings.state_rate_hz))

    def on_shift(shift: GazeShift, key: str) -> None:
        try:
            controller.submit(shift)
        except RejectedInput as exc:
            log.warning("dropped a gaze shift on %s: %s", key, exc)
            return
        log.info(
            "shift %d from %s: eye (%.1f°, %.1f°) head (%.1f°, %.1f°, %.1f°)",
            shift.cycle,
            key,
            *(v * 57.29578 for v in (*shift.eye_final.as_tuple(), *shift.head_final.as_tuple())),
        )

    node.subscribe("estop", EmergencyStop, lambda msg, key: controller.emergency_stop(msg))
    node.subscribe("shift", GazeShift, on_shift)
    if settings.backend == "sim":
        log.warning("actuator backend 'sim': no servos are driven")
    controller.start()
    log.info(
        "actuator running: backend %s, %.0f Hz control, state at %.0f Hz",
        settings.backend,
        settings.rate_hz,
        settings.state_rate_hz,
    )
    try:
        node.wait_until_stopped()
    finally:
        controller.stop(rest=True)
        log.info("actuator stopped: head at rest, torque released")


def main(args: argparse.Namespace) -> int:
    from common.bus import open_node
    from common.cli import bus_config, file_config
    from common.config import load_settings

    settings = load_settings(ActuatorSettings, "actuator", file_config(args), vars(args))
    with open_node(bus_config(args), "actuator") as node:
        serve(settings, node)
    return 0
