"""``rgs bench system``: the whole system's latency on one machine, and the transport's cost.

The router and the six services run as processes, as ``rgs demo`` starts them, on a generated
scenario of ``--cycles`` cycles of ``--cycle-s`` seconds (two people, two objects, speech,
waving, pointing and looking in turn) with the rule reasoner. For every cycle the stamps of the
messages give each stage: perception (window closed → scene published), reasoner (scene →
target), motion (target → shift), actuator (shift → the first joint state that names that
shift's cycle, which the actuator publishes right after writing that control tick's servo goals;
the actuator is run with its state published every tick for this), and end to end (window closed → first goal).
Lost cycles: no scene, no target, or no shift for a target that asks for one.

The transport is then measured alone: 640×480 colour (JPEG) + depth (raw16) frame pairs from a
rendered scene, through the project's publishers and subscribers (msgpack, message validation)
and as raw Zenoh puts of the same bytes, alternating pair by pair on one router.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np

from common.config import BusConfig
from common.errors import RgsError
from common.messages import ColorFrame, DepthFrame, GazeShift, GazeTarget, JointState, SceneObservation

STAGES = ("perception", "reasoner", "motion", "actuator", "end_to_end")
SERVICES = ("memory", "reasoner", "motion", "actuator", "perception")


def bench_scenario(cycles: int, cycle_s: float) -> Any:
    """Two people and two objects; every cycle something happens (speech, a wave, pointing, a look)."""
    from common.scenario import parse_scenario

    pattern = [
        {"actor": "alice", "action": "speak", "text": "look at the red cup"},
        {"actor": "bob", "action": "wave"},
        {"actor": "alice", "action": "point", "target": "cup"},
        {"actor": "bob", "action": "look", "target": "book"},
        {"actor": "bob", "action": "speak", "text": "hello robot"},
        {"actor": "alice", "action": "look", "target": "bob"},
    ]
    events = [{"cycle": c, **pattern[c % len(pattern)]} for c in range(1, cycles)]
    return parse_scenario(
        {
            "name": "bench-system",
            "cycles": cycles,
            "cycle_s": cycle_s,
            "people": [
                {"id": "alice", "head": [1.25, 0.32, 0.12]},
                {"id": "bob", "head": [1.35, -0.38, 0.14]},
            ],
            "objects": [
                {"id": "cup", "label": "red cup", "position": [0.65, -0.12, -0.25], "size_m": 0.10},
                {"id": "book", "label": "blue book", "position": [0.70, 0.22, -0.24], "size_m": 0.12},
            ],
            "events": events,
        },
        "bench-system",
    )


def percentiles(values: list[float]) -> dict[str, float | int | None]:
    """p50 and p95 (ms) and the count of the values that are there."""
    got = [v for v in values if v is not None]
    if not got:
        return {"p50_ms": None, "p95_ms": None, "n": 0}
    return {
        "p50_ms": round(float(np.percentile(got, 50)), 2),
        "p95_ms": round(float(np.percentile(got, 95)), 2),
        "n": len(got),
    }


# --------------------------------------------------------------------------- the pipeline


def run_pipeline(args: argparse.Namespace, out: Path) -> dict[str, Any]:
    import yaml

    from common.bus import free_local_endpoint, open_node
    from common.process import start_child, stop_all
    from services.demo import (
        Recording,
        check_running,
        cycle_row,
        service_command,
        start_logged,
        wait_for_end,
        wait_for_services,
    )
    from services.system_live import wait_for_first_scene
    from simulation.render.voice import require_engine

    scenario = bench_scenario(args.cycles, args.cycle_s)
    require_engine()
    logs = out / "logs"
    logs.mkdir(parents=True, exist_ok=True)
    scenario_file = out / "scenario.yaml"
    scenario_file.write_text(yaml.safe_dump(scenario.model_dump(mode="json"), sort_keys=False))
    endpoint, robot = free_local_endpoint(), "head"  # the robot name is also the services' robot model
    cycle = ["--cycle-s", f"{args.cycle_s:g}"]
    extra = {
        "memory": ["--no-log"],
        "reasoner": ["--backend", "rules", *cycle],
        "motion": ["--seed", str(args.seed)],
        "actuator": ["--backend", "sim", "--rate-hz", "100", "--state-rate-hz", "1000"],
        "perception": cycle,
        "capture": [
            *("--source", "scenario", "--scenario", str(scenario_file), "--seed", str(args.seed)),
            *("--realtime", "--wait-subscribers", "30"),
            *(() if args.render_realtime else ("--prerender",)),
        ],
    }
    record = Recording()
    procs: dict[str, subprocess.Popen] = {}
    failure = None
    load_before = os.getloadavg()
    try:
        procs["router"] = start_child(
            [sys.executable, "-m", "services", "router", f"--listen={endpoint}", f"--robot={robot}"], "listening on"
        )
        with open_node(BusConfig(robot=robot, connect=[endpoint]), "bench-recorder") as node:
            for topic, kind in (
                ("scene", SceneObservation),
                ("target", GazeTarget),
                ("shift", GazeShift),
                ("joint_state", JointState),
            ):
                node.subscribe(topic, kind, record.add)
            for name in SERVICES:
                cmd = service_command(name, endpoint, robot, extra[name], args.log_level)
                procs[name] = start_logged(cmd, logs / f"{name}.log")
            try:
                wait_for_services(node, procs, SERVICES, args.start_timeout, logs)
                cmd = service_command("capture", endpoint, robot, extra["capture"], args.log_level)
                procs["capture"] = start_logged(cmd, logs / "capture.log")
                print(f"[bench] {args.cycles} cycles of {args.cycle_s:g} s ...", flush=True)
                watch = lambda: check_running(procs, logs, may_end=("capture",))  # noqa: E731
                # the clock starts once the capture plays (after rendering every frame, by default)
                wait_for_first_scene(procs["capture"], record, args.start_timeout + 4 * args.cycles, watch)
                wait_for_end(
                    procs["capture"],
                    record,
                    scenario.cycles,
                    scenario.cycles * scenario.cycle_s + args.grace,
                    quiet_s=scenario.cycle_s + 10.0,  # a perception behind the camera still closes windows
                    check=watch,
                )
                time.sleep(0.3)  # the last shift's first joint states
            except RgsError as exc:
                failure = str(exc)
    finally:
        stop_all(procs)
    rows = [cycle_row(c, record) for c in range(scenario.cycles)]
    for row in rows:  # perception's own account of each window (where its time went, frames skipped)
        scene = record.scenes.get(row["cycle"])
        row["perception_timings_ms"] = dict(scene.timings_ms) if scene is not None else None
    lost = {
        "no_scene": [c for c in range(scenario.cycles) if c not in record.scenes],
        "no_target": [c for c in range(scenario.cycles) if c not in record.targets],
        "no_shift": [
            c
            for c in range(scenario.cycles)
            if c in record.targets and record.targets[c].point_3d is not None and c not in record.shifts
        ],
    }
    lost_cycles = sorted(set(lost["no_scene"]) | set(lost["no_target"]) | set(lost["no_shift"]))
    untimed = [r["cycle"] for r in rows if r["code"] is not None and r["latency_ms"]["actuator"] is None]
    return {
        "cycles": scenario.cycles,
        "cycle_s": scenario.cycle_s,
        "reasoner": "rules",
        "capture_render": "realtime" if args.render_realtime else "ahead",
        "failure": failure,
        "latency": {stage: percentiles([r["latency_ms"][stage] for r in rows]) for stage in STAGES},
        "lost_cycles": len(lost_cycles),
        "lost": lost,
        "goal_not_timed": untimed,
        "load_average_before": [round(x, 2) for x in load_before],
        "load_average_after": [round(x, 2) for x in os.getloadavg()],
        "per_cycle": rows,
    }


# --------------------------------------------------------------------------- the transport


def _frame_pair(seed: int) -> tuple[bytes, bytes, float]:
    """A rendered 640×480 scene as JPEG (quality 90, the capture's default) and raw16 depth."""
    import cv2

    from simulation.render.renderer import ScenarioRenderer

    renderer = ScenarioRenderer(bench_scenario(2, 1.5))
    frame = renderer.frame(5)
    ok, jpeg = cv2.imencode(".jpg", np.ascontiguousarray(frame.color[:, :, ::-1]), [cv2.IMWRITE_JPEG_QUALITY, 90])
    if not ok:
        raise RgsError("JPEG encoding of the bench frame failed")
    return jpeg.tobytes(), np.ascontiguousarray(frame.depth, dtype="<u2").tobytes(), frame.depth_scale


def transport_cost(pairs: int, seed: int) -> dict[str, Any]:
    """One-way time of a colour + depth pair (put of the colour until the depth is in the
    subscriber's hands), project vs raw Zenoh, alternating pair by pair."""
    import zenoh

    from common.bus import free_local_endpoint, open_node, open_session
    from common.process import start_child, stop_all

    jpeg, depth, scale = _frame_pair(seed)
    endpoint, robot = free_local_endpoint(), "bench"
    procs: dict[str, subprocess.Popen] = {}
    times: dict[str, list[float]] = {"project": [], "raw": []}
    try:
        procs["router"] = start_child(
            [sys.executable, "-m", "services", "router", f"--listen={endpoint}", f"--robot={robot}"], "listening on"
        )
        bus = BusConfig(robot=robot, connect=[endpoint])
        with open_node(bus, "bench-pub") as pub_node, open_node(bus, "bench-sub") as sub_node:
            arrived = threading.Event()

            def on_depth(_message: Any, _key: str) -> None:
                arrived.set()

            sub_node.subscribe("color", ColorFrame, lambda _m, _k: None)
            sub_node.subscribe("depth", DepthFrame, on_depth)
            color_pub = pub_node.publisher("color", ColorFrame)
            depth_pub = pub_node.publisher("depth", DepthFrame)
            raw_pub, raw_sub = open_session(bus), open_session(bus)
            try:
                raw_keys = (f"{pub_node.keys.prefix}/bench/raw/color", f"{pub_node.keys.prefix}/bench/raw/depth")
                qos = {"congestion_control": zenoh.CongestionControl.DROP, "priority": zenoh.Priority.DATA_LOW}
                raw_color, raw_depth = (raw_pub.declare_publisher(k, **qos) for k in raw_keys)
                raw_sub.declare_subscriber(raw_keys[0], lambda s: s.payload.to_bytes())
                raw_sub.declare_subscriber(raw_keys[1], lambda s: (s.payload.to_bytes(), arrived.set()))
                if not (color_pub.wait_for_subscribers(10.0) and depth_pub.wait_for_subscribers(10.0)):
                    raise RgsError("the bench subscriber did not match its publishers in 10 s")
                time.sleep(0.5)  # the raw subscribers' declarations reach the router

                def project(i: int) -> None:
                    now = time.time_ns()
                    color_pub.put(ColorFrame(stamp_ns=now, index=i, width=640, height=480, encoding="jpeg", data=jpeg))
                    depth_pub.put(
                        DepthFrame(stamp_ns=now, index=i, width=640, height=480, depth_scale=scale, data=depth)
                    )

                def raw(_i: int) -> None:
                    raw_color.put(jpeg)
                    raw_depth.put(depth)

                for i in range(pairs + 10):  # the first 10 of each warm up
                    for name, send in (
                        (("project", project), ("raw", raw)) if i % 2 else (("raw", raw), ("project", project))
                    ):
                        arrived.clear()
                        t = time.perf_counter()
                        send(i)
                        if not arrived.wait(2.0):
                            continue  # dropped (congestion control DROP): not timed
                        if i >= 10:
                            times[name].append((time.perf_counter() - t) * 1000)
            finally:
                raw_pub.close()
                raw_sub.close()
    finally:
        stop_all(procs)
    project_s, raw_s = percentiles(times["project"]), percentiles(times["raw"])
    overhead = None
    if project_s["p50_ms"] and raw_s["p50_ms"]:
        overhead = round(100.0 * (project_s["p50_ms"] / raw_s["p50_ms"] - 1.0), 1)
    return {
        "frame": {"width": 640, "height": 480, "color_jpeg_bytes": len(jpeg), "depth_raw16_bytes": len(depth)},
        "pairs": pairs,
        "project": project_s,
        "raw_zenoh": raw_s,
        "lost": {"project": pairs - len(times["project"]), "raw_zenoh": pairs - len(times["raw"])},
        "overhead_p50_percent": overhead,
    }


# --------------------------------------------------------------------------- command


TARGETS = {"end_to_end_p95_ms": 50.0, "lost_cycles": 0, "transport_overhead_percent": 20.0}


def run_bench(args: argparse.Namespace) -> int:
    if args.cycles < 1 or args.cycle_s <= 0 or args.pairs < 1:
        raise RgsError("--cycles and --pairs must be at least 1 and --cycle-s positive")
    if args.two_hosts:
        return run_two_hosts(args)
    out_file = Path(args.out)
    out_file.parent.mkdir(parents=True, exist_ok=True)
    work = out_file.with_suffix("")
    started = time.time()
    result: dict[str, Any] = {"bench": "system", "started": time.strftime("%Y-%m-%d %H:%M:%S"), "targets": TARGETS}
    result["cpus"] = os.cpu_count()
    result["load_average_before"] = [round(x, 2) for x in os.getloadavg()]
    if args.part in ("all", "pipeline"):
        result["pipeline"] = run_pipeline(args, work)
    if args.part in ("all", "transport"):
        print("[bench] transport: colour + depth pairs, project vs raw Zenoh ...", flush=True)
        result["transport"] = transport_cost(args.pairs, args.seed)
    result["load_average_after"] = [round(x, 2) for x in os.getloadavg()]
    result["wall_s"] = round(time.time() - started, 1)
    out_file.write_text(json.dumps(result, indent=1) + "\n")
    print_report(result)
    print(f"[bench] written to {out_file} (logs and the scenario in {work}/)", flush=True)
    if args.json:
        brief = {"pipeline": _brief(result)} if "pipeline" in result else {}
        print(json.dumps({k: v for k, v in result.items() if k != "pipeline"} | brief))
    return 1 if "pipeline" in result and result["pipeline"]["failure"] else 0


def run_two_hosts(args: argparse.Namespace) -> int:
    """The board and PC profiles in two network namespaces over a shaped link (services.two_hosts)."""
    from services.two_hosts import format_result, two_hosts_bench, unavailable

    reason = unavailable()
    if reason:
        print(json.dumps({"skipped": reason}) if args.json else f"[bench] two hosts skipped: {reason}", flush=True)
        return 0
    out_file = Path(args.out if args.out != DEFAULT_OUT else TWO_HOSTS_OUT)
    out_file.parent.mkdir(parents=True, exist_ok=True)
    result = two_hosts_bench(
        args.cycles, args.link_mbit_s, cut_s=args.cut_s, router_restart=True, out_dir=out_file.with_suffix("")
    )
    out_file.write_text(json.dumps(result, indent=1) + "\n")
    print(format_result(result), flush=True)
    print(f"[bench] written to {out_file}", flush=True)
    if args.json:
        keys = ("cycles", "lost_cycles", "end_to_end_ms", "board_to_pc_mbit_s", "link_mbit_s")
        print(json.dumps({k: result[k] for k in keys}))
    return 0


def _brief(result: dict[str, Any]) -> dict[str, Any]:
    return {k: v for k, v in result["pipeline"].items() if k != "per_cycle"}


def print_report(result: dict[str, Any]) -> None:
    p = result.get("pipeline")
    if p is not None:
        print(f"[bench] {p['cycles']} cycles of {p['cycle_s']:g} s, rules; lost {p['lost_cycles']}", flush=True)
        if p["failure"]:
            print(f"[bench] the run failed: {p['failure']}", flush=True)
        for stage in STAGES:
            s = p["latency"][stage]
            print(f"[bench]   {stage:<11} p50 {s['p50_ms']} ms  p95 {s['p95_ms']} ms  (n {s['n']})", flush=True)
    t = result.get("transport")
    if t is not None:
        print(
            f"[bench] transport 640x480 colour+depth: project p50 {t['project']['p50_ms']} ms p95 "
            f"{t['project']['p95_ms']} ms; raw Zenoh p50 {t['raw_zenoh']['p50_ms']} ms p95 "
            f"{t['raw_zenoh']['p95_ms']} ms; overhead {t['overhead_p50_percent']} % at p50",
            flush=True,
        )
    print(f"[bench] load average {result['load_average_before']} -> {result['load_average_after']}", flush=True)


DEFAULT_OUT = "out/bench/system.json"
TWO_HOSTS_OUT = "out/bench/two-hosts.json"


def register(cli: Any) -> None:
    p = cli.add(
        "system",
        "end-to-end and per-stage latency of the running system, lost cycles, the transport's cost",
        run_bench,
        group="bench",
    )
    p.add_argument("--cycles", type=int, default=100, help="cycles to time (default 100)")
    p.add_argument("--cycle-s", type=float, default=1.0, help="cycle length of the run, in s (default 1.0)")
    p.add_argument("--pairs", type=int, default=200, help="colour + depth pairs per transport (default 200)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument(
        "--out", default=DEFAULT_OUT, help=f"JSON file (default {DEFAULT_OUT}; {TWO_HOSTS_OUT} with --two-hosts)"
    )
    p.add_argument(
        "--two-hosts",
        action="store_true",
        help="the board and PC profiles in two network namespaces over a shaped link (root; skipped otherwise)",
    )
    p.add_argument("--link-mbit-s", type=float, default=20.0, help="with --two-hosts: link rate, Mbit/s (default 20)")
    p.add_argument("--cut-s", type=float, default=10.0, help="with --two-hosts: cable out this long; 0: no cut")
    p.add_argument(
        "--part",
        choices=("all", "pipeline", "transport"),
        default="all",
        help="what to measure on one machine: the running system, the transport alone, or both (default)",
    )
    p.add_argument(
        "--render-realtime",
        action="store_true",
        help="the capture renders each frame as it plays it (about a core taken from the services, which a"
        " camera on its own board does not take); default: every frame is rendered before the clock starts",
    )
    p.add_argument("--json", action="store_true", help="also print the result as JSON")
    p.add_argument("--start-timeout", type=float, default=90.0, help="seconds to wait for each service")
    p.add_argument("--grace", type=float, default=20.0, help="seconds past the run's length before giving up")
