"""``rgs eval behaviour``: gaze behaviour over time, measured on the real motion and actuator code.

* **Fixation drift**: the motion service's logic (``services.motion.node.MotionService`` with the
  shipped model, codes sampled) and the actuator's controller (kinematic ``sim`` backend) in a
  closed loop: each cycle the same target (with the jitter of a perceived 3-D point) goes to the
  motion service, its shift is executed until the head settles and the joint state goes back.
  The drift is the largest head rotation (geodesic, 3-DoF) away from the head pose after the
  first shift. Baseline: the same loop with fixation off (``fixation_tolerance_deg`` 0).
* **Saccade main sequence**: eye-only gaze shifts of several amplitudes, executed by the
  controller at 1 kHz on the servo simulator (Feetech protocol on a pty, one fake clock), read
  back from the servos' present positions. A saccade lasts while the eye's speed is above
  ``threshold_deg_s`` (30°/s); slope and intercept are a least-squares line of duration against
  executed amplitude. Baseline: the symmetric minimum-jerk profile (``saccade_profile: min_jerk``).

* **Reaction time** (live): the real services on a router with the rendered scenarios
  ``simulation/scenarios/behaviour/newcomer.yaml`` and ``speaker.yaml`` in real time (as
  ``rgs demo`` runs them), the reflex layer on, then off (today's cycle-only behaviour) in the
  same run. An onset is when a newcomer's face centre comes into the camera's view as they walk
  in, or when speech starts (scenario time on the capture's clock: the tracks' frame stamps); the
  reaction ends at the first joint state of the actuator moving in the first shift whose target
  lies within 10° of that person's face. An onset while the gaze is already on the person counts
  as ``already_looking``; one with no such movement within 4 s as ``missed``. Each reaction is
  split into stages from the stamps (``reaction_stages``).
* **Pursuit error** (live): the same services on ``walk.yaml``, the only person 1.5 m ahead
  walking sideways at 0.5 m/s (a scenario ``move``), there and back; the angle between the gaze
  ray of every joint state and the face centre the renderer draws at that state's time, from
  0.5 s after each walk starts to its end. Baseline: reflex and pursuit off, in the same run.
  Also in process (``pursuit_error_in_process_deg``): the reflex layer, the motion service's
  logic and the actuator's controller on one fake clock (``pursuit_run``).
"""

from __future__ import annotations

import argparse
import json
import logging
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

log = logging.getLogger(__name__)
DEFAULT_OUT = Path("out/eval/behaviour.json")
# targets looked at for a while: a cup on the table, a face across it, an object to the side (m, base frame)
FIXATION_TARGETS: tuple[tuple[float, float, float], ...] = ((0.6, 0.15, -0.35), (1.4, -0.3, 0.25), (0.9, 0.6, -0.1))
AMPLITUDES_DEG: tuple[float, ...] = (3.0, 5.0, 10.0, 15.0, 20.0, 25.0, 30.0)


class FakeClock:
    """A clock advanced by hand (seconds), shared by the controller and the servo simulator."""

    def __init__(self, t: float = 100.0):
        self.t = t

    def __call__(self) -> float:
        return self.t


# --------------------------------------------------------------------------- fixation drift


def head_angle_deg(a: tuple[float, ...], b: tuple[float, ...]) -> float:
    """Geodesic angle (deg) between two head poses (yaw, pitch, roll)."""
    from common.geometry import geodesic_distance, head_rotation

    return math.degrees(float(geodesic_distance(head_rotation(*a), head_rotation(*b))))


def fixation_run(
    target: tuple[float, float, float],
    cycles: int = 10,
    tolerance_deg: float = 5.0,
    seed: int = 0,
    jitter_m: float = 0.01,
    settle_s: float = 1.5,
    checkpoint: str | None = None,
) -> dict[str, Any]:
    """One target for ``cycles`` cycles through MotionService + Controller (sim backend).

    Returns the head pose after each cycle (deg), the drift (deg) from the first and how many
    cycles were served as a fixation.
    """
    from common.messages import GazeTarget
    from services.actuator import sim_controller
    from services.actuator.controller import ControlSettings
    from services.motion.node import build_service
    from services.motion.settings import Settings

    service = build_service(Settings(seed=seed, fixation_tolerance_deg=tolerance_deg, checkpoint=checkpoint))
    clock = FakeClock()
    controller = sim_controller(settings=ControlSettings(), clock=clock)
    controller.connect()
    service.on_joint_state(controller.tick())
    rng = np.random.default_rng(seed)
    dt = 1.0 / controller.settings.rate_hz
    heads: list[tuple[float, ...]] = []
    for cycle in range(1, cycles + 1):
        point = tuple(float(v) for v in np.asarray(target) + rng.normal(0.0, jitter_m, 3))
        shift = service.on_target(GazeTarget(cycle=cycle, mark=1, point_3d=point))
        if shift is not None:
            controller.submit(shift)
        for _ in range(int(round(settle_s / dt))):
            clock.t += dt
            state = controller.tick()
        service.on_joint_state(state)
        heads.append(state.head.as_tuple())
    drift = max(head_angle_deg(h, heads[0]) for h in heads)
    return {
        "target_m": list(target),
        "drift_deg": drift,
        "head_deg": [[round(math.degrees(v), 3) for v in h] for h in heads],
        "fixations": service.fixations,
    }


def fixation_drift(
    targets: tuple[tuple[float, float, float], ...] = FIXATION_TARGETS,
    cycles: int = 10,
    tolerance_deg: float = 5.0,
    seed: int = 0,
    jitter_m: float = 0.01,
    checkpoint: str | None = None,
) -> dict[str, Any]:
    """Drift (deg) over ``targets``: the largest, and per target."""
    runs = [
        fixation_run(t, cycles, tolerance_deg, seed + i, jitter_m, checkpoint=checkpoint) for i, t in enumerate(targets)
    ]
    return {"drift_deg": max(r["drift_deg"] for r in runs), "tolerance_deg": tolerance_deg, "runs": runs}


# --------------------------------------------------------------------------- main sequence


class ServoRig:
    """Servo simulator (pty) + servo backend + controller at ``rate_hz`` on one fake clock."""

    def __init__(self, profile: str, rate_hz: float = 1000.0, protocol: str = "feetech"):
        from common.robot import load_robot
        from services.actuator.controller import Controller, ControlSettings
        from services.actuator.families import open_bus
        from services.actuator.joints import ServoBackend
        from services.actuator.servo_sim import ServoSimulator
        from services.actuator.trajectory import TrajectorySettings

        self.robot = load_robot("head")
        self.clock = FakeClock()
        self.dt = 1.0 / rate_hz
        self.sim = ServoSimulator(protocol, [1, 2, 3, 4, 5], clock=self.clock)
        self.sim.__enter__()
        # generous timeouts: on a loaded machine the simulator's thread may wait for a core (the
        # fake clock keeps the dynamics exact whatever the wall time)
        self.bus = open_bus(protocol, self.sim.port, timeout_s=1.0, retries=3)
        settings = ControlSettings(rate_hz=rate_hz, trajectory=TrajectorySettings(saccade_profile=profile))
        self.controller = Controller(
            self.robot, ServoBackend(self.robot, self.bus, clock=self.clock), settings, clock=self.clock
        )
        self.controller.connect()

    def step(self, n: int) -> list[tuple[float, float]]:
        """n ticks; after each a ping (a sync write has no reply) so the goal took effect in time.
        Returns (time, measured eye yaw rad) per tick."""
        from common.errors import DeviceError

        out = []
        for _ in range(n):
            self.clock.t += self.dt
            state = self.controller.tick()
            if not self.controller.connected or state.faults:
                raise DeviceError(f"servo simulator: {'; '.join(state.faults) or 'link lost'}")
            self.bus.ping(1)
            out.append((self.clock.t, state.eye.yaw))
        return out

    def shift_eyes(self, yaw: float) -> None:
        """An eye-only gaze shift (head where it is) to eye yaw ``yaw`` (rad), pitch 0."""
        from common.geometry import gaze_ray
        from common.messages import EyePose, GazeShift, HeadPose

        head = self.controller.commanded()[1]
        origin, direction = gaze_ray((yaw, 0.0), head.as_tuple(), self.robot.eye_offset_m)
        target = tuple(float(v) for v in origin + direction)  # 1 m along the final gaze
        eye, _ = self.controller.commanded()
        self.controller.submit(
            GazeShift(
                target_point=target,
                eye_start=eye,
                head_start=head,
                d_eye=EyePose(yaw=yaw - eye.yaw, pitch=-eye.pitch),
                d_head=HeadPose(),
                eye_final=EyePose(yaw=yaw, pitch=0.0),
                head_final=head,
            )
        )

    def close(self) -> None:
        self.controller.backend.release()
        self.bus.close()
        self.sim.__exit__(None, None, None)


def saccade_metrics(samples: list[tuple[float, float]], threshold_deg_s: float, window: int = 2) -> dict[str, float]:
    """Duration (s, speed above the threshold), amplitude, peak velocity and time to peak of one
    recorded saccade; speed from central differences over ±``window`` samples."""
    t = np.array([s[0] for s in samples])
    pos = np.degrees([s[1] for s in samples])
    speed = np.zeros_like(pos)
    speed[window:-window] = np.abs(pos[2 * window :] - pos[: -2 * window]) / (t[2 * window :] - t[: -2 * window])
    fast = np.flatnonzero(speed > threshold_deg_s)
    if fast.size == 0:
        raise ValueError("no saccade in the recording")
    onset = int(fast[0])
    offset = onset
    while offset + 1 < len(speed) and speed[offset + 1] > threshold_deg_s:
        offset += 1
    duration = float(t[offset] - t[onset]) + float(t[1] - t[0])
    peak = onset + int(np.argmax(speed[onset : offset + 1]))
    middle = onset + (offset - onset) // 2 if (offset - onset) % 2 == 0 else None
    if middle is not None:
        at_middle = pos[middle]
    else:  # between two samples
        at_middle = 0.5 * (pos[onset + (offset - onset) // 2] + pos[onset + (offset - onset) // 2 + 1])
    amplitude = float(pos[-1] - pos[0])
    return {
        "amplitude_deg": abs(amplitude),
        "duration_ms": duration * 1e3,
        "peak_velocity_deg_s": float(speed[peak]),
        # share of the amplitude covered at half the duration: 0.5 for a symmetric profile,
        # more when the eye accelerates faster than it decelerates
        "half_time_share": float((at_middle - pos[0]) / amplitude) if amplitude else 0.0,
    }


def main_sequence(
    profile: str = "main_sequence",
    amplitudes: tuple[float, ...] = AMPLITUDES_DEG,
    rate_hz: float = 1000.0,
    threshold_deg_s: float = 30.0,
    settle_s: float = 0.15,
) -> dict[str, Any]:
    """Executed eye saccades of ``amplitudes`` (deg, centred on straight ahead) on the servo
    simulator; the fitted main sequence (slope ms/deg, intercept ms) and each saccade's figures."""
    rig = ServoRig(profile, rate_hz)
    try:
        n_settle = int(round(settle_s * rate_hz))
        rig.shift_eyes(0.0)
        rig.step(n_settle)
        saccades = []
        for amplitude in amplitudes:
            half = math.radians(amplitude / 2.0)
            rig.shift_eyes(-half)
            rig.step(n_settle)
            rig.shift_eyes(half)
            recorded = rig.step(n_settle)
            saccades.append({"commanded_deg": amplitude, **saccade_metrics(recorded, threshold_deg_s)})
    finally:
        rig.close()
    a = np.array([s["amplitude_deg"] for s in saccades])
    d = np.array([s["duration_ms"] for s in saccades])
    slope, intercept = np.polyfit(a, d, 1)
    return {
        "profile": profile,
        "slope_ms_per_deg": float(slope),
        "intercept_ms": float(intercept),
        "peak_velocity_deg_s": max(s["peak_velocity_deg_s"] for s in saccades),
        "half_time_share": float(np.mean([s["half_time_share"] for s in saccades])),
        "threshold_deg_s": threshold_deg_s,
        "rate_hz": rate_hz,
        "saccades": saccades,
    }


# --------------------------------------------------------------------------- pursuit


def walking_face(t: float, speed: float, distance: float, walk_from_s: float, walk_s: float) -> np.ndarray:
    """Face centre (base frame, m) of a person ``distance`` ahead, walking sideways at ``speed``
    for ``walk_s`` from ``walk_from_s`` (standing before and after), centred on straight ahead."""
    y0 = -0.5 * speed * walk_s
    y = y0 + speed * min(max(t - walk_from_s, 0.0), walk_s)
    return np.array([distance, y, 0.1])


def pursuit_run(
    follow: bool,
    speed: float = 0.5,
    distance: float = 1.5,
    seed: int = 0,
    latency_s: float = 0.15,
    noise_m: float = 0.01,
    cycle_s: float = 1.5,
    decision_s: float = 0.3,
    track_hz: float = 10.0,
    walk_s: float = 3.0,
    checkpoint: str | None = None,
) -> dict[str, Any]:
    """A person walking sideways while looked at, through the real reflex layer (``Reflex``), the
    motion service's logic and the actuator's controller (kinematic ``sim`` backend) on one fake
    clock. Perception's tracks come at ``track_hz`` with ``latency_s`` and ``noise_m`` (sd per
    axis) on the face point; the cycle decides every ``cycle_s``, ``decision_s`` after its
    window's end, on the face where the window's last frame saw it. ``follow`` False: no pursuit
    (today's cycle-only behaviour). The error is the angle between the executed gaze ray and the
    true face, every control tick while the person walks (after the first half second)."""
    from common.geometry import gaze_error
    from common.messages import GazeTarget, PeopleTracks, TrackedPerson
    from services.actuator import sim_controller
    from services.actuator.controller import ControlSettings
    from services.motion.node import build_service
    from services.motion.settings import Settings
    from services.reasoner.reflex import Reflex, ReflexSettings

    clock = FakeClock(0.0)
    service = build_service(Settings(seed=seed, checkpoint=checkpoint))
    service.clock = clock
    controller = sim_controller(settings=ControlSettings(), clock=clock)
    controller.connect()
    state = controller.tick()
    service.on_joint_state(state)
    reflex = Reflex(
        ReflexSettings(enabled=False, pursuit=follow), clock=clock, wall_ns=lambda: int(round(clock.t * 1e9))
    )
    rng = np.random.default_rng(seed)
    walk_from = 1.0
    end = walk_from + walk_s + 0.5
    face = lambda t: walking_face(t, speed, distance, walk_from, walk_s)  # noqa: E731
    events: list[tuple[float, int, Any]] = []  # (due, order, message)
    k = 0
    while (t := k * cycle_s + (decision_s if k else 0.0)) < end:
        seen = face(max(0.0, k * cycle_s - 0.07))
        point = tuple(float(v) for v in seen + rng.normal(0.0, noise_m, 3))
        events.append((t, 0, GazeTarget(cycle=k, mark=1, track_id="P1", category="person", point_3d=point)))
        k += 1
    j = 0
    while (t := j / track_hz) < end:
        point = tuple(float(v) for v in face(t) + rng.normal(0.0, noise_m, 3))
        person = TrackedPerson(track_id="P1", box=(0, 0, 10, 10), face_2d=(5, 5), face_3d=point)
        stamp = int(round(t * 1e9))
        events.append(
            (t + latency_s, 1, PeopleTracks(stamp_ns=stamp, frame_index=j, cycle=int(t // cycle_s), people=[person]))
        )
        j += 1
    events.sort(key=lambda e: (e[0], e[1]))
    dt = 1.0 / controller.settings.rate_hz
    errors: list[float] = []
    i = 0
    while clock.t < end:
        while i < len(events) and events[i][0] <= clock.t:
            message = events[i][2]
            i += 1
            targets = [message] if isinstance(message, GazeTarget) else reflex.on_tracks(message)
            if isinstance(message, GazeTarget):
                reflex.on_decision(message)
            for target in targets:
                shift = service.on_target(target)
                if shift is not None:
                    controller.submit(shift)
        clock.t += dt
        state = controller.tick()
        service.on_joint_state(state)
        if walk_from + 0.5 <= clock.t <= walk_from + walk_s:
            error = gaze_error(
                state.eye.as_tuple(), state.head.as_tuple(), face(clock.t), controller.robot.eye_offset_m
            )
            errors.append(math.degrees(float(error)))
    e = np.asarray(errors)
    return {
        "follow": follow,
        "p50": float(np.percentile(e, 50)),
        "p95": float(np.percentile(e, 95)),
        "max": float(e.max()),
        "ticks": len(errors),
        "pursuit_shifts": service.pursuits,
        "reflex": dict(reflex.stats),
    }


def pursuit_error(seeds: int = 3, **kw: Any) -> dict[str, Any]:
    """Pursuit error (deg) over ``seeds`` runs, following on and off (the baseline)."""
    out: dict[str, Any] = {}
    for follow in (True, False):
        runs = [pursuit_run(follow, seed=seed, **kw) for seed in range(seeds)]
        out["pursuit" if follow else "cycle"] = {
            "p50": float(np.median([r["p50"] for r in runs])),
            "p95": float(np.max([r["p95"] for r in runs])),
            "runs": runs,
        }
    return out


# --------------------------------------------------------------------------- reaction (live)

SCENARIO_DIR = Path(__file__).resolve().parent.parent / "simulation" / "scenarios" / "behaviour"
REACTION_SCENARIOS = {"newcomer": SCENARIO_DIR / "newcomer.yaml", "speaker": SCENARIO_DIR / "speaker.yaml"}
WALK_SCENARIO = SCENARIO_DIR / "walk.yaml"
LIVE_SCENARIOS = {**REACTION_SCENARIOS, "walk": WALK_SCENARIO}
PURSUIT_SETTLE_S = 0.5  # pursuit error counts from this long after a walk starts (as in pursuit_run)
LIVE_SERVICES = ("memory", "reasoner", "motion", "actuator", "perception")
TOWARD_DEG = 10.0  # a shift whose target point lies this close to the person's face goes toward them
MAX_REACTION_S = 4.0  # an onset with no eye movement toward the person this long after it is missed


@dataclass
class Onset:
    """One salient onset of a scenario: who, what, when (s from the scenario's start), and where
    the person's face is then and a moment later (base frame, m)."""

    kind: str
    person: str
    t_s: float
    face: tuple[tuple[float, float, float], ...]  # at t_s and after it (every 0.1 s for MAX_REACTION_S)


def scenario_onsets(scenario: Any, kind: str, fps: float = 15.0) -> list[Onset]:
    """The onsets of ``kind`` (newcomer: a person's face centre comes into the camera's view as
    they walk in; speaker: their speech starts) with the face positions the renderer draws."""
    from simulation.render import RenderSettings, ScenarioRenderer

    renderer = ScenarioRenderer(scenario, settings=RenderSettings(fps=fps))
    cam = renderer.camera

    def face_at(pid: str, t: float) -> tuple[float, float, float] | None:
        offset = renderer._presence_offset(pid, t)  # the renderer's own walk-in
        if offset is None:
            return None
        head = np.asarray(scenario.head_at(pid, t), float)
        return tuple(float(v) for v in head + np.array([0.0, (1.0 if head[1] >= 0 else -1.0) * offset, 0.0]))

    def track(pid: str, t0: float) -> tuple[tuple[float, float, float], ...]:
        steps = [face_at(pid, t0 + 0.1 * k) for k in range(int(MAX_REACTION_S / 0.1) + 1)]
        last = next(f for f in steps if f is not None)
        out = []
        for f in steps:
            last = f if f is not None else last
            out.append(last)
        return tuple(out)

    onsets: list[Onset] = []
    if kind == "newcomer":
        for person in scenario.people:
            start, _ = scenario.presence(person.id)
            if start == 0:
                continue
            t = start * scenario.cycle_s
            while t < scenario.cycles * scenario.cycle_s:
                face = face_at(person.id, t)
                if face is not None:
                    u, v, z = cam.project(np.asarray(face))
                    if z > 0 and 0 <= u < cam.width and 0 <= v < cam.height:
                        break
                t += 1.0 / fps
            onsets.append(Onset("newcomer", person.id, round(t, 4), track(person.id, t)))
    elif kind == "speaker":
        for span in renderer.speech:
            onsets.append(Onset("speaker", span.actor, round(span.start_s, 4), track(span.actor, span.start_s)))
    else:
        raise ValueError(f"unknown onset kind {kind!r}")
    return onsets


def live_pursuit_errors(scenario: Any, origin_ns: int, joints: list[Any], eye_offset: Any) -> list[float]:
    """Angles (deg) between the gaze ray of each joint state and the face centre the renderer
    draws at that state's scenario time (``Scenario.head_at``), while a person walks: from
    ``PURSUIT_SETTLE_S`` after a move starts to its end. The walker is the move's actor."""
    spans = [(start, end, ev.actor) for start, end, ev, _, _ in scenario.moves()]
    errors = []
    for j in joints:
        t = (j.stamp_ns - origin_ns) / 1e9
        for start, end, pid in spans:
            if start + PURSUIT_SETTLE_S <= t <= end:
                origin, direction = gaze_of(j, eye_offset)
                errors.append(_angle_deg(direction, np.asarray(scenario.head_at(pid, t)) - origin))
                break
    return errors


class LiveRecord:
    """Everything the evaluation hears in one trial, in arrival order (thread-safe)."""

    def __init__(self) -> None:
        import threading

        self.lock = threading.Lock()
        self.targets: list[Any] = []
        self.shifts: list[Any] = []
        self.joints: list[Any] = []
        self.origins: list[int] = []  # capture start (ns) from each tracks message: stamp - index / fps
        self.tracks: list[tuple[int, Any]] = []  # (arrival here, ns; the message)
        self.fps = 15.0

    def add(self, message: Any, _key: str) -> None:
        from common.messages import GazeShift, GazeTarget, JointState, PeopleTracks, now_ns

        with self.lock:
            if isinstance(message, JointState):
                self.joints.append(message)
            elif isinstance(message, GazeShift):
                self.shifts.append(message)
            elif isinstance(message, GazeTarget):
                self.targets.append(message)
            elif isinstance(message, PeopleTracks):
                self.tracks.append((now_ns(), message))
                self.origins.append(message.stamp_ns - round(message.frame_index * 1e9 / self.fps))


def _angle_deg(a: Any, b: Any) -> float:
    a, b = np.asarray(a, float), np.asarray(b, float)
    c = float(a @ b) / max(float(np.linalg.norm(a) * np.linalg.norm(b)), 1e-12)
    return math.degrees(math.acos(max(-1.0, min(1.0, c))))


def gaze_of(state: Any, eye_offset: Any) -> tuple[np.ndarray, np.ndarray]:
    from common.geometry import gaze_ray

    return gaze_ray(state.eye.as_tuple(), state.head.as_tuple(), eye_offset)


def reaction_of(onset: Onset, origin_ns: int, shifts: list[Any], joints: list[Any], eye_offset: Any) -> dict[str, Any]:
    """Onset → the actuator's first eye movement toward the person (ms): the first shift made
    after the onset whose target point lies within ``TOWARD_DEG`` of the person's face (seen from
    the head), then the first joint state of it moving. ``already`` when the gaze was on the
    person at the onset (no movement is due)."""
    t_on = origin_ns + round(onset.t_s * 1e9)
    before = [j for j in joints if j.stamp_ns <= t_on]
    if before:
        origin, direction = gaze_of(before[-1], eye_offset)
        if _angle_deg(direction, np.asarray(onset.face[0]) - origin) <= TOWARD_DEG:
            return {"person": onset.person, "t_s": onset.t_s, "ms": None, "already": True}
    for shift in shifts:
        if shift.stamp_ns < t_on:
            continue
        if shift.stamp_ns - t_on > MAX_REACTION_S * 1e9:
            break
        k = min(int((shift.stamp_ns - t_on) / 1e8), len(onset.face) - 1)
        if _angle_deg(shift.target_point, onset.face[k]) > TOWARD_DEG:
            continue
        moving = next((j for j in joints if j.stamp_ns >= shift.stamp_ns and j.mode == "shift"), None)
        if moving is None:
            continue
        return {
            "person": onset.person,
            "t_s": onset.t_s,
            "ms": round((moving.stamp_ns - t_on) / 1e6, 1),
            "already": False,
            "shift_cycle": shift.cycle,
            "pursuit": bool(shift.pursuit),
            "shift_ns": shift.stamp_ns,
            "moving_ns": moving.stamp_ns,
        }
    return {"person": onset.person, "t_s": onset.t_s, "ms": None, "already": False, "missed": True}


STAGES = ("sample", "perception", "reasoner", "motion", "actuator")
NEAR_FACE_M = 0.3  # a tracked face this close to the onset's person is theirs


def reaction_stages(
    onset: Onset, origin_ns: int, reaction: dict[str, Any], tracks: list[tuple[int, Any]], targets: list[Any]
) -> dict[str, Any] | None:
    """Where one reaction's time goes (ms), from the stamps the trial has: ``sample`` onset → the
    capture stamp of the first tracks frame that shows it (newcomer: the person's face tracked;
    speaker: voice open and the person's mouth moving, what the reflex waits for); ``perception``
    that frame's stamp → its tracks message here; ``reasoner`` → the last gaze target before
    the shift (its ``source`` said); ``motion`` → the shift; ``actuator`` → the first moving
    joint state. None when there was no reaction. The stages add up to the reaction time."""
    if reaction.get("ms") is None or "shift_ns" not in reaction:
        return None
    t_on = origin_ns + round(onset.t_s * 1e9)

    def shows(msg: Any) -> bool:
        k = min(max(int((msg.stamp_ns - t_on) / 1e8), 0), len(onset.face) - 1)
        face = np.asarray(onset.face[k])
        for p in msg.people:
            if p.face_3d is None or float(np.linalg.norm(np.asarray(p.face_3d) - face)) > NEAR_FACE_M:
                continue
            if onset.kind == "newcomer" or (p.voice and p.mouth_moving):
                return True
        return False

    seen = next(
        ((arrival, m) for arrival, m in sorted(tracks, key=lambda x: x[1].stamp_ns) if m.stamp_ns >= t_on and shows(m)),
        None,
    )
    target = max((t for t in targets if t.stamp_ns <= reaction["shift_ns"]), key=lambda t: t.stamp_ns, default=None)
    if seen is None or target is None:
        return None
    arrival, msg = seen
    marks = [t_on, msg.stamp_ns, arrival, target.stamp_ns, reaction["shift_ns"], reaction["moving_ns"]]
    out: dict[str, Any] = {name: round((b - a) / 1e6, 1) for name, a, b in zip(STAGES, marks, marks[1:])}
    out["target_source"] = target.source
    out["reflex_pending_ms"] = round(target.latency_s * 1e3, 1)  # of the reasoner stage: the onset held pending
    return out


def run_reaction_trial(
    session: Any, endpoint: str, kind: str, scenario_path: Path, mode: str, n: int, out: Path, args: argparse.Namespace
) -> dict[str, Any]:
    """One scenario through the real services on the router, the reflex on (``mode`` 'reflex')
    or off ('cycle': today's cycle-only behaviour); the reaction to each onset."""
    import time

    import yaml

    from common.bus import open_node
    from common.config import BusConfig
    from common.errors import RgsError
    from common.messages import GazeShift, GazeTarget, JointState, PeopleTracks
    from common.process import stop_all
    from common.robot import load_robot
    from common.scenario import load_scenario
    from services.demo import check_running, service_command, start_logged, wait_for_services

    scenario = load_scenario(scenario_path)
    robot = f"behaviour{n}"
    folder = out / f"{n:02d}-{kind}-{mode}"
    logs = folder / "logs"
    logs.mkdir(parents=True, exist_ok=True)
    scenario_file = folder / "scenario.yaml"
    scenario_file.write_text(yaml.safe_dump(scenario.model_dump(mode="json"), sort_keys=False))
    on = mode == "reflex"
    config = folder / "config.yaml"
    config.write_text(yaml.safe_dump({"reasoner": {"reflex": {"enabled": on, "pursuit": on}}}))
    fps = args.fps
    extra = {
        "memory": ["--no-log"],
        "reasoner": ["--backend", "rules"],
        # the robot is the shipped head; the keys are this trial's own (rgs/behaviour<N>/...)
        "motion": ["--seed", str(args.seed), "--robot-model", "head"],
        # a state every 5 ms: the first moving state of a shift is timed to 5 ms, at a fifth of 1 kHz's load
        "actuator": ["--backend", "sim", "--state-rate-hz", "200", "--robot-model", "head"],
        "perception": [],
        "capture": [
            *("--source", "scenario", "--scenario", str(scenario_file), "--seed", str(args.seed)),
            # rendered before the clock starts: the host's cores stay free, as beside a camera
            *("--fps", f"{fps:g}", "--realtime", "--prerender", "--wait-subscribers", "30"),
        ],
    }

    def command(name: str) -> list[str]:
        return service_command(
            name, endpoint, robot, ["--config", str(config), *extra[name]], getattr(args, "log_level", None)
        )

    record = LiveRecord()
    record.fps = fps
    procs: dict[str, Any] = {}
    try:
        with open_node(BusConfig(robot=robot, connect=[endpoint]), "behaviour-eval", session=session) as node:
            for topic, cls in (
                ("target", GazeTarget),
                ("shift", GazeShift),
                ("joint_state", JointState),
                ("tracks", PeopleTracks),
            ):
                node.subscribe(topic, cls, record.add)
            for name in LIVE_SERVICES:
                procs[name] = start_logged(command(name), logs / f"{name}.log")
            wait_for_services(node, procs, LIVE_SERVICES, args.start_timeout, logs)
            procs["capture"] = start_logged(command("capture"), logs / "capture.log")
            deadline = time.monotonic() + scenario.cycles * scenario.cycle_s + args.start_timeout
            while procs["capture"].poll() is None and time.monotonic() < deadline:
                check_running(procs, logs, may_end=("capture",))
                time.sleep(0.2)
            time.sleep(2.0)  # the last window's scene, decision and shift
            check_running(procs, logs, may_end=("capture",))
    except RgsError as exc:
        raise RgsError(f"{scenario.name} ({mode}): {exc}") from None
    finally:
        stop_all(procs)
    with record.lock:
        shifts = sorted(record.shifts, key=lambda m: m.stamp_ns)
        joints = sorted(record.joints, key=lambda m: m.stamp_ns)
        targets = list(record.targets)
        origins = list(record.origins)
        tracks = list(record.tracks)
    if not origins:
        raise RgsError(f"{scenario.name} ({mode}): perception published no tracks (see {logs / 'perception.log'})")
    origin = int(np.min(origins))  # the least delayed: a frame's stamp is its capture time
    eye_offset = load_robot("head").eye_offset_m
    if kind == "walk":
        errors = live_pursuit_errors(scenario, origin, joints, eye_offset)
        reactions: list[dict[str, Any]] = []
    else:
        errors = []
        reactions = []
        for onset in scenario_onsets(scenario, kind, fps):
            r = reaction_of(onset, origin, shifts, joints, eye_offset)
            r["stages_ms"] = reaction_stages(onset, origin, r, tracks, targets)
            reactions.append(r)
    sources: dict[str, int] = {}
    for t in targets:
        sources[t.source] = sources.get(t.source, 0) + 1
    return {
        "scenario": scenario.name,
        "kind": kind,
        "mode": mode,
        "reactions": reactions,
        "pursuit_errors_deg": errors,
        "targets_by_source": sources,
        "shifts": len(shifts),
        "pursuit_shifts": sum(bool(s.pursuit) for s in shifts),
    }


def reaction_live(args: argparse.Namespace, out: Path) -> dict[str, Any]:
    """Reaction times per onset kind, reflex on and off (today's cycle-only behaviour), live."""
    import os
    import sys

    from common.benchmark import percentiles
    from common.bus import free_local_endpoint, open_session
    from common.config import BusConfig
    from common.errors import RgsError
    from common.process import start_child, stop_all

    endpoint = free_local_endpoint()
    procs: dict[str, Any] = {}
    trials: list[dict[str, Any]] = []
    n = 0
    try:
        procs["router"] = start_child(
            [sys.executable, "-m", "services", "router", f"--listen={endpoint}"], "listening on"
        )
        session = open_session(BusConfig(connect=[endpoint]))
        try:
            for _ in range(args.repeats):
                for kind in args.kinds:
                    for mode in ("reflex", "cycle"):
                        n += 1
                        try:
                            trial = run_reaction_trial(
                                session, endpoint, kind, LIVE_SCENARIOS[kind], mode, n, out, args
                            )
                        except RgsError as exc:  # one failed trial is reported; the others still count
                            log.error("trial %d (%s, %s) failed: %s", n, kind, mode, exc)
                            trials.append({"kind": kind, "mode": mode, "error": str(exc), "reactions": []})
                            continue
                        trials.append(trial)
                        if kind == "walk":
                            e = trial["pursuit_errors_deg"]
                            got_e = f"p50 {np.percentile(e, 50):.2f} p95 {np.percentile(e, 95):.2f}" if e else "none"
                            print(f"[{n}] walk {mode}: pursuit error deg {got_e}", flush=True)
                        else:
                            got = [r["ms"] for r in trial["reactions"] if r["ms"] is not None]
                            print(f"[{n}] {kind} {mode}: reactions ms {got}", flush=True)
        finally:
            session.close()
    finally:
        stop_all(procs)
    result: dict[str, Any] = {"reflex": {}, "cycle": {}}
    for mode in ("reflex", "cycle"):
        for kind in (k for k in args.kinds if k != "walk"):
            rows = [r for t in trials if t["mode"] == mode and t["kind"] == kind for r in t["reactions"]]
            ms = [r["ms"] for r in rows if r["ms"] is not None]
            p = percentiles(ms)
            result[mode][kind] = {
                "p50": p["p50"],
                "p95": p["p95"],
                "max": p["max"],
                "n": p["n"],
                "missed": sum(bool(r.get("missed")) for r in rows),
                "already_looking": sum(bool(r.get("already")) for r in rows),
                "failed_trials": sum("error" in t for t in trials if t["mode"] == mode and t["kind"] == kind),
                "stages_ms_p50": {
                    name: float(np.median(v))
                    if (v := [r["stages_ms"][name] for r in rows if r.get("stages_ms")])
                    else None
                    for name in STAGES
                },
            }
    for mode in ("reflex", "cycle"):
        if "walk" in args.kinds:
            errors = [
                e for t in trials if t["mode"] == mode and t["kind"] == "walk" for e in t.get("pursuit_errors_deg", [])
            ]
            p = percentiles(errors)
            result[mode]["walk"] = {
                "p50": p["p50"],
                "p95": p["p95"],
                "max": p["max"],
                "n": p["n"],
                "failed_trials": sum("error" in t for t in trials if t["mode"] == mode and t["kind"] == "walk"),
            }
    result["load_average"] = [round(v, 2) for v in os.getloadavg()]
    for t in trials:  # the per-sample errors are summarised above
        if t.get("pursuit_errors_deg"):
            e = np.asarray(t["pursuit_errors_deg"])
            t["pursuit_errors_deg"] = {
                "p50": float(np.percentile(e, 50)),
                "p95": float(np.percentile(e, 95)),
                "n": len(e),
            }
    result["trials"] = trials
    return result


# --------------------------------------------------------------------------- command


def evaluate(args: argparse.Namespace) -> dict[str, Any]:
    if logging.getLogger().getEffectiveLevel() > logging.DEBUG:  # one line per cycle and rig is noise here
        for name in ("services.motion", "services.actuator", "services.reasoner.reflex"):
            logging.getLogger(name).setLevel(logging.WARNING)
    fixation = fixation_drift(cycles=args.cycles, tolerance_deg=args.tolerance, seed=args.seed, jitter_m=args.jitter)
    drift_baseline = fixation_drift(cycles=args.cycles, tolerance_deg=0.0, seed=args.seed, jitter_m=args.jitter)
    ours = main_sequence("main_sequence", threshold_deg_s=args.threshold)
    baseline = main_sequence("min_jerk", threshold_deg_s=args.threshold)
    pursuit = pursuit_error(
        seeds=args.pursuit_seeds, speed=args.walk_speed, distance=args.walk_distance, latency_s=args.track_latency
    )
    reaction = reaction_live(args, Path(args.out).with_suffix("")) if args.live else None
    keys = ("slope_ms_per_deg", "intercept_ms", "peak_velocity_deg_s", "half_time_share")

    def figures(mode: str) -> dict[str, Any] | None:
        if reaction is None or not any(k != "walk" for k in reaction[mode]):
            return None
        return {k: {"p50": v["p50"], "p95": v["p95"]} for k, v in reaction[mode].items() if k != "walk"}

    def pursuit_figures(mode: str) -> dict[str, Any]:
        if reaction is not None and "walk" in reaction[mode]:
            w = reaction[mode]["walk"]
            return {"p50": w["p50"], "p95": w["p95"], "live": True}
        key = "pursuit" if mode == "reflex" else "cycle"
        return {"p50": pursuit[key]["p50"], "p95": pursuit[key]["p95"], "live": False}

    live_pursuit = reaction is not None and "walk" in reaction["reflex"]

    return {
        "reaction_ms": figures("reflex"),
        "fixation_drift_deg": fixation["drift_deg"],
        "pursuit_error_deg": pursuit_figures("reflex"),
        "pursuit_error_in_process_deg": {"p50": pursuit["pursuit"]["p50"], "p95": pursuit["pursuit"]["p95"]},
        "saccade_main_sequence": {k: ours[k] for k in keys},
        "baseline": {  # today's behaviour before this work, measured in the same run
            "what": "fixation off (fixation_tolerance_deg 0); symmetric minimum-jerk saccades (saccade_profile "
            "min_jerk); cycle-only gaze (reasoner.reflex enabled and pursuit off)",
            "reaction_ms": figures("cycle"),
            "fixation_drift_deg": drift_baseline["drift_deg"],
            "pursuit_error_deg": pursuit_figures("cycle"),
            "pursuit_error_in_process_deg": {"p50": pursuit["cycle"]["p50"], "p95": pursuit["cycle"]["p95"]},
            "saccade_main_sequence": {k: baseline[k] for k in keys},
        },
        "targets": {
            "reaction_ms": "p95 <= 300 for a newcomer and a speaker (live, 2 cores)",
            "fixation_drift_deg": "<= 1 over the cycles",
            "pursuit_error_deg": "p95 <= 3 for a person walking at 0.5 m/s at 1.5 m",
            "slope_ms_per_deg": "2-3",
            "intercept_ms": "20-30",
        },
        "how": {
            "reaction_ms": "live: router, memory, reasoner (rules), motion, actuator (sim, states at 200 Hz), "
            "perception and the capture playing simulation/scenarios/behaviour/{newcomer,speaker}.yaml in real time "
            "(rendered before its clock starts, --prerender); onset "
            "(face centre into view / speech start, scenario time on the capture's clock) to the first joint state "
            "moving in the first shift toward the person (within 10 deg)"
            if reaction is not None
            else "not measured (--no-live)",
            "pursuit_error_deg": "live: the same services and capture playing simulation/scenarios/behaviour/walk.yaml "
            "(one person 1.5 m ahead walking sideways at 0.5 m/s, there and back); the angle between the gaze ray of "
            "every joint state (200 Hz) and the rendered face centre at that state's scenario time, from "
            f"{PURSUIT_SETTLE_S:g} s after each walk starts to its end"
            if live_pursuit
            else "not measured live (--no-live or walk not in --onsets); see pursuit_error_in_process_deg",
            "pursuit_error_in_process_deg": "in process: the reflex layer, the motion service's logic and the actuator's "
            f"controller on one fake clock; tracks at 10 Hz, {args.track_latency:g} s late, 1 cm noise; the cycle "
            "decides every 1.5 s, 0.3 s after its window",
        },
        "details": {
            "reaction": reaction,
            "pursuit": pursuit,
            "fixation": fixation,
            "fixation_baseline": drift_baseline,
            "saccades": ours,
            "saccades_baseline": baseline,
        },
        "command": "rgs eval behaviour "
        + " ".join(f"--{k} {getattr(args, k)}" for k in ("cycles", "tolerance", "jitter", "threshold", "seed"))
        + ("" if args.live else " --no-live")
        + (f" --repeats {args.repeats} --onsets {' '.join(args.kinds)}" if args.live else ""),
    }


def cmd_eval_behaviour(args: argparse.Namespace) -> int:
    from common.errors import ConfigError

    if args.cycles < 2:
        raise ConfigError(f"--cycles must be at least 2, got {args.cycles}")
    if not (math.isfinite(args.jitter) and args.jitter >= 0):
        raise ConfigError(f"--jitter must be a distance >= 0 in m, got {args.jitter}")
    if not (math.isfinite(args.tolerance) and 0 < args.tolerance <= 20):
        raise ConfigError(f"--tolerance must be in (0, 20] deg, got {args.tolerance}")
    if not (math.isfinite(args.threshold) and args.threshold > 0):
        raise ConfigError(f"--threshold must be a speed > 0 in deg/s, got {args.threshold}")
    if args.repeats < 1 or args.pursuit_seeds < 1:
        raise ConfigError("--repeats and --pursuit-seeds must be at least 1")
    if not (math.isfinite(args.walk_speed) and 0 < args.walk_speed <= 3):
        raise ConfigError(f"--walk-speed must be in (0, 3] m/s, got {args.walk_speed}")
    if not (math.isfinite(args.walk_distance) and 0.5 <= args.walk_distance <= 5):
        raise ConfigError(f"--walk-distance must be in [0.5, 5] m, got {args.walk_distance}")
    if not (math.isfinite(args.track_latency) and 0 <= args.track_latency <= 1):
        raise ConfigError(f"--track-latency must be in [0, 1] s, got {args.track_latency}")
    result = evaluate(args)
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(result, indent=2) + "\n")
    summary = {k: v for k, v in result.items() if k != "details"}
    if args.json:
        print(json.dumps(summary, indent=2))
    else:
        ms, base = result["saccade_main_sequence"], result["baseline"]["saccade_main_sequence"]
        if result["reaction_ms"] is not None:
            for kind, r in result["reaction_ms"].items():
                b = result["baseline"]["reaction_ms"][kind]
                print(
                    f"reaction to a {kind}: p50 {r['p50']} ms, p95 {r['p95']} ms (cycle only: {b['p50']} / {b['p95']} ms)"
                )
        pe, pb = result["pursuit_error_deg"], result["baseline"]["pursuit_error_deg"]
        print(
            f"pursuit error ({'live' if pe['live'] else 'in process'}): p50 {pe['p50']:.2f} deg, p95 {pe['p95']:.2f} deg (cycle only: {pb['p50']:.1f} / {pb['p95']:.1f})"
        )
        print(
            f"fixation drift over {args.cycles} cycles: {result['fixation_drift_deg']:.3f} deg "
            f"(fixation off: {result['baseline']['fixation_drift_deg']:.2f} deg)\n"
            f"main sequence: {ms['slope_ms_per_deg']:.2f} ms/deg + {ms['intercept_ms']:.1f} ms, "
            f"peak {ms['peak_velocity_deg_s']:.0f} deg/s, amplitude at half time {ms['half_time_share']:.2f} "
            f"(min-jerk: {base['slope_ms_per_deg']:.2f} ms/deg + {base['intercept_ms']:.1f} ms, "
            f"peak {base['peak_velocity_deg_s']:.0f} deg/s, {base['half_time_share']:.2f})\n"
            f"written to {out}"
        )
    return 0


def register(cli: Any) -> None:
    p = cli.add(
        "behaviour",
        "gaze behaviour over time: fixation drift and the executed saccade main sequence, with baselines",
        cmd_eval_behaviour,
        group="eval",
    )
    p.add_argument("--cycles", type=int, default=10, help="cycles on each fixated target")
    p.add_argument("--tolerance", type=float, default=5.0, help="the motion service's fixation tolerance, deg")
    p.add_argument("--jitter", type=float, default=0.01, help="sd of the perceived target point per axis, m")
    p.add_argument("--threshold", type=float, default=30.0, help="eye speed that delimits a saccade, deg/s")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", default=str(DEFAULT_OUT), help=f"JSON file (default {DEFAULT_OUT})")
    p.add_argument("--json", action="store_true", help="also print the figures as JSON")
    p.add_argument("--no-live", dest="live", action="store_false", help="skip the live reaction-time trials")
    p.add_argument(
        "--onsets",
        nargs="+",
        dest="kinds",
        choices=sorted(LIVE_SCENARIOS),
        default=sorted(LIVE_SCENARIOS),
        help="live trials (walk: the pursuit of a walking person)",
    )
    p.add_argument("--repeats", type=int, default=1, help="live trials of each scenario and mode")
    p.add_argument("--fps", type=float, default=15.0, help="frame rate of the rendered scenarios")
    p.add_argument("--start-timeout", type=float, default=120.0, help="seconds for the services to come up")
    p.add_argument("--pursuit-seeds", type=int, default=3, help="runs of the pursuit loop")
    p.add_argument("--walk-speed", type=float, default=0.5, help="speed of the walking person, m/s")
    p.add_argument("--walk-distance", type=float, default=1.5, help="distance of the walking person, m")
    p.add_argument("--track-latency", type=float, default=0.15, help="frame to tracks at the reasoner, s")
