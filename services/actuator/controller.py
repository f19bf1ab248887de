"""The actuator's control loop: gaze shifts in, servo goals out, joint state back.

``Controller.tick(now)`` is one control step (one sync read, one sync write); ``start()`` runs
it in a thread at ``rate_hz`` and ``stop()`` brings the head to rest and releases torque.
Zenoh threads call ``submit(shift)`` and ``emergency_stop(msg)``; both are thread-safe.

Modes (JointState.mode): idle (torque off, waiting) → shift (moving) → fixation (holding the
final pose) → hold (no command for ``hold_after_s``) → rest (moving to the rest pose, then
torque off); estop (torque released until cleared); fault (the serial link is down).
The clock is the controller's own monotonic clock (seconds); tests may pass a fake one.
"""

from __future__ import annotations

import logging
import math
import os
import threading
import time
from collections import Counter, deque
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from common.errors import DeviceError, RejectedInput
from common.messages import EmergencyStop, EyePose, GazeShift, HeadPose, JointState
from common.robot import JOINTS, RobotModel
from services.actuator.joints import JointBackend, Reading
from services.actuator.safety import Limiter, Watchdog
from services.actuator.servo_bus import BusDisconnected
from services.actuator.trajectory import ShiftPlan, TrajectorySettings, plan_pursuit, plan_shift

log = logging.getLogger(__name__)


class ControlSettings(BaseModel):
    """Control-loop settings (seconds, hertz)."""

    model_config = ConfigDict(extra="forbid")
    rate_hz: float = Field(100.0, gt=0, le=1000)
    hold_after_s: float = Field(3.0, gt=0)
    rest_after_s: float = Field(10.0, gt=0)
    reconnect_s: float = Field(0.5, gt=0)
    torque_on_start: bool = False
    realtime_priority: int = Field(0, ge=0, le=99)  # SCHED_FIFO priority of the loop thread; 0 = off
    max_shift_s: float = Field(10.0, gt=0)  # a shift asking for a longer head movement is refused
    max_target_m: float = Field(20.0, gt=0)  # a target point farther from the head is refused
    trajectory: TrajectorySettings = Field(default_factory=TrajectorySettings)


@dataclass
class _Motion:
    plan: ShiftPlan
    start: float
    final: np.ndarray
    purpose: str  # "shift" or "rest"


def set_realtime(priority: int) -> bool:
    """Put the calling thread under SCHED_FIFO at ``priority``; False (logged) if not allowed."""
    if priority <= 0:
        return False
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except (AttributeError, PermissionError, OSError) as exc:
        log.warning("cannot run the control loop at SCHED_FIFO %d (%s); running at normal priority", priority, exc)
        return False
    return True


MAX_ANGLE_RAD = math.pi  # a final pose beyond half a turn is not a pose clamping could make sense of
MAX_TEXT = 160  # characters of an inbound text (e-stop reason, origin) kept in the state and the log
MAX_FAULTS = 16  # fault lines in one JointState


def bounded_text(text: str, limit: int = MAX_TEXT) -> str:
    """``text`` on one line, printable, at most ``limit`` characters (a longer one says how long it was)."""
    head = text[: limit * 4]
    line = " ".join("".join(c if c.isprintable() else " " for c in head).split())
    if len(text) <= limit and len(line) <= limit:
        return line
    return line[: limit - 24].rstrip() + f"… ({len(text)} characters)"


def _pose(values: np.ndarray) -> tuple[EyePose, HeadPose]:
    return EyePose(yaw=float(values[0]), pitch=float(values[1])), HeadPose(
        yaw=float(values[2]), pitch=float(values[3]), roll=float(values[4])
    )


def _check_plan(plan: ShiftPlan) -> None:
    """RejectedInput when a plan has a non-finite duration or pose anywhere it will be sampled."""
    with np.errstate(all="ignore"):
        durations = (plan.eye_duration, plan.head_duration)
        if not all(math.isfinite(d) and d >= 0 for d in durations):
            raise RejectedInput(f"plan durations {durations} are not finite")
        times = np.linspace(0.0, plan.duration, 9)
        poses = np.array([plan.joints_at(float(t)) for t in times])
        if not (np.all(np.isfinite(poses)) and np.all(np.isfinite(plan.head.coeffs))):
            raise RejectedInput("the planned trajectory is not finite")


class Controller:
    """Executes gaze shifts on a JointBackend safely (see the module docstring)."""

    def __init__(
        self,
        robot: RobotModel,
        backend: JointBackend,
        settings: ControlSettings | None = None,
        clock: Callable[[], float] = time.monotonic,
        on_state: Callable[[JointState], None] | None = None,
    ):
        self.robot = robot
        self.backend = backend
        self.settings = settings or ControlSettings()
        self.clock = clock
        self.on_state = on_state
        self.limiter = Limiter.for_robot(robot)
        self.watchdog = Watchdog(self.settings.hold_after_s, self.settings.rest_after_s)
        self.mode = "idle"
        self.torque_on = False
        self.measured = self.limiter.position.copy()
        self.motion: _Motion | None = None
        self.clamped: list[str] = []
        self._final_clamped: list[str] = []
        self.faults: list[str] = []
        self.refused: Counter[str] = Counter()  # shifts refused, by why (invalid, estop, plan)
        self.gates: dict[str, object] = {}  # the service's inbound checks, by what they check
        self.estopped = False
        self.estop_reason = ""
        self.connected = False
        self.rested = False
        self.ticks = 0
        self.tick_starts: deque[float] = deque(maxlen=100_000)  # lateness of each loop tick (s)
        self.tick_durations: deque[float] = deque(maxlen=100_000)  # work time of each loop tick (s)
        self._pending: GazeShift | None = None
        self._shift_cycle: int | None = None  # the cycle of the last shift begun
        self._last_tick: float | None = None
        self._next_reconnect = 0.0
        self._lock = threading.Lock()
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self._wake = threading.Event()  # a shift came in: the loop ticks now, not at its next period
        self.state = self._state()

    # ----------------------------------------------------------------- inbound (any thread)
    def submit(self, shift: GazeShift) -> None:
        """Queue a gaze shift; it pre-empts any motion on a tick made at once (the loop's
        period starts again from it). RejectedInput (counted in ``refused``) when it cannot be
        executed: absurd values, or the emergency stop engaged."""
        try:
            self._validate(shift)
        except RejectedInput:
            self.refused["invalid"] += 1
            raise
        with self._lock:
            if self.estopped:
                self.refused["estop"] += 1
                raise RejectedInput(f"emergency stop engaged ({self.estop_reason})")
            self._pending = shift
        self._wake.set()

    def _validate(self, shift: GazeShift) -> None:
        """Refuse what no plan can be made of; within these bounds the limiter clamps the pose."""
        pose = [*shift.eye_final.as_tuple(), *shift.head_final.as_tuple()]
        target = np.asarray(shift.target_point, float)
        if not np.all(np.isfinite([*pose, *target])):
            raise RejectedInput("gaze shift with a non-finite pose or target")
        far = [f"{j} {math.degrees(v):.3g}°" for j, v in zip(JOINTS, pose) if abs(v) > MAX_ANGLE_RAD]
        if far:
            raise RejectedInput(f"final pose beyond ±180°: {', '.join(far)}")
        distance = math.hypot(*target.tolist())
        if not distance <= self.settings.max_target_m:
            raise RejectedInput(f"target point {distance:.3g} m away (at most {self.settings.max_target_m:g} m)")
        if shift.duration_s is not None and not (
            math.isfinite(shift.duration_s) and 0 < shift.duration_s <= self.settings.max_shift_s
        ):
            raise RejectedInput(f"duration {shift.duration_s:.3g} s (at most {self.settings.max_shift_s:g} s)")

    def emergency_stop(self, message: EmergencyStop) -> None:
        """engage=True: release torque at once (from the caller's thread); False: clear."""
        with self._lock:
            if not message.engage:
                if self.estopped:
                    log.warning(
                        "emergency stop cleared (%s)", bounded_text(message.reason or message.origin or "no reason")
                    )
                self.estopped = False
                return
            self.estopped = True
            self.estop_reason = bounded_text(message.reason or message.origin or "emergency stop")
            self._pending = None
        try:
            self.backend.release()
        except (BusDisconnected, DeviceError) as exc:
            log.error("emergency stop: torque release failed: %s", exc)
        self.torque_on = False
        self.motion = None
        log.warning("EMERGENCY STOP: torque released (%s)", self.estop_reason)

    # ----------------------------------------------------------------- lifetime
    def connect(self) -> None:
        """Open the backend, read the pose; with torque_on_start, pin and enable torque."""
        self.backend.connect()
        self.connected = True
        self._absorb(self.backend.read())
        self.limiter.reset(self.measured)
        if self.settings.torque_on_start:
            self._engage()

    def start(self) -> None:
        """Connect (if needed) and run the loop in a thread."""
        if not self.connected:
            self.connect()
        self._stop.clear()
        self._thread = threading.Thread(target=self.run, name="actuator-loop", daemon=True)
        self._thread.start()

    def run(self) -> None:
        """The control loop at ``rate_hz`` until ``stop()``; a late tick is not made up, and a
        submitted shift is begun on a tick at once."""
        set_realtime(self.settings.realtime_priority)
        period = 1.0 / self.settings.rate_hz
        due = self.clock()
        while not self._stop.is_set():
            started = self.clock()
            self.tick_starts.append(started - due)
            try:
                self.tick()
            except Exception:  # the loop must keep the head safe whatever happens
                log.exception("control tick failed")
            self.tick_durations.append(self.clock() - started)
            due += period
            delay = due - self.clock()
            if delay < -period:
                due = self.clock()
            elif delay > 0 and self._wake.wait(delay):
                due = self.clock()  # a shift: its tick now, the period counted from it
            self._wake.clear()

    def stop(self, rest: bool = True, timeout_s: float = 5.0) -> None:
        """Stop the loop; with ``rest``, move to the rest pose first, then release torque."""
        self._stop.set()
        self._wake.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
            self._thread = None
        if rest and self.torque_on and self.connected and not self.estopped:
            self.go_to_rest_blocking(timeout_s)
        self._torque(False)
        self.backend.close()
        self.connected = False

    def go_to_rest_blocking(self, timeout_s: float = 5.0) -> None:
        """Run ticks until a rest move is complete (used on shutdown)."""
        self._begin_rest(self.clock())
        period = 1.0 / self.settings.rate_hz
        deadline = self.clock() + timeout_s
        while self.motion is not None and self.clock() < deadline:
            self.tick()
            time.sleep(period)

    # ----------------------------------------------------------------- one tick
    def tick(self, now: float | None = None) -> JointState:
        """One control step: read, decide, limit, write; returns and publishes the state."""
        now = self.clock() if now is None else now
        dt = 1.0 / self.settings.rate_hz if self._last_tick is None else now - self._last_tick
        self._last_tick = now
        self.ticks += 1
        if not self.connected:
            self._try_reconnect(now)
        if self.connected:
            try:
                self._step(now, dt)
            except BusDisconnected as exc:
                self._lost(exc, now)
        self.state = self._state()
        if self.on_state is not None:
            self.on_state(self.state)
        return self.state

    def _step(self, now: float, dt: float) -> None:
        self._absorb(self.backend.read())
        with self._lock:
            shift, self._pending = self._pending, None
            estopped = self.estopped
        if estopped:
            self.mode, self.motion, self.torque_on = "estop", None, False
            self.watchdog.last_command = None
            return
        if shift is not None:
            self._begin_shift(shift, now)
        self._apply_watchdog(now)
        if self.torque_on:
            self._command(now, dt)
        self._update_mode(now)

    def _absorb(self, reading: Reading) -> None:
        for i, joint in enumerate(JOINTS):
            if joint in reading.positions:
                self.measured[i] = reading.positions[joint]
        faults = [f"{j} (servo {self.robot.joints[j].servo.id}): {why}" for j, why in reading.missing.items()]
        faults += [f"{j}: {', '.join(a)}" for j, a in reading.alarms.items()]
        self.faults = faults
        if reading.rejoined:
            self._resync_joints(reading.rejoined)

    def _resync_joints(self, joints: list[str]) -> None:
        """A servo came back (its goal pinned where it is): restart its setpoint from there."""
        for joint in joints:
            i = JOINTS.index(joint)
            self.limiter.position[i] = self.measured[i]
            self.limiter.velocity[i] = 0.0

    def _begin_shift(self, shift: GazeShift, now: float) -> None:
        final = np.array([*shift.eye_final.as_tuple(), *shift.head_final.as_tuple()])
        final, clamped = self.limiter.clamp(final)
        previous = self.motion
        try:
            if shift.pursuit and shift.target_velocity is not None:
                self._plan_pursuit(final, shift, now)
            else:
                self._plan(final, np.asarray(shift.target_point, float), now, "shift", shift.duration_s)
        except (ArithmeticError, ValueError, RejectedInput) as exc:  # never raise inside the tick
            self.motion = previous
            self.refused["plan"] += 1
            log.warning("shift %d refused: no plan can be made of it (%s)", shift.cycle, exc)
            return
        if not self.torque_on:
            self._engage()
        self.rested = False
        self._shift_cycle = shift.cycle
        self._final_clamped = clamped
        if clamped:
            log.info("shift %d clamped to the joint limits: %s", shift.cycle, clamped)
        self.watchdog.feed(now)
        log.debug(
            "shift %d planned: eyes %.0f ms, head %.0f ms",
            shift.cycle,
            self.motion.plan.eye_duration * 1e3,
            self.motion.plan.head_duration * 1e3,
        )

    def _plan(
        self, final: np.ndarray, target: np.ndarray | None, now: float, purpose: str, min_head_s: float | None = None
    ) -> None:
        start = self.limiter.position
        plan = plan_shift(
            self.robot,
            start[:2],
            start[2:],
            final[:2],
            final[2:],
            target,
            self.settings.trajectory,
            head_velocity=self.limiter.velocity[2:],
            head_accel=self.limiter.acceleration[2:],
            min_head_duration_s=min_head_s or 0.0,
            vor=purpose == "shift",
        )
        _check_plan(plan)
        self.motion = _Motion(plan, now, final, purpose)

    def _plan_pursuit(self, final: np.ndarray, shift: GazeShift, now: float) -> None:
        """Smooth pursuit from the present setpoint (``trajectory.plan_pursuit``)."""
        start = self.limiter.position
        plan = plan_pursuit(
            self.robot,
            start[:2],
            start[2:],
            final[2:],
            np.asarray(shift.target_point, float),
            np.asarray(shift.target_velocity, float),
            self.settings.trajectory,
            head_velocity=self.limiter.velocity[2:],
            head_accel=self.limiter.acceleration[2:],
        )
        _check_plan(plan)
        self.motion = _Motion(plan, now, np.concatenate([plan.eye_final, final[2:]]), "shift")

    def _begin_rest(self, now: float) -> None:
        eye, head = self.robot.rest_pose()
        self._final_clamped = []
        self._plan(np.array([*eye, *head]), None, now, "rest")
        self.mode = "rest"

    def _apply_watchdog(self, now: float) -> None:
        resting = self.motion is not None and self.motion.purpose == "rest"
        if self.watchdog.level(now) == "rest" and self.torque_on and not resting:
            idle = now - (self.watchdog.last_command or now)
            log.warning("no gaze shift for %.1f s: going to rest, then releasing torque", idle)
            self._begin_rest(now)

    def _command(self, now: float, dt: float) -> None:
        """One setpoint through the limiter, one sync write; ``clamped`` = final-pose clamps
        of the shift plus joints held at a limit on this tick."""
        motion = self.motion
        if motion is None:
            goal, held = self.limiter.step(self.limiter.position, dt)
        else:
            t = now - motion.start
            goal, held = self.limiter.step(motion.plan.joints_at(t), dt)
            held += [j for j, at in zip(JOINTS[:2], motion.plan.eye_at_limit(t)) if at]
        self.clamped = sorted(set(self._final_clamped) | set(held))
        self.backend.write(dict(zip(JOINTS, goal.tolist())))

    def _update_mode(self, now: float) -> None:
        motion = self.motion
        if motion is not None and motion.purpose == "rest":
            if now - motion.start >= motion.plan.duration and np.allclose(self.limiter.velocity, 0.0, atol=1e-3):
                self.motion = None
                self._torque(False)
                self.rested = True
                self.watchdog.last_command = None
                log.info("at rest, torque released")
            self.mode = "rest"
        elif motion is not None and now - motion.start < motion.plan.duration:
            self.mode = "shift"
        elif self.torque_on:
            self.mode = "hold" if self.watchdog.level(now) != "ok" else "fixation"
        else:
            self.mode = "rest" if self.rested else "idle"

    # ----------------------------------------------------------------- torque and link
    def _engage(self) -> None:
        """Pin the goals to the present pose, then enable torque (nothing snaps)."""
        self.limiter.reset(self.measured)
        self.backend.write(dict(zip(JOINTS, self.limiter.position.tolist())))
        self._torque(True)
        self.rested = False

    def _torque(self, on: bool) -> None:
        """Set torque; enabling is refused while the e-stop is engaged (checked under the lock
        the e-stop takes, so a stop arriving mid-tick always wins)."""
        with self._lock:
            if on and self.estopped:
                return
            try:
                self.backend.set_torque(on)
            except (BusDisconnected, DeviceError) as exc:
                log.error("torque %s failed: %s", "on" if on else "off", exc)
                return
            self.torque_on = on

    def _lost(self, exc: Exception, now: float) -> None:
        log.error("servo link lost: %s", exc)
        self.connected = False
        self.mode = "fault"
        self.faults = [f"serial: {exc}"]
        self._next_reconnect = now + self.settings.reconnect_s

    def _try_reconnect(self, now: float) -> None:
        if now < self._next_reconnect:
            return
        self._next_reconnect = now + self.settings.reconnect_s
        try:
            self.backend.reconnect()
            reading = self.backend.read()
        except (BusDisconnected, DeviceError) as exc:
            log.debug("reconnect failed: %s", exc)
            self.faults = [f"serial: {exc}"]
            return
        self.connected = True
        self._absorb(reading)
        log.warning("servo link back")
        self._resume()

    def _resume(self) -> None:
        """After a reconnect: pin to the measured pose; continue toward the same final pose."""
        was_on, motion = self.torque_on, self.motion
        self.limiter.reset(self.measured)
        if was_on and not self.estopped:
            self._engage()
            if motion is not None:
                target = motion.plan.target
                self._plan(motion.final, target, self._last_tick or self.clock(), motion.purpose)
        self._update_mode(self._last_tick or self.clock())

    # ----------------------------------------------------------------- state
    def _state(self) -> JointState:
        eye, head = _pose(self.measured)
        faults = [bounded_text(f) for f in self.faults[:MAX_FAULTS]]
        if len(self.faults) > MAX_FAULTS:
            faults[-1] = f"... and {len(self.faults) - MAX_FAULTS + 1} more faults"
        if self.estopped:
            faults.append(f"estop: {self.estop_reason}")
        moving = (
            self.motion is not None
            and self._last_tick is not None
            and (self._last_tick - self.motion.start < self.motion.plan.duration)
        )
        return JointState(
            eye=eye,
            head=head,
            torque_on=self.torque_on,
            moving=bool(moving),
            mode=self.mode,
            cycle=self._shift_cycle if self.mode in ("shift", "fixation") else None,
            clamped=list(self.clamped),
            faults=faults,
            backend=self.backend.name,
        )

    def commanded(self) -> tuple[EyePose, HeadPose]:
        """The last commanded pose (what was written to the servos)."""
        return _pose(self.limiter.position)
