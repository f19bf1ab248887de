"""CLI of the recorder: ``rgs view``, ``rgs replay``, ``rgs eval replay``, ``rgs bench recorder``,
``rgs plot video`` (``rgs record --out FILE.mcap`` runs this package's service, see services/capture/cli.py)."""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

from common.errors import ConfigError


def cmd_view(args: argparse.Namespace) -> int:
    """Serve the robot's traffic as a Foxglove WebSocket view until Ctrl-C (and record it with --out)."""
    from common.cli import bus_config
    from services.recorder.node import run
    from services.recorder.settings import Settings

    settings = Settings(
        out=args.out, overwrite=args.overwrite, port=args.port, host=args.host, duration_s=args.duration
    )
    print(f"rgs view: open Foxglove and connect to ws://{args.host}:{args.port} (Ctrl-C stops)", flush=True)
    summary = run(settings, bus_config(args))
    print(json.dumps({k: v for k, v in summary.items() if k != "per_key"}), flush=True)
    return 0


def cmd_replay(args: argparse.Namespace) -> int:
    """Republish a recording's traffic on the bus with its timing, stamps moved to now."""
    import threading

    from common.bus import open_node
    from common.cli import bus_config
    from services.recorder.evaluate import recorded_decisions
    from services.recorder.replay import Replayer, parse_topics, sampled_frames

    topics = parse_topics(args.topics)
    frames = None
    if args.frames == "sampled":
        frames = sampled_frames(recorded_decisions(args.recording)[0].values())
        if frames is None:
            raise ConfigError(f"{args.recording}: no recorded scene names its sampled frames; replay --frames all")
    with open_node(bus_config(args), "replay") as node:
        replayer = Replayer(node, args.recording, topics, args.rate, frames)
        if args.wait_subscribers:
            replayer.wait_for_subscribers(topics, args.wait_subscribers)
        stop = threading.Event()
        threading.Thread(target=lambda: (node.wait_until_stopped(), stop.set()), daemon=True).start()
        result = replayer.run(stop)
    print(json.dumps({"recording": str(args.recording), **result.summary()}), flush=True)
    return 0


def cmd_eval_replay(args: argparse.Namespace) -> int:
    from services.recorder.evaluate import run_eval_replay
    from services.recorder.mcap_file import robot_of

    report = run_eval_replay(
        args.recording,
        Path(args.out),
        robot=args.robot or robot_of(args.recording) or "head",  # its own router: the recording's robot
        rate=args.rate,
        start_timeout_s=args.start_timeout,
        cycle_s=args.cycle_s,
        tolerance_m=args.tolerance,
        log_level=args.log_level,
        frames=args.frames,
    )
    for row in report["rows"]:
        rec, new = row["recorded"], row["replayed"] or {}
        print(
            f"cycle {row['cycle']:3d}: recorded [{rec['mark']}] {rec['label']:<14} replayed "
            f"[{new.get('mark')}] {new.get('label', ''):<14} {'agree' if row['agree'] else 'DIFFER'}"
        )
    behind = report["recorded_behind"]
    if behind:
        print(
            f"note: in {len(behind)} recorded cycles ({behind[0]}..{behind[-1]}) the recorded perception published its"
            " scene a cycle or more after the window ended (a machine too busy for it): disagreements there are"
            " the recording's",
            flush=True,
        )
    agreement = report["agreement"]
    print(
        f"agreement {report['agreed']}/{report['cycles']} cycles"
        + (f" ({agreement:.1%})" if agreement is not None else "")
        + f"; wrote {Path(args.out) / 'replay_eval.json'}",
        flush=True,
    )
    return 0


def cmd_bench(args: argparse.Namespace) -> int:
    from services.recorder.bench import run_bench

    result = run_bench(args)
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(result, indent=2) + "\n")
    print(json.dumps({k: v for k, v in result.items() if k.startswith(("loss", "view"))}, indent=2))
    print(f"wrote {out}")
    return 0


def cmd_video(args: argparse.Namespace) -> int:
    from services.recorder.video import write_demo_video

    print(json.dumps(write_demo_video(args.recording, args.out, args.fps)), flush=True)
    return 0


def register(cli: Any) -> None:
    from services.recorder.replay import FRAMES

    p = cli.add("view", "serve a live Foxglove WebSocket view of the robot (the recording's channels)", cmd_view)
    p.add_argument("--port", type=int, default=8765, help="WebSocket port (default 8765)")
    p.add_argument("--host", default="127.0.0.1", help="address to bind (default 127.0.0.1)")
    p.add_argument("--out", default=None, help="also record into this MCAP file")
    p.add_argument("--overwrite", action="store_true", help="replace an existing --out file")
    p.add_argument("--duration", type=float, default=0.0, help="seconds to serve, then stop (0: until Ctrl-C)")

    p = cli.add("replay", "republish a recorded MCAP session on the bus with its original timing", cmd_replay)
    p.add_argument("recording", help="MCAP file written by rgs record")
    p.add_argument("--rate", type=float, default=1.0, help="pace × real time (default 1)")
    p.add_argument(
        "--topics",
        default="sensor",
        help="comma-separated topics: sensor (colour, depth, audio), scene, target, shift, joint_state, estop",
    )
    p.add_argument(
        "--wait-subscribers", type=float, default=0.0, help="wait up to S s for a subscriber on each topic first"
    )
    p.add_argument(
        "--frames",
        choices=FRAMES,
        default="all",
        help="colour and depth frames: all, or those perception sampled in the recording (default all)",
    )

    p = cli.add(
        "replay",
        "re-run the PC services (rule reasoner) on a recording and compare the gaze decisions",
        cmd_eval_replay,
        group="eval",
    )
    p.add_argument("recording", help="MCAP file written by rgs record (with its scenes and targets)")
    p.add_argument("--out", default="out/eval/replay", help="output folder (replay_eval.json, logs/)")
    p.add_argument("--rate", type=float, default=1.0, help="replay pace × real time (default 1)")
    p.add_argument("--cycle-s", dest="cycle_s", type=float, default=1.5, help="perception's cycle length, in s")
    p.add_argument("--tolerance", type=float, default=0.25, help="3-D distance two same targets may differ by, in m")
    p.add_argument("--start-timeout", type=float, default=120.0, help="seconds to wait for each service")
    p.add_argument(
        "--frames",
        choices=FRAMES,
        default="sampled",
        help="replay the frames perception sampled in the recording (default; all when it does not name them) or all",
    )

    p = cli.add("recorder", "recorder: samples lost over N cycles, live view CPU at 15 fps", cmd_bench, group="bench")
    p.add_argument("--out", default="out/bench/recorder.json")
    p.add_argument("--cycles", type=int, default=100, help="cycles of traffic for the loss count")
    p.add_argument("--frames-per-cycle", type=int, default=15, help="colour frames per cycle (15 fps, 1 s cycles)")
    p.add_argument("--rate", type=float, default=1.0, help="traffic pace × real time for the loss count")
    p.add_argument("--view-seconds", type=float, default=20.0, help="seconds of 15 fps traffic for the view's CPU")
    p.add_argument("--load", type=int, default=0, help="busy processes beside the loss count (a loaded host)")
    p.add_argument(
        "--queue-batches",
        type=lambda v: [int(x) for x in v.split(",")],
        default=None,
        help="count the loss once per link queue length, e.g. 2,16 (bus.tx_queue_batches; default: as configured)",
    )

    p = cli.add(
        "video", "the annotated video of a recording (marked frame, target, head and eyes)", cmd_video, group="plot"
    )
    p.add_argument("recording", help="MCAP file written by rgs record")
    p.add_argument("--out", default="out/demo/demo.mp4", help="video file (mp4v)")
    p.add_argument("--fps", type=float, default=10.0, help="video frame rate")
