"""``rgs demo``: the whole system end to end on one machine, with a simulated head.

A router and the six services run as separate processes talking over Zenoh, exactly as
``rgs up --profile local`` starts them; the capture node renders a scenario to colour, depth and
speech; a recorder in this process subscribes to what the services say and writes a report:

* ``timeline.jsonl``  one line per cycle: what perception saw, the target and why, the shift, and
  (``between``) the reflex layer's targets and shifts during the cycle;
* ``frames/cycle_NNN.jpg``  the Set-of-Mark image of each cycle, the chosen mark circled;
* ``joints.csv`` / ``joints.png``  the simulated head's joint trajectories;
* ``summary.md``  a table per cycle, the scenario's expectation and whether it was met;
* ``summary.json``  the same per cycle (target, code, joint increments, per-stage latency) for tools;
* ``recording.mcap``  every sample on the bus in channels Foxglove opens (``--no-record``: none);
* ``demo.mp4``  the marked frames with the chosen target and the head's and eyes' pose over time.

``--view`` also serves the Foxglove live view while it runs.

While it runs it prints a line per cycle. It exits non-zero when a service dies (naming it and its
last log line), when no scene or no shift arrives, or when the scenario's expectation is not met;
a scenario with speech needs a speech engine, checked before anything starts.
"""

from __future__ import annotations

import argparse
import csv
import json
import logging
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from common.config import BusConfig
from common.errors import RgsError
from common.messages import BETWEEN_CYCLES, GazeShift, GazeTarget, JointState, SceneObservation
from simulation import DEMO_SCENARIO

log = logging.getLogger(__name__)
ORDER = ("memory", "reasoner", "motion", "actuator", "perception")
DEFAULT_SCENARIO = DEMO_SCENARIO


@dataclass
class Recording:
    """What the recorder heard, keyed by cycle (thread-safe appends from Zenoh callbacks)."""

    scenes: dict[int, SceneObservation] = field(default_factory=dict)
    targets: dict[int, GazeTarget] = field(default_factory=dict)
    shifts: dict[int, GazeShift] = field(default_factory=dict)
    joints: list[JointState] = field(default_factory=list)
    arrived_ns: dict[tuple[str, int], int] = field(default_factory=dict)  # (kind, cycle) -> wall clock at arrival
    between: list[Any] = field(default_factory=list)  # the reflex layer's targets and shifts
    lock: threading.Lock = field(default_factory=threading.Lock)

    def add(self, message: Any, _key: str) -> None:
        with self.lock:
            if isinstance(message, (GazeTarget, GazeShift)) and message.source in BETWEEN_CYCLES:
                self.between.append(message)  # between cycles: not a cycle's decision nor its shift
                return
            if isinstance(message, (SceneObservation, GazeTarget)):
                self.arrived_ns[(message.kind, message.cycle)] = time.time_ns()
            if isinstance(message, SceneObservation):
                self.scenes[message.cycle] = message
            elif isinstance(message, GazeTarget):
                self.targets[message.cycle] = message
            elif isinstance(message, GazeShift):
                self.shifts[message.cycle] = message
            elif isinstance(message, JointState):
                self.joints.append(message)


def last_log_line(path: Path) -> str:
    """The last non-empty line of a log file ('' when there is none)."""
    try:
        with path.open("rb") as f:
            f.seek(max(0, f.seek(0, 2) - 8192))
            lines = [ln.strip() for ln in f.read().decode(errors="replace").splitlines() if ln.strip()]
    except OSError:
        return ""
    return lines[-1][:300] if lines else ""


def service_command(
    name: str, endpoint: str, robot: str, extra: list[str] | tuple[str, ...] = (), log_level: str | None = None
) -> list[str]:
    """``rgs run <name>`` as a child process on the router at ``endpoint``, keys of ``robot``."""
    cmd = [sys.executable, "-m", "services", "run", name, f"--connect={endpoint}", f"--robot={robot}", *extra]
    return cmd + (["--log-level", log_level] if log_level else [])


def _service_command(name: str, endpoint: str, args: argparse.Namespace, out: Path) -> list[str]:
    extra = {
        "memory": ["--log-path", str(out / "memory.log")],
        # a state per control tick (the throttle never holds one back): the first goal of a shift is timed
        "actuator": ["--backend", "sim", "--state-rate-hz", "1000"],
        "reasoner": ["--cycle-s", f"{args.cycle_s:g}"],
        "motion": ["--seed", str(args.seed)],
        "perception": ["--cycle-s", f"{args.cycle_s:g}"],
        "capture": [
            "--source",
            "scenario",
            "--scenario",
            str(getattr(args, "scenario_file", None) or args.scenario),
            "--seed",
            str(args.seed),
            "--realtime",
            "--wait-subscribers",
            "30",
            *(["--prerender"] if getattr(args, "prerender", False) else []),
        ],
    }[name]
    return service_command(name, endpoint, args.robot or "head", extra, args.log_level)


def start_logged(cmd: list[str], log_file: Path) -> subprocess.Popen:
    """Start a child with its stdout and stderr going to ``log_file``."""
    with log_file.open("w") as handle:  # the child keeps its own copy of the descriptor
        return subprocess.Popen(cmd, stdout=handle, stderr=subprocess.STDOUT)


def check_running(procs: dict[str, subprocess.Popen], logs: Path, may_end: tuple[str, ...] = ()) -> None:
    """RgsError naming the first child that has exited, with its last log line (``may_end``: those
    allowed to end with 0)."""
    for name, proc in procs.items():
        code = proc.poll()
        if code is not None and not (name in may_end and code == 0):
            log_file = logs / (name + ".log")
            last = last_log_line(log_file)
            said = f"; its last log line: {last}" if last else ""
            raise RgsError(f"{name} exited with code {code}{said} (see {log_file})")


def wait_for_services(
    node: Any, procs: dict[str, subprocess.Popen], names: tuple[str, ...], timeout_s: float, logs: Path
) -> None:
    """Until each of ``names`` has its liveliness token; RgsError naming the one that exits or
    does not come up in ``timeout_s``."""
    from common.bus import wait_for_service

    deadline = time.monotonic() + timeout_s
    for name in names:
        while not wait_for_service(node.session, node.keys, name, 0.5):
            check_running(procs, logs)
            if time.monotonic() > deadline:
                raise RgsError(f"{name} did not come up in {timeout_s} s (see {logs / (name + '.log')})")


def with_cycles(scenario: Any, cycles: int | None) -> Any:
    """The scenario run for ``cycles`` cycles (events past the last one dropped; the expectation
    dropped when its t0 is past it)."""
    if not cycles or cycles == scenario.cycles:
        return scenario
    events = [ev for ev in scenario.events if ev.cycle < cycles]
    expect = scenario.expect if scenario.expect is not None and scenario.expect.t0 < cycles else None
    return type(scenario).model_validate(
        {**scenario.model_dump(), "cycles": cycles, "events": [e.model_dump() for e in events], "expect": expect}
    )


def check_speech_engine(scenario: Any) -> None:
    """MissingDependency before anything starts when the scenario speaks and no engine can."""
    if any(ev.action == "speak" for ev in scenario.events):
        from simulation.render.voice import require_engine

        require_engine()


def run_demo(args: argparse.Namespace) -> int:
    import yaml

    from common.bus import free_local_endpoint, open_node
    from common.process import start_child, stop_all
    from common.scenario import load_scenario

    if args.cycles is not None and args.cycles < 1:
        raise RgsError(f"--cycles must be at least 1, got {args.cycles}")
    full = load_scenario(args.scenario)
    scenario = with_cycles(full, args.cycles)
    check_speech_engine(scenario)
    out = Path(args.out)
    logs = out / "logs"
    logs.mkdir(parents=True, exist_ok=True)
    scenario_file = out / "scenario.yaml"
    scenario_file.write_text(yaml.safe_dump(scenario.model_dump(mode="json"), sort_keys=False))
    args.scenario_file, args.cycle_s = scenario_file, scenario.cycle_s
    endpoint = args.listen[0] if args.listen else free_local_endpoint()
    robot = args.robot or "head"
    procs: dict[str, subprocess.Popen] = {}
    record = Recording()
    live = LiveLines(record)
    died: str | None = None
    recorder = None
    print(f"[demo] scenario {scenario.name!r}: {scenario.cycles} cycles of {scenario.cycle_s} s", flush=True)
    try:
        procs["router"] = start_child(
            [sys.executable, "-m", "services", "router", f"--listen={endpoint}"], "listening on"
        )
        print(f"[demo] router on {endpoint}: rgs echo --connect {endpoint} 'rgs/{robot}/gaze/**'", flush=True)
        recorder = _start_recorder(args, robot, endpoint, out)
        with open_node(BusConfig(robot=robot, connect=[endpoint]), "demo-recorder") as node:
            for topic, kind in (
                ("scene", SceneObservation),
                ("target", GazeTarget),
                ("shift", GazeShift),
                ("joint_state", JointState),
            ):
                node.subscribe(topic, kind, record.add)
            for name in ORDER:
                procs[name] = start_logged(_service_command(name, endpoint, args, out), logs / f"{name}.log")
            try:
                wait_for_services(node, procs, ORDER, args.start_timeout, logs)
                print("[demo] services up: " + ", ".join(ORDER), flush=True)
                procs["capture"] = start_logged(_service_command("capture", endpoint, args, out), logs / "capture.log")

                def check() -> None:
                    live.poll()
                    check_running(procs, logs, may_end=("capture",))

                if getattr(args, "prerender", False):  # the scenario's clock starts once every frame is rendered
                    from services.system_live import wait_for_first_scene

                    wait_for_first_scene(procs["capture"], record, args.start_timeout, check)
                wait_for_end(
                    procs["capture"],
                    record,
                    scenario.cycles,
                    scenario.cycles * scenario.cycle_s + args.grace,
                    quiet_s=scenario.cycle_s + 2.0,
                    check=check,
                )
                time.sleep(0.3)  # the last shift's first joint states
                check_running(procs, logs, may_end=("capture",))
            except RgsError as exc:
                died = str(exc)
            live.poll(final=True)
    finally:
        if recorder is not None:
            _stop_recorder(recorder, out)
        stop_all(procs)
    met = write_report(out, scenario, record, full.expect)
    failures = [died] if died else []
    if not record.scenes:
        failures.append("no scene arrived (see logs/capture.log and logs/perception.log)")
    elif not record.shifts:
        failures.append("no gaze shift arrived (see logs/reasoner.log and logs/motion.log)")
    if met is False:
        failures.append("the scenario's expectation is not met")
    if record.scenes and len(record.targets) < scenario.cycles:
        last = record.scenes[max(record.scenes)]
        lag_s = (last.stamp_ns - last.window_end_ns) / 1e9 if last.window_end_ns else float("nan")
        print(
            f"[demo] note: {len(record.targets)} of {scenario.cycles} cycles came in time ({missing_cycles(record)}); "
            f"perception published its last scene {lag_s:.1f} s after that window closed "
            "(a loaded machine; --grace S waits longer)",
            file=sys.stderr,
            flush=True,
        )
    for failure in failures:
        print(f"[demo] FAILED: {failure}", file=sys.stderr, flush=True)
    return 1 if failures else 0


def missing_cycles(record: Recording) -> str:
    """Which cycles up to the last scene lack a scene or a target (``no scene: 2; no target: 1``)."""
    with record.lock:
        last = max(record.scenes, default=-1)
        no_scene = [c for c in range(last + 1) if c not in record.scenes]
        no_target = [c for c in sorted(record.scenes) if c not in record.targets]
    parts = [
        f"{what}: {', '.join(map(str, cycles))}"
        for what, cycles in (("no scene", no_scene), ("no target", no_target))
        if cycles
    ]
    return "; ".join(parts) or f"none missing up to cycle {last}"


class LiveLines:
    """One printed line per cycle once its target has come (and its shift and first joint goal,
    or a moment after the target)."""

    def __init__(self, record: Recording, wait_s: float = 0.5) -> None:
        self.record, self.wait_s = record, wait_s
        self.printed: set[int] = set()

    def poll(self, final: bool = False) -> None:
        now = time.time_ns()
        with self.record.lock:
            cycles = sorted(set(self.record.targets) - self.printed)
        for cycle in cycles:
            row = cycle_row(cycle, self.record)
            arrived = self.record.arrived_ns.get(("GazeTarget", cycle), now)
            complete = row["latency_ms"]["actuator"] is not None or row["target"]["source"] == "hold"
            if final or complete or now - arrived > self.wait_s * 1e9:
                self.printed.add(cycle)
                print("[demo] " + live_line(row), flush=True)


def live_line(row: dict[str, Any]) -> str:
    """``cycle 3: saw ... -> [2] red cup (object, rules) code 5 | perception 80 ms, ...``."""
    t = row["target"]
    lat = " ".join(f"{k} {v:.0f}" for k, v in row["latency_ms"].items() if v is not None)
    seen = row.get("seen") or "nothing"
    return (
        f"cycle {row['cycle']}: saw {seen} -> [{t['mark']}] {t['label'] or '-'} ({t['category'] or '-'}, "
        f"{t['source']}) code {row['code'] if row['code'] is not None else '-'} | ms: {lat or '-'}"
    )


def _ms(a_ns: int | None, b_ns: int | None) -> float | None:
    return None if a_ns is None or b_ns is None or not a_ns or not b_ns else round((b_ns - a_ns) / 1e6, 1)


def first_goal_ns(joints: list[JointState], after_ns: int, cycle: int | None = None) -> int | None:
    """Stamp of the actuator's first joint state of a shift begun after ``after_ns``: the state it
    publishes right after writing that tick's servo goals. States that name the cycle they execute
    give it for ``cycle`` exactly; from an actuator whose states carry no cycle, the first shift
    state after ``after_ns``, and None when the head was still moving from the shift before (then
    the new shift's first goal cannot be told apart). None when no such state came."""
    if cycle is not None and any(s.cycle is not None for s in joints):
        return next(
            (s.stamp_ns for s in joints if s.stamp_ns >= after_ns and s.mode == "shift" and s.cycle == cycle), None
        )
    before: JointState | None = None
    for state in joints:
        if state.stamp_ns < after_ns:
            before = state
            continue
        if state.mode == "shift":
            return None if before is not None and before.mode == "shift" else state.stamp_ns
        before = state
    return None


def cycle_row(cycle: int, record: Recording) -> dict[str, Any]:
    """One cycle of ``summary.json``: what was seen, the target, the shift and the stage latencies
    (each from the stamp of the stage before; perception from the window's end)."""
    with record.lock:
        scene, target, shift = record.scenes.get(cycle), record.targets.get(cycle), record.shifts.get(cycle)
        joints = sorted(record.joints, key=lambda j: j.stamp_ns)
    goal = first_goal_ns(joints, shift.stamp_ns, shift.cycle) if shift is not None else None
    window_end = scene.window_end_ns if scene is not None else None
    latency = {
        "perception": _ms(window_end, scene.stamp_ns if scene else None),
        "reasoner": _ms(scene.stamp_ns if scene else None, target.stamp_ns if target else None),
        "motion": _ms(target.stamp_ns if target else None, shift.stamp_ns if shift else None),
        "actuator": _ms(shift.stamp_ns if shift else None, goal),
        "end_to_end": _ms(window_end, goal),
    }
    seen = None
    if scene is not None:
        things = ", ".join(f"[{c.mark}] {c.label or c.category}" for c in scene.candidates) or "nothing"
        events = ", ".join(f"{e.type} {e.actor}" + (f" '{e.text}'" if e.text else "") for e in scene.events)
        seen = things + (f"; {events}" if events else "")
    return {
        "cycle": cycle,
        "seen": seen,
        "target": {
            "mark": target.mark if target else None,
            "label": target.label if target else None,
            "category": target.category if target else None,
            "source": target.source if target else None,
            "reason": target.reason if target else None,
            "point_3d": list(target.point_3d) if target and target.point_3d is not None else None,
        },
        "code": shift.code if shift else None,
        "d_eye": list(shift.d_eye.as_tuple()) if shift else None,
        "d_head": list(shift.d_head.as_tuple()) if shift else None,
        "latency_ms": latency,
    }


def wait_for_end(
    capture: subprocess.Popen,
    record: Recording,
    cycles: int,
    timeout_s: float,
    quiet_s: float,
    check: Callable[[], None] | None = None,
) -> bool:
    """Until every cycle has its target (True), or the capture has ended and nothing new came for
    ``quiet_s`` (the last window still closes and is reasoned about), or the timeout (False);
    ``check`` is called on every poll (it raises to stop the wait)."""
    deadline = time.monotonic() + timeout_s
    last_count, last_change = -1, time.monotonic()
    while time.monotonic() < deadline:
        if check is not None:
            check()
        with record.lock:
            count = len(record.scenes) + len(record.targets) + len(record.shifts)
            if len(record.targets) >= cycles:
                return True
        if count != last_count:
            last_count, last_change = count, time.monotonic()
        elif capture.poll() is not None and time.monotonic() - last_change > quiet_s:
            return False
        time.sleep(0.1)
    log.warning("timed out after %.0f s", timeout_s)
    return False


# --------------------------------------------------------------------------- report


def _frame(out: Path, scene: SceneObservation, target: GazeTarget | None) -> str | None:
    import cv2

    if not scene.image:
        return None
    image = cv2.imdecode(np.frombuffer(scene.image, np.uint8), cv2.IMREAD_COLOR)
    if image is None:
        return None
    if target is not None and target.point_2d is not None:
        u, v = (int(round(x)) for x in target.point_2d)
        cv2.circle(image, (u, v), 28, (0, 0, 255), 3)
        cv2.putText(
            image,
            f"gaze: [{target.mark}] {target.label} ({target.source})",
            (10, image.shape[0] - 12),
            cv2.FONT_HERSHEY_SIMPLEX,
            0.6,
            (0, 0, 255),
            2,
        )
    path = out / "frames" / f"cycle_{scene.cycle:03d}.jpg"
    path.parent.mkdir(exist_ok=True)
    cv2.imwrite(str(path), image)
    return str(path.relative_to(out))


def _timeline_row(cycle: int, record: Recording, out: Path) -> dict[str, Any]:
    scene, target, shift = record.scenes.get(cycle), record.targets.get(cycle), record.shifts.get(cycle)
    row: dict[str, Any] = {"cycle": cycle}
    if scene is not None:
        row["description"] = scene.description
        row["frame"] = _frame(out, scene, target)
    if target is not None:
        row["target"] = {
            "mark": target.mark,
            "track": target.track_id,
            "label": target.label,
            "regularity": target.regularity,
            "source": target.source,
            "reason": target.reason,
            "point_3d": target.point_3d,
        }
    if shift is not None:
        row["shift"] = {
            "code": shift.code,
            "eye_final": shift.eye_final.as_tuple(),
            "head_final": shift.head_final.as_tuple(),
            "latency_s": shift.latency_s,
        }
    between = [_between(m) for m in record.between if m.cycle == cycle]
    if between:
        row["between"] = between
    return row


def _between(message: GazeTarget | GazeShift) -> dict[str, Any]:
    """A reflex layer's target or shift of a cycle, for its timeline row."""
    if isinstance(message, GazeTarget):
        return {"kind": "target", "source": message.source, "mark": message.mark, "track": message.track_id}
    return {"kind": "shift", "source": message.source, "code": message.code, "pursuit": message.pursuit}


def _plot_joints(out: Path, joints: list[JointState], cycle_s: float) -> None:
    import math

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    if not joints:
        return
    t0 = joints[0].stamp_ns
    t = [(j.stamp_ns - t0) / 1e9 for j in joints]
    fig, (ax_yaw, ax_pitch) = plt.subplots(2, 1, figsize=(10, 6), sharex=True)
    ax_yaw.plot(t, [math.degrees(j.eye.yaw) for j in joints], label="eye yaw")
    ax_yaw.plot(t, [math.degrees(j.head.yaw) for j in joints], label="head yaw")
    ax_yaw.plot(t, [math.degrees(j.eye.yaw + j.head.yaw) for j in joints], "--", label="eye + head yaw")
    ax_pitch.plot(t, [math.degrees(j.eye.pitch) for j in joints], label="eye pitch")
    ax_pitch.plot(t, [math.degrees(j.head.pitch) for j in joints], label="head pitch")
    for ax, name in ((ax_yaw, "yaw (deg, left +)"), (ax_pitch, "pitch (deg, down +)")):
        ax.set_ylabel(name)
        ax.grid(alpha=0.3)
        ax.legend(loc="upper right", fontsize=8)
    ax_pitch.set_xlabel("time (s)")
    fig.suptitle(f"simulated head joints (cycle {cycle_s} s)")
    fig.tight_layout()
    fig.savefig(out / "joints.png", dpi=100)
    plt.close(fig)


def _expectation(
    scenario: Any, record: Recording, expect: Any = None, tolerance_m: float = 0.25
) -> tuple[bool | None, str]:
    """Whether the expected entity was chosen at t0+1 or t0+2 (the paper's scoring), and the verdict
    line; None when the scenario states none or the run has no cycle t0+1 (``expect``: the full
    scenario's expectation, when the run was cut short).

    Perception's track ids are its own, so a chosen target counts when its 3-D point lies
    within ``tolerance_m`` of the expected entity's scenario position."""
    expect = expect if expect is not None else scenario.expect
    if expect is None:
        return None, "The scenario states no expectation."
    t0, want = expect.t0, expect.target
    if scenario.cycles <= t0 + 1:
        return None, f"Expectation not checked: `{want}` is expected at cycle {t0 + 1} or {t0 + 2}, past the run."
    where = np.asarray(scenario.position_of(want))
    parts, met = [], False
    for cycle in (t0 + 1, t0 + 2):
        if cycle >= scenario.cycles:
            continue
        target = record.targets.get(cycle)
        if target is None or target.point_3d is None:
            parts.append(f"cycle {cycle}: no 3-D target")
            continue
        off = float(np.linalg.norm(np.asarray(target.point_3d) - where))
        met |= off <= tolerance_m
        parts.append(f"cycle {cycle}: [{target.mark}] {target.label or target.track_id}, {off:.2f} m from `{want}`")
    verdict = "MET" if met else "NOT MET"
    return met, (
        f"Expectation {verdict}: `{want}` at cycle {t0 + 1} or {t0 + 2} (within {tolerance_m} m); "
        + "; ".join(parts)
        + "."
    )


def write_report(out: Path, scenario: Any, record: Recording, expect: Any = None) -> bool | None:
    """Every file of the report; whether the expectation was met (None: not stated or not checked)."""
    cycles = sorted(set(record.scenes) | set(record.targets))
    rows = [_timeline_row(c, record, out) for c in cycles]
    with (out / "timeline.jsonl").open("w") as f:
        for row in rows:
            f.write(json.dumps(row) + "\n")
    with (out / "joints.csv").open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["t_s", "eye_yaw", "eye_pitch", "head_yaw", "head_pitch", "head_roll", "mode"])
        t0 = record.joints[0].stamp_ns if record.joints else 0
        for j in record.joints:
            w.writerow(
                [
                    f"{(j.stamp_ns - t0) / 1e9:.3f}",
                    *(f"{v:.5f}" for v in (*j.eye.as_tuple(), *j.head.as_tuple())),
                    j.mode,
                ]
            )
    _plot_joints(out, record.joints, scenario.cycle_s)
    lines = [
        f"# RGS demo: {scenario.name}",
        "",
        scenario.description or "",
        "",
        "| cycle | perception saw | target | source | why | code |",
        "|---|---|---|---|---|---|",
    ]
    for row in rows:
        seen = (row.get("description") or "").splitlines()[1:]
        tgt = row.get("target") or {}
        lines.append(
            f"| {row['cycle']} | {'<br>'.join(seen)} | [{tgt.get('mark')}] {tgt.get('label', '')} | "
            f"{tgt.get('source', '')} | {tgt.get('reason', '')} | {(row.get('shift') or {}).get('code', '')} |"
        )
    met, verdict = _expectation(scenario, record, expect)
    lines += ["", verdict, ""]
    (out / "summary.md").write_text("\n".join(lines))
    summary = {
        "scenario": scenario.name,
        "expectation_met": met,
        "expectation": verdict,
        "scenes": len(record.scenes),
        "targets": len(record.targets),
        "shifts": len(record.shifts),
        "cycles": [cycle_row(c, record) for c in sorted(record.targets)],
    }
    (out / "summary.json").write_text(json.dumps(summary, indent=1) + "\n")
    print(
        f"[demo] {len(record.scenes)} scenes, {len(record.targets)} gaze targets, {len(record.shifts)} shifts, "
        f"{len(record.joints)} joint states",
        flush=True,
    )
    print(f"[demo] {verdict}", flush=True)
    print(
        f"[demo] output written to {out.resolve()}/ (summary.md, summary.json, timeline.jsonl, frames/, joints.png, "
        "logs/)",
        flush=True,
    )
    return met


def _start_recorder(args: argparse.Namespace, robot: str, endpoint: str, out: Path) -> Any:
    """``recording.mcap`` of everything on the bus (and the Foxglove live view with ``--view``)."""
    if args.no_record and args.view is None:
        return None
    from services.recorder.record import start_recording

    path = None if args.no_record else out / "recording.mcap"
    handle = start_recording(BusConfig(robot=robot, connect=[endpoint]), path, port=args.view)
    if args.view is not None:
        print(f"[demo] live view: open Foxglove, connect to ws://localhost:{handle.port}", flush=True)
    return handle


def _stop_recorder(handle: Any, out: Path) -> None:
    """Close the recording and draw ``demo.mp4`` from it; a failure here is told, not fatal."""
    from services.recorder.video import write_demo_video

    try:
        handle.stop()
        recording = out / "recording.mcap"
        if recording.exists():
            video = write_demo_video(recording, out / "demo.mp4")
            print(f"[demo] wrote {recording} and {out / 'demo.mp4'} ({video.get('frames', '?')} frames)", flush=True)
    except RgsError as exc:
        print(f"[demo] note: no recording or video: {exc}", file=sys.stderr, flush=True)


def register(cli: Any) -> None:
    p = cli.add("demo", "run the whole system on a rendered scenario with a simulated head", run_demo)
    p.add_argument("--scenario", default=str(DEFAULT_SCENARIO), help="scenario YAML (default: the bundled demo scene)")
    p.add_argument("--out", default="out/demo", help="output folder (default out/demo)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--no-record", action="store_true", help="write no recording.mcap and no demo.mp4")
    p.add_argument(
        "--view",
        type=int,
        nargs="?",
        const=8765,
        default=None,
        metavar="PORT",
        help="serve the Foxglove live view on ws://localhost:PORT while it runs (default port 8765)",
    )
    p.add_argument("--start-timeout", type=float, default=90.0, help="seconds to wait for each service")
    p.add_argument("--grace", type=float, default=20.0, help="seconds past the scenario's length before giving up")
    p.add_argument(
        "--prerender",
        action="store_true",
        help="render every frame before the scenario's clock starts (a slow machine's cores then go to the"
        " services, as beside a camera; memory: about 1.5 MB a frame)",
    )
    p.add_argument(
        "--cycles",
        type=int,
        default=None,
        metavar="N",
        help="run N cycles instead of the scenario's (default: its own)",
    )
