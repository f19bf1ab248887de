"""``rgs eval system --live``: Table I with the real processes, in real time.

A router runs for the whole evaluation; for each scenario the memory (no log), reasoner and
perception services start as processes on fresh keys (``rgs/eval<N>/...``, so no message and
no liveliness token of an earlier trial reaches this one), and once they are up the capture
service plays the scenario in real time (``rgs run capture --source scenario --scenario F
--realtime --prerender``), exactly as ``rgs demo`` runs the system (its helpers start and watch
the children). By default the capture renders every frame before the scenario's clock starts
and then plays them back paced in real time, as a camera that costs the host nothing (rendering
takes about a core at 15 fps on its own); ``--render-realtime`` renders each frame as it is
played, the renderer then competing with the services for the cores (the JSON's
``capture_render`` says which). This process subscribes to perception/scene and gaze/target and waits for nothing
beyond the cycle: the services run as they would on the robot, perception sampling frames it
cannot keep up with. When every cycle has its target (or the capture has ended and nothing
more comes) the services are stopped, so nothing of one trial's memory, reasoner or
perception state reaches the next.

Scoring is the offline mode's: each scene names its final colour frame (``frame_index``); the
renderer is deterministic, so that frame's instance labels are rendered again here, after the
services stopped, with the same scenario, seed and frame rate, and a chosen track is named by
the entity under it. A scene counts for the scenario cycle that holds the middle of its window
on the capture's clock (``align``); a cycle without a target counts as nothing chosen. A service that dies or
never comes up fails the run (RgsError naming it, exit code 2), as does a trial without scenes.

Latencies per scene (ms): ``window_to_scene`` (perception's own figure: the window's end in
sensor time to publication), ``scene_received`` and ``target_received`` (the window's end to
their arrival here, on the same host's clock: what the robot's next stage sees),
``sensor_lag`` (their difference: how far the rendered sensor stream ran behind its own
stamps), ``close`` (building the scene at the window's end), ``prepare`` (its image side,
before the end when perception had the time), ``final_age`` (how long before the window's end
its final frame was taken), ``reasoner`` (scene to target inside the reasoner); with the
inputs perception skipped (``skipped_color``, ``skipped_depth``, ``dropped_audio``), the frames
it took and sampled, and the cores each service used.
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from common.benchmark import percentiles
from common.errors import RgsError
from common.process import cpu_seconds

log = logging.getLogger(__name__)
SERVICES = ("memory", "reasoner", "perception")
STAGES = (
    "window_to_scene",
    "scene_received",
    "target_received",
    "sensor_lag",
    "close",
    "prepare",
    "final_age",
    "reasoner",
    "speech_asr_wait",
)
COUNTS = ("skipped_color", "skipped_depth", "dropped_audio", "frames_received", "frames_sampled")


def relabel(scenario: Any, scenes: list[Any], fps: float, seed: int, seconds: float) -> Any:
    """A ScenarioRun of the live scenes, with the instance labels of each scene's final frame
    rendered again (the renderer is deterministic in the scenario, seed and frame rate)."""
    from services.perception.evaluate import ScenarioRun
    from simulation.render import RenderSettings, ScenarioRenderer

    renderer = ScenarioRenderer(scenario, settings=RenderSettings(fps=fps, seed=seed))
    labels = {}
    for scene in scenes:
        if scene.frame_index is not None and scene.frame_index < renderer.n_frames:
            labels[scene.cycle] = renderer.frame(scene.frame_index).labels
        else:
            log.warning(
                "%s cycle %d names no final frame: its tracks are named from other cycles", scenario.name, scene.cycle
            )
    return ScenarioRun(scenario, scenes, labels, renderer.label_ids, renderer.speech, seconds)


def align(scenes: list[Any], scenario: Any, fps: float) -> dict[int, int]:
    """Scenario cycle -> perception cycle of the scene whose window's middle lies in it, on the
    capture's clock (its origin: a scene's final frame stamp, window end minus ``final_age``,
    minus the frame's index over the frame rate). Perception numbers its windows itself; after
    a stalled sensor its windows may no longer be the scenario's cycles one for one."""
    origins = [
        s.window_end_ns - round(s.timings_ms["final_age"] * 1e6) - round(s.frame_index * 1e9 / fps)
        for s in scenes
        if s.frame_index is not None and "final_age" in s.timings_ms
    ]
    if not origins:
        return {s.cycle: s.cycle for s in scenes if s.cycle < scenario.cycles}
    origin = float(np.median(origins))
    out: dict[int, int] = {}
    for s in scenes:
        slot = int(((s.window_start_ns + s.window_end_ns) / 2 - origin) // (scenario.cycle_s * 1e9))
        if 0 <= slot < scenario.cycles and slot not in out:
            out[slot] = s.cycle
    return out


def scene_stages(record: Any, aligned: dict[int, int], cycles: int) -> list[dict[str, Any]]:
    """Per scenario cycle: the latencies (ms) and input counts of its scene and target."""
    rows = []
    for cycle in range(cycles):
        own = aligned.get(cycle)
        scene, target = record.scenes.get(own), record.targets.get(own)
        row: dict[str, Any] = {
            "cycle": cycle,
            "perception_cycle": own,
            "scene": scene is not None,
            "target": target is not None,
        }
        if scene is not None:
            t = scene.timings_ms
            end = scene.window_end_ns
            row |= {k: t[k] for k in ("window_to_scene", "close", "prepare", "final_age", "speech_asr_wait") if k in t}
            row |= {k: t[k] for k in COUNTS if k in t}
            row["timings_ms"] = dict(t)
            arrived = record.arrived_ns.get(("SceneObservation", own))
            if arrived is not None:
                row["scene_received"] = round((arrived - end) / 1e6, 1)
                if "window_to_scene" in row:  # how far the sensor stream ran behind the wall clock
                    row["sensor_lag"] = round(row["scene_received"] - row["window_to_scene"], 1)
            arrived = record.arrived_ns.get(("GazeTarget", own))
            if target is not None and arrived is not None:
                row["target_received"] = round((arrived - end) / 1e6, 1)
                row["reasoner"] = round(1e3 * target.latency_s, 1)
        rows.append(row)
    return rows


def wait_for_first_scene(capture: Any, record: Any, timeout_s: float, check: Any) -> None:
    """Until the first scene arrives (``check`` on every poll), the capture ends without one, or
    ``timeout_s`` passes (then the trial goes on and finds what there is)."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        check()
        with record.lock:
            if record.scenes:
                return
        if capture.poll() is not None:
            return
        time.sleep(0.05)
    log.warning("no scene %.0f s after the capture started", timeout_s)


def run_live_trial(
    session: Any, endpoint: str, scenario: Any, n: int, args: argparse.Namespace, out: Path, fps: float
) -> tuple[Any, dict[str, Any], Any]:
    """One scenario through the real services: (Trial, details, per-cue tallies)."""
    from common.bus import open_node
    from common.config import BusConfig
    from common.messages import GazeTarget, SceneObservation
    from common.process import stop_all
    from services.demo import Recording, check_running, service_command, start_logged, wait_for_end, wait_for_services
    from services.perception.evaluate import score
    from services.system_eval import chosen_entities, cue_rates, make_trial

    robot = f"eval{n}"
    folder = out / f"{n:02d}-{scenario.name}"
    logs = folder / "logs"
    logs.mkdir(parents=True, exist_ok=True)
    scenario_file = folder / "scenario.yaml"
    scenario_file.write_text(yaml.safe_dump(scenario.model_dump(mode="json"), sort_keys=False))
    config = ["--config", args.config] if getattr(args, "config", None) else []
    extra = {
        "memory": ["--no-log"],
        "reasoner": ["--backend", args.reasoner],
        "perception": [],
        "capture": [
            *("--source", "scenario", "--scenario", str(scenario_file), "--seed", str(args.seed)),
            *("--fps", f"{fps:g}", "--realtime", "--wait-subscribers", "30"),
            *(() if getattr(args, "render_realtime", False) else ("--prerender",)),
        ],
    }
    level = getattr(args, "log_level", None)

    def command(name: str) -> list[str]:
        return service_command(name, endpoint, robot, config + extra[name], level)

    record = Recording()
    procs: dict[str, Any] = {}
    started = time.monotonic()
    try:
        with open_node(BusConfig(robot=robot, connect=[endpoint]), "system-eval", session=session) as node:
            node.subscribe("scene", SceneObservation, record.add)
            node.subscribe("target", GazeTarget, record.add)
            for name in SERVICES:
                procs[name] = start_logged(command(name), logs / f"{name}.log")
            wait_for_services(node, procs, SERVICES, args.start_timeout, logs)
            up_s = time.monotonic() - started
            procs["capture"] = start_logged(command("capture"), logs / "capture.log")
            cpu: dict[str, float] = {}

            def check() -> None:
                if node.stopped:
                    raise RgsError("interrupted")
                check_running(procs, logs, may_end=("capture",))
                for name, proc in procs.items():  # the last reading before a process ends
                    cpu[name] = cpu_seconds(proc.pid) or cpu.get(name, 0.0)

            # the scenario's clock starts once the capture has started playing (after rendering
            # every frame ahead, by default): from the first scene on, cores and time are counted
            wait_for_first_scene(procs["capture"], record, args.start_timeout, check)
            playing = time.monotonic()
            cpu0 = {name: cpu_seconds(proc.pid) or 0.0 for name, proc in procs.items()}
            complete = wait_for_end(
                procs["capture"],
                record,
                scenario.cycles,
                scenario.cycles * scenario.cycle_s + args.grace,
                quiet_s=scenario.cycle_s + 2.0,
                check=check,
            )
            check_running({"capture": procs["capture"]}, logs, may_end=("capture",))
            live_s = max(time.monotonic() - playing, 1e-3)
    except RgsError as exc:
        raise RgsError(f"{scenario.name}: {exc}") from None
    finally:
        stop_all(procs)
    run_s = time.monotonic() - started
    for name, proc in procs.items():
        if proc.returncode not in (0, -15):
            log.warning("%s exited with %s when stopped (see %s)", name, proc.returncode, logs / f"{name}.log")
    with record.lock:
        published = [record.scenes[c] for c in sorted(record.scenes)]
    if not published:
        raise RgsError(f"{scenario.name}: perception published no scene (see {logs / 'perception.log'})")
    aligned = align(published, scenario, fps)
    scenes = [record.scenes[own].model_copy(update={"cycle": c}) for c, own in sorted(aligned.items())]
    targets = {c: record.targets[own] for c, own in aligned.items() if own in record.targets}
    missing = [c for c in range(scenario.cycles) if c not in targets]
    if missing or not complete:
        log.warning("%s: no gaze target for scenario cycles %s", scenario.name, missing)
    run = relabel(scenario, scenes, fps, args.seed, run_s)
    chosen, sources = chosen_entities(run, targets)
    fallbacks = sum(s == "rules" for s in sources) if args.reasoner == "vlm" else 0
    trial = make_trial(scenario, chosen, sources, fallbacks)
    tallies = score(run)
    details = {
        "scenario": scenario.name,
        "robot": robot,
        "scenes": len(published),
        "targets": len(record.targets),
        "aligned": {str(c): own for c, own in sorted(aligned.items())},  # scenario cycle -> perception cycle
        "startup_s": round(up_s, 1),
        "seconds": round(run_s, 1),
        # cores each service used while the scenario played (from its first scene on)
        "cpu_cores": {k: round((v - cpu0.get(k, 0.0)) / live_s, 2) for k, v in cpu.items()},
        "cues": cue_rates(tallies),
        "transcripts": [(s.cycle, s.transcript) for s in scenes if s.transcript],
        "cycles": scene_stages(record, aligned, scenario.cycles),
    }
    return trial, details, tallies


def summarize(details: list[dict[str, Any]]) -> tuple[dict[str, Any], dict[str, float]]:
    """(p50/p95/max per latency stage, input counts summed) over every cycle of every trial."""
    rows = [row for d in details for row in d["cycles"]]
    latency = {stage: percentiles([r[stage] for r in rows if stage in r]) for stage in STAGES}
    counts = {k: float(sum(r.get(k, 0.0) for r in rows)) for k in COUNTS}
    counts["cycles"] = float(len(rows))
    counts["cycles_without_scene"] = float(sum(not r["scene"] for r in rows))
    counts["cycles_without_target"] = float(sum(not r["target"] for r in rows))
    return latency, counts


def format_latency(latency: dict[str, Any], counts: dict[str, float]) -> str:
    lines = ["latency after the window's end, ms (p50 / p95 / max over cycles):"]
    for stage, p in latency.items():
        if p["n"]:
            lines.append(f"  {stage:<18} {p['p50']:>7} {p['p95']:>7} {p['max']:>7}  (n={p['n']})")
    lines.append(
        "inputs: {frames_received:.0f} colour frames taken, {frames_sampled:.0f} sampled; skipped colour "
        "{skipped_color:.0f}, depth {skipped_depth:.0f}; dropped audio {dropped_audio:.0f}; "
        "cycles without scene {cycles_without_scene:.0f}, without target {cycles_without_target:.0f} "
        "of {cycles:.0f}".format(**counts)
    )
    return "\n".join(lines)


def run_live(args: argparse.Namespace, scenarios: list[Any]) -> int:
    """``rgs eval system --live`` over ``scenarios`` (see the module doc)."""
    from common.bus import free_local_endpoint, open_session
    from common.config import BusConfig
    from common.process import start_child, stop_all
    from services.reasoner.evaluate import SuiteResult, format_table
    from services.system_eval import LIVE_FPS, format_cues, merge_cues, trial_line

    if not scenarios:
        raise RgsError(f"no scenario with an expectation in {args.suite}")
    fps = args.fps or LIVE_FPS
    out = Path(args.out or "out/eval/system-live.json")
    folder = out.with_suffix("")  # per trial: scenario, service logs
    started = time.monotonic()
    endpoint = free_local_endpoint()
    procs: dict[str, Any] = {}
    result, details, tallies = SuiteResult(), [], []
    try:
        procs["router"] = start_child(
            [sys.executable, "-m", "services", "router", f"--listen={endpoint}"], "listening on"
        )
        session = open_session(BusConfig(connect=[endpoint]))
        try:
            for n, scenario in enumerate(scenarios, 1):
                trial, detail, cues = run_live_trial(session, endpoint, scenario, n, args, folder, fps)
                result.trials.append(trial)
                details.append(detail)
                tallies.append(cues)
                lat = [r["window_to_scene"] for r in detail["cycles"] if "window_to_scene" in r]
                skipped = sum(r.get("skipped_color", 0) for r in detail["cycles"])
                print(
                    trial_line(n, len(scenarios), trial)
                    + f" [live {detail['seconds']:.0f} s, window->scene max {max(lat, default=0):.0f} ms,"
                    f" {skipped:.0f} frames skipped]",
                    flush=True,
                )
                if procs["router"].poll() is not None:
                    raise RgsError(f"router exited with code {procs['router'].returncode}")
        finally:
            session.close()
    finally:
        stop_all(procs)
    table = result.table()
    latency, counts = summarize(details)
    cues = merge_cues(tallies)
    seconds = round(time.monotonic() - started, 1)
    cores = {k: percentiles([d["cpu_cores"][k] for d in details if k in d["cpu_cores"]])["p50"] for k in SERVICES}
    cores["capture"] = percentiles([d["cpu_cores"].get("capture", 0.0) for d in details])["p50"]
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(
        json.dumps(
            {
                "mode": "live",
                "table": table,
                "fps": fps,
                "seed": args.seed,
                "reasoner": args.reasoner,
                "capture_render": "realtime" if getattr(args, "render_realtime", False) else "ahead",
                "seconds": seconds,
                "latency_ms": latency,
                "cpu_cores_median": cores,
                "load_average": [round(v, 2) for v in os.getloadavg()],
                "inputs": counts,
                "cues": cues,
                "trials": [vars(t) for t in result.trials],
                "runs": details,
            },
            indent=2,
        )
        + "\n"
    )
    render = "rendered as played" if getattr(args, "render_realtime", False) else "rendered ahead, played in real time"
    title = f"Sensor-level gaze-target selection, live: real services in real time, scenario {render}, reasoner={args.reasoner}"
    print(format_table(table, title))
    print(format_latency(latency, counts))
    print("cores used while a scenario played (median over trials): " + ", ".join(f"{k} {v}" for k, v in cores.items()))
    print(format_cues(cues))
    print(f"{len(scenarios)} scenarios in {seconds:.0f} s; wrote {out} (logs under {folder}/)")
    if args.json:
        print(json.dumps(table))
    return 0
