"""The motion service: gaze/target + joint/state → gaze/shift.

On each GazeTarget with a 3-D point, the condition c is built from the latest JointState
(the robot's rest pose, flagged ``rest_pose_assumed``, until one arrives); a code is drawn
from the prior and decoded; the result is held inside the joint limits, optionally eye-refined,
and published. A target without a point (a 'hold') produces no shift. Bad input is logged
and dropped; the service keeps running.

A reflex target (source ``reflex``) is a target like any other. A pursuit target (source
``pursuit``, with the followed point's velocity) within ``pursuit_tolerance_deg`` of the current
gaze becomes a smooth-pursuit shift (``GazeShift.pursuit``: the eyes follow the moving point, the
head turns ``pursuit_head_share`` of the way towards it); farther, a saccade catches up. While a
person is pursued, a cycle target on the same person near the gaze confirms the pursuit: the
pursuit goes on (its last shift, the point moved on, under the cycle's number), the cycle's older
point does not pull the gaze back.
"""

from __future__ import annotations

import argparse
import logging
import math
import threading
import time

from common.errors import RejectedInput
from common.messages import GazeShift, GazeTarget, JointState, now_ns
from services.motion.settings import Settings

log = logging.getLogger(__name__)


class MotionService:
    """The service's logic without Zenoh: state (last joint state) and one handler per topic."""

    def __init__(
        self,
        generator,
        rest_pose: tuple[tuple[float, float], tuple[float, float, float]],
        fixation_tolerance_deg: float = 0.0,
        pursuit_tolerance_deg: float = 0.0,
        pursuit_head_share: float = 0.8,
        pursuit_lead_s: float = 0.3,
        clock=time.monotonic,  # noqa: ANN001
    ):
        self.generator = generator
        self.pursuit_tolerance = math.radians(pursuit_tolerance_deg)
        self.pursuit_head_share, self.pursuit_lead_s = pursuit_head_share, pursuit_lead_s
        self.clock = clock
        self._pursuing: tuple[str, float, GazeShift] | None = None  # (track, when, shift) of the last pursuit
        self.pursuits = 0  # pursuit shifts published
        self._rest = rest_pose
        self._lock = threading.Lock()
        self._joint: JointState | None = None
        self._commanded: GazeShift | None = None  # the last shift published
        self.fixation_tolerance = math.radians(fixation_tolerance_deg)
        self.fixations = 0  # targets served as a fixation (no new head movement)
        self.gates: dict[str, object] = {}  # the service's inbound checks, by what they check

    def on_joint_state(self, msg: JointState, key: str = "") -> None:
        with self._lock:
            self._joint = msg

    def current_pose(self) -> tuple[tuple[float, float], tuple[float, float, float], bool]:
        """(eye, head, rest_pose_assumed) from the latest joint state."""
        with self._lock:
            joint = self._joint
        if joint is None:
            return self._rest[0], self._rest[1], True
        return joint.eye.as_tuple(), joint.head.as_tuple(), False

    def gaze_pose(self) -> tuple[tuple[float, ...], tuple[float, ...]]:
        """(eye, head) of the gaze the head holds or is on its way to: the last commanded final
        pose while the actuator follows the commands (or before any joint state); the measured
        pose when it does not (idle, rest, e-stop, fault) or nothing was commanded yet."""
        eye, head, _ = self.current_pose()
        with self._lock:
            joint, commanded = self._joint, self._commanded
        if commanded is None or (joint is not None and joint.mode not in FOLLOWING):
            return eye, head
        return commanded.eye_final.as_tuple(), commanded.head_final.as_tuple()

    def _fixation(self, msg: GazeTarget, eye, head, rest: bool) -> GazeShift | None:
        """The fixation shift for a target already looked at (or on its way to be), else None."""
        if self.fixation_tolerance <= 0 or msg.point_3d is None:
            return None
        gaze_eye, gaze_head = self.gaze_pose()
        shift = self.generator.fixate(
            eye,
            head,
            gaze_eye,
            gaze_head,
            msg.point_3d,
            self.fixation_tolerance,
            cycle=msg.cycle,
            rest_pose_assumed=rest,
        )
        if shift is None:
            return None
        with self._lock:
            self._commanded = shift
            self.fixations += 1
        log.info(
            "cycle %d: fixation: the head stays, the eyes correct by (%.2f, %.2f) deg%s",
            msg.cycle,
            *_deg(tuple(f - g for f, g in zip(shift.eye_final.as_tuple(), gaze_eye))),
            " (rest pose assumed)" if rest else "",
        )
        return shift

    def _pursuit(self, msg: GazeTarget, eye, head, rest: bool) -> GazeShift | None:
        """The smooth-pursuit shift for a pursuit target near the gaze, else None."""
        if msg.source != "pursuit" or msg.velocity_3d is None or self.pursuit_tolerance <= 0 or msg.point_3d is None:
            return None
        gaze_eye, gaze_head = self.gaze_pose()
        shift = self.generator.pursue(
            eye,
            head,
            gaze_eye,
            gaze_head,
            msg.point_3d,
            msg.velocity_3d,
            self.pursuit_tolerance,
            head_share=self.pursuit_head_share,
            lead_s=self.pursuit_lead_s,
            cycle=msg.cycle,
            rest_pose_assumed=rest,
        )
        if shift is None:
            return None
        with self._lock:
            self._commanded = shift
            self.pursuits += 1
            self._pursuing = (msg.track_id or "", self.clock(), shift)
        log.debug("cycle %d: pursuit of %s at %s m/s", msg.cycle, msg.track_id, msg.velocity_3d)
        return shift

    def _confirms_pursuit(self, msg: GazeTarget) -> GazeShift | None:
        """A cycle target on the person being pursued, near the gaze: the pursuit goes on (the last
        pursuit shift, its point moved on by its velocity, under the cycle's number); else None."""
        with self._lock:
            pursuing = self._pursuing
        if pursuing is None or msg.source == "pursuit" or not msg.track_id or msg.track_id != pursuing[0]:
            return None
        since = self.clock() - pursuing[1]
        if since > 0.5 or msg.point_3d is None:
            return None
        gaze_eye, gaze_head = self.gaze_pose()
        error = self.generator.gaze_error(gaze_eye, gaze_head, msg.point_3d)
        if error > max(self.fixation_tolerance, self.pursuit_tolerance):
            return None
        last = pursuing[2]
        velocity = last.target_velocity or (0.0, 0.0, 0.0)
        point = tuple(float(p + v * since) for p, v in zip(last.target_point, velocity))
        shift = last.model_copy(update={"cycle": msg.cycle, "target_point": point, "stamp_ns": now_ns()})
        with self._lock:
            self._commanded = shift
            self._pursuing = (pursuing[0], self.clock(), shift)
        return shift

    def on_target(self, msg: GazeTarget, key: str = "") -> GazeShift | None:
        """The shift for one target, or None (hold, or rejected with a logged reason); the shift
        names the target's source, so a listener tells a reflex's shift from a cycle decision's."""
        shift = self._plan(msg, key)
        if shift is not None:
            shift.source = msg.source
        return shift

    def _plan(self, msg: GazeTarget, key: str) -> GazeShift | None:
        if msg.point_3d is None:
            log.debug("cycle %d: target without a 3-D point (source %s): holding", msg.cycle, msg.source)
            return None
        eye, head, rest = self.current_pose()
        try:
            confirmed = self._confirms_pursuit(msg)
            if confirmed is not None:
                log.info("cycle %d: %s confirms the pursuit of %s", msg.cycle, msg.source, msg.track_id)
                return confirmed
            pursuit = self._pursuit(msg, eye, head, rest)
            if pursuit is not None:
                return pursuit
            if msg.source != "pursuit":
                with self._lock:
                    self._pursuing = None
            fixation = self._fixation(msg, eye, head, rest)
            if fixation is not None:
                return fixation
            shift = self.generator.shift(eye, head, msg.point_3d, cycle=msg.cycle, rest_pose_assumed=rest)
        except RejectedInput as exc:
            log.warning("cycle %d: rejected target from %s: %s", msg.cycle, key or "gaze/target", exc)
            return None
        with self._lock:
            self._commanded = shift
        log.info(
            "cycle %d: code %s (p=%.2f) d_eye=(%.1f, %.1f) d_head=(%.1f, %.1f, %.1f) deg%s%s",
            msg.cycle,
            shift.code,
            shift.code_probs[shift.code],
            *_deg(shift.d_eye.as_tuple()),
            *_deg(shift.d_head.as_tuple()),
            " clamped " + ",".join(shift.clamped) if shift.clamped else "",
            " (rest pose assumed)" if rest else "",
        )
        return shift


FOLLOWING = ("shift", "fixation", "hold")  # actuator modes in which it executes the commanded shifts


def _deg(values: tuple[float, ...]) -> list[float]:
    return [v * 57.29577951308232 for v in values]


def build_service(settings: Settings, robot_name: str = "head") -> MotionService:
    """Load the robot and the checkpoint's numpy export (no torch, unless the export is missing or
    stale); RobotModelError / ModelError name what is wrong."""
    from common.robot import load_robot
    from services.motion.shift import MotionGenerator, ShiftSettings

    robot = load_robot(settings.robot_model or robot_name)
    shift_settings = ShiftSettings(
        mode=settings.code_mode,
        temperature=settings.temperature,
        refine_eyes=settings.refine_eyes,
        seed=settings.seed,
        min_distance_m=settings.min_distance_m,
        max_distance_m=settings.max_distance_m,
    )
    return MotionService(
        MotionGenerator.from_directory(settings.checkpoint, robot, shift_settings),
        robot.rest_pose(),
        fixation_tolerance_deg=settings.fixation_tolerance_deg,
        pursuit_tolerance_deg=settings.pursuit_tolerance_deg,
        pursuit_head_share=settings.pursuit_head_share,
        pursuit_lead_s=settings.pursuit_lead_s,
    )


def serve(node, settings: Settings, *, service: MotionService | None = None):
    """Wire the service (``service``, or one built from ``settings`` for the node's robot) to a
    Node: subscribe target and joint state; returns the shift publisher."""
    from common.trust import InboundGate, InboundSettings

    if service is None:
        service = build_service(settings, node.keys.robot)
    publisher = node.publisher("shift", GazeShift)
    trust = InboundSettings(
        max_stamp_ahead_s=settings.max_stamp_ahead_s,
        max_stamp_age_s=settings.max_stamp_age_s,
        max_cycle_jump=settings.max_cycle_jump,
    )
    targets, states = InboundGate("gaze target", trust), InboundGate("joint state", trust)
    service.gates = {"target": targets, "joint_state": states}

    def on_target(msg: GazeTarget, key: str) -> None:
        if targets.check(msg.stamp_ns, msg.cycle) is not None:
            return  # logged (rate-limited) and counted by the gate
        shift = service.on_target(msg, key)
        if shift is not None:
            publisher.put(shift)

    def on_joint_state(msg: JointState, key: str) -> None:
        if states.check(msg.stamp_ns) is None:
            service.on_joint_state(msg, key)

    node.subscribe("joint_state", JointState, on_joint_state)
    node.subscribe("target", GazeTarget, on_target)
    return publisher


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from common.cli import add_settings_arguments

    add_settings_arguments(parser, Settings, title="motion")


def main(args: argparse.Namespace) -> int:
    from common.bus import open_node
    from common.cli import bus_config, settings_from_args

    settings = settings_from_args(Settings, "motion", args)
    bus = bus_config(args)
    service = build_service(settings, bus.robot)  # the model loads before the service joins the bus
    with open_node(bus, "motion") as node:
        serve(node, settings, service=service)
        log.info(
            "motion ready (mode %s, temperature %.2f, refine_eyes %s)",
            settings.code_mode,
            settings.temperature,
            settings.refine_eyes,
        )
        node.wait_until_stopped()
    return 0
