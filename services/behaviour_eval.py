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

Reaction time and pursuit are not measured here (their keys are null).
"""

from __future__ import annotations

import argparse
import json
import logging
import math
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


# --------------------------------------------------------------------------- command


def evaluate(args: argparse.Namespace) -> dict[str, Any]:
    if logging.getLogger().getEffectiveLevel() > logging.DEBUG:  # one line per cycle and rig is noise here
        for name in ("services.motion", "services.actuator"):
            logging.getLogger(name).setLevel(logging.WARNING)
    fixation = fixation_drift(cycles=args.cycles, tolerance_deg=args.tolerance, seed=args.seed, jitter_m=args.jitter)
    drift_baseline = fixation_drift(cycles=args.cycles, tolerance_deg=0.0, seed=args.seed, jitter_m=args.jitter)
    ours = main_sequence("main_sequence", threshold_deg_s=args.threshold)
    baseline = main_sequence("min_jerk", threshold_deg_s=args.threshold)
    keys = ("slope_ms_per_deg", "intercept_ms", "peak_velocity_deg_s", "half_time_share")
    return {
        "fixation_drift_deg": fixation["drift_deg"],
        "saccade_main_sequence": {k: ours[k] for k in keys},
        "baseline": {  # today's behaviour before this work, measured in the same run
            "what": "fixation off (fixation_tolerance_deg 0); symmetric minimum-jerk saccades (saccade_profile min_jerk)",
            "fixation_drift_deg": drift_baseline["drift_deg"],
            "saccade_main_sequence": {k: baseline[k] for k in keys},
        },
        "targets": {
            "fixation_drift_deg": "<= 1 over the cycles",
            "slope_ms_per_deg": "2-3",
            "intercept_ms": "20-30",
        },
        "reaction_time_s": None,
        "pursuit": None,
        "note": "reaction time and pursuit are not measured by this command",
        "details": {
            "fixation": fixation,
            "fixation_baseline": drift_baseline,
            "saccades": ours,
            "saccades_baseline": baseline,
        },
        "command": "rgs eval behaviour "
        + " ".join(f"--{k} {getattr(args, k)}" for k in ("cycles", "tolerance", "jitter", "threshold", "seed")),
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
    result = evaluate(args)
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(result, indent=2) + "\n")
    summary = {k: v for k, v in result.items() if k != "details"}
    if args.json:
        print(json.dumps(summary, indent=2))
    else:
        ms, base = result["saccade_main_sequence"], result["baseline"]["saccade_main_sequence"]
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
