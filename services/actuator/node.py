"""The actuator service: ``rgs run actuator --backend feetech|dynamixel|sim --port P``.

Subscribes ``gaze/shift`` and the e-stop key, runs the control loop, publishes ``joint/state``
at ``state_rate_hz`` from the loop's sync reads. On SIGINT/SIGTERM the head goes to rest and
torque is released.
"""

from __future__ import annotations

import argparse
import logging
import time

from common.errors import RejectedInput
from common.messages import EmergencyStop, GazeShift, JointState
from services.actuator.settings import Settings

log = logging.getLogger(__name__)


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


def estop_of(payload: bytes, key: str) -> EmergencyStop | None:
    """The EmergencyStop in ``payload``; an unreadable one that still names the kind and does not
    say engage=false becomes an engaging stop (fail safe); anything else is logged and None."""
    from common.codec import decode, unpack
    from common.errors import DecodeError
    from services.actuator.controller import bounded_text

    try:
        return decode(payload, EmergencyStop, key)
    except DecodeError as exc:
        problem = bounded_text(str(exc))
    try:
        data = unpack(payload)
    except DecodeError:
        data = {}
    if data.get("kind") != "EmergencyStop" or data.get("engage", True) is False:
        log.warning("dropped a bad message on %s: %s", key, problem)
        return None
    reason = bounded_text(str(data.get("reason") or ""), 120) or "unreadable emergency stop"
    log.warning("unreadable emergency stop on %s engages anyway: %s", key, problem)
    return EmergencyStop(engage=True, reason=reason, origin=bounded_text(str(data.get("origin") or ""), 100))


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from common.cli import add_settings_arguments

    add_settings_arguments(parser, Settings, title="actuator")


def build_controller(settings: Settings, on_state=None):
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
        max_shift_s=settings.max_shift_s,
        max_target_m=settings.max_target_m,
    )
    return Controller(robot, backend, control, on_state=on_state)


def serve(node, settings: Settings):
    """Wire a controller to an open Node and start it; returns the controller
    (``stop(rest=True)`` it when the node stops)."""
    from common.trust import InboundGate, InboundSettings

    state_pub = node.publisher("joint_state", JointState)
    # joint/state is owed at its rate whatever comes in: a silent actuator is a stalled one
    node.health.expect_output("joint_state", within_s=max(2.0, 5.0 / settings.state_rate_hz), inputs=())
    controller = build_controller(settings, on_state=StateThrottle(state_pub.put, settings.state_rate_hz))
    trust = InboundSettings(
        max_stamp_ahead_s=settings.max_stamp_ahead_s,
        max_stamp_age_s=settings.max_stamp_age_s,
        max_cycle_jump=settings.max_cycle_jump,
    )
    shifts, releases = InboundGate("gaze shift", trust), InboundGate("emergency-stop release", trust)
    controller.gates = {"shift": shifts, "estop_release": releases}

    def on_shift(shift: GazeShift, key: str) -> None:
        if shifts.check(shift.stamp_ns, shift.cycle) is not None:
            return  # logged (rate-limited) and counted by the gate
        try:
            controller.submit(shift)
        except RejectedInput as exc:
            log.warning("shift %d from %s refused: %s", shift.cycle, key, exc)
            return
        log.info(
            "shift %d from %s: eye (%.1f°, %.1f°) head (%.1f°, %.1f°, %.1f°)",
            shift.cycle,
            key,
            *(v * 57.29578 for v in (*shift.eye_final.as_tuple(), *shift.head_final.as_tuple())),
        )

    def on_estop(sample) -> None:
        """Engaging is obeyed whatever its stamp, and even when the message is unreadable (its
        kind says EmergencyStop and it does not say engage=false); a release must be believable."""
        try:
            message = estop_of(sample.payload.to_bytes(), str(sample.key_expr))
            if message is None or (not message.engage and releases.check(message.stamp_ns) is not None):
                return
            controller.emergency_stop(message)
        except Exception:  # a service never dies from a callback
            log.exception("emergency-stop handler failed")

    # the e-stop key is read here, not through node.subscribe: a stop must not be lost to a
    # validation or stamp check on the way
    node._entities.append(node.session.declare_subscriber(node.key("estop"), on_estop))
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
    return controller


def main(args: argparse.Namespace) -> int:
    from common.bus import open_node
    from common.cli import bus_config, settings_from_args

    settings = settings_from_args(Settings, "actuator", args)
    with open_node(bus_config(args), "actuator") as node:
        controller = serve(node, settings)
        try:
            node.wait_until_stopped()
        finally:
            controller.stop(rest=True)
            log.info("actuator stopped: head at rest, torque released")
    return 0
