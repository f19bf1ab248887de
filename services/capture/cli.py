"""CLI of the capture side: ``rgs render``, ``rgs record``, ``rgs bench capture``."""

from __future__ import annotations

import argparse
import json
import logging
import threading
from pathlib import Path
from typing import Any

log = logging.getLogger(__name__)


def cmd_render(args: argparse.Namespace) -> int:
    """Render a scenario into a recording folder (replay it with ``--source replay``)."""
    from common.scenario import load_scenario
    from services.capture.recording import RecordingWriter
    from services.capture.sources import ScenarioSource
    from simulation.render import RenderSettings

    settings = RenderSettings(width=args.width, height=args.height, fps=args.fps, seed=args.seed)
    source = ScenarioSource(load_scenario(args.scenario), settings)
    intrinsics = source.open()
    n = source.renderer.n_frames if not args.frames else min(args.frames, source.renderer.n_frames)
    with RecordingWriter(args.out, intrinsics, args.fps, args.color_ext) as writer:
        for _ in range(n):
            writer.add_frame(source.read())  # type: ignore[arg-type]
        audio = source.audio()
        audio.open()
        while (block := audio.read()) is not None and block.t_s < n / args.fps:
            writer.add_audio(block)
    speech = [
        {"actor": s.actor, "text": s.text, "start_s": round(s.start_s, 3), "end_s": round(s.end_s, 3)}
        for s in source.renderer.speech
    ]
    (Path(args.out) / "annotations.json").write_text(
        json.dumps(
            {
                "scenario": source.renderer.scenario.name,
                "labels": source.renderer.label_ids,
                "speech": speech,
                **(
                    {"t0": source.renderer.scenario.expect.t0, "target": source.renderer.scenario.expect.target}
                    if source.renderer.scenario.expect
                    else {}
                ),
            },
            indent=2,
        )
        + "\n"
    )
    print(json.dumps({"out": str(args.out), "frames": n, "speech": speech}))
    return 0


def record_mcap(args: argparse.Namespace) -> int:
    """``rgs record --out FILE.mcap``: this process becomes the recorder service (``python -m
    services.recorder``) for ``--duration`` seconds: every sample under rgs/<robot>/** into the file.
    SIGINT/SIGTERM stop it with the file complete."""
    import os
    import sys

    from common.cli import forward_bus_flags

    cmd = [sys.executable, "-m", "services.recorder", *forward_bus_flags(args), "--out", str(args.out)]
    cmd += ["--duration-s", str(args.duration), "--info-timeout-s", str(args.timeout)]
    cmd += ["--overwrite"] if args.overwrite else []
    sys.stdout.flush()
    os.execv(sys.executable, cmd)


def cmd_record(args: argparse.Namespace) -> int:
    """Record the bus: ``--out FILE.mcap`` every sample into an MCAP file (see ``record_mcap``); any
    other ``--out`` sensor/color, sensor/depth and sensor/audio into a recording folder."""
    if str(args.out).lower().endswith(".mcap"):
        return record_mcap(args)
    import numpy as np

    from common.bus import open_node
    from common.cli import bus_config
    from common.frames import decode_color, decode_depth
    from common.messages import AudioChunk, CameraInfo, ColorFrame, DepthFrame
    from services.capture.base import AudioBlock, CameraCalibration, RgbdFrame
    from services.capture.recording import RecordingWriter

    bus = bus_config(args)
    with open_node(bus, "recorder") as node:
        if not node.wait_for_queryable("info", args.timeout):
            print("rgs record: no capture node answers sensor/info", flush=True)
            return 1
        info = node.get("info", CameraInfo, timeout_s=2.0)
        if info is None:
            print("rgs record: sensor/info gave no valid CameraInfo", flush=True)
            return 1
        k = CameraCalibration(
            info.width,
            info.height,
            info.fx,
            info.fy,
            info.cx,
            info.cy,
            info.depth_scale,
            info.has_depth,
            list(info.distortion),
            np.asarray(info.T_base_cam),
            info.source,
        )
        writer = RecordingWriter(args.out, k, args.fps, args.color_ext)
        lock, depth_by_index, state = threading.Lock(), {}, {"t0": None, "frames": 0}
        done = threading.Event()

        def t_of(stamp: int) -> float:
            if state["t0"] is None:
                state["t0"] = stamp
            return (stamp - state["t0"]) / 1e9

        def on_depth(msg: DepthFrame, key: str) -> None:
            with lock:
                depth_by_index[msg.index] = decode_depth(msg).copy()

        def on_color(msg: ColorFrame, key: str) -> None:
            with lock:
                if done.is_set():
                    return
                t = t_of(msg.stamp_ns)
                writer.add_frame(RgbdFrame(state["frames"], t, decode_color(msg), depth_by_index.pop(msg.index, None)))
                state["frames"] += 1
                if t >= args.duration:
                    done.set()

        def on_audio(msg: AudioChunk, key: str) -> None:
            with lock:
                if not done.is_set() and state["t0"] is not None:
                    writer.add_audio(AudioBlock(t_of(msg.stamp_ns), np.frombuffer(msg.data, "<i2"), msg.sample_rate))

        node.subscribe("depth", DepthFrame, on_depth)
        node.subscribe("color", ColorFrame, on_color)
        node.subscribe("audio", AudioChunk, on_audio)
        stopped = threading.Thread(target=lambda: (node.wait_until_stopped(), done.set()), daemon=True)
        stopped.start()
        done.wait(args.duration + args.timeout)
        done.set()
        with lock:
            writer.close()
    print(json.dumps({"out": str(args.out), "frames": state["frames"]}))
    return 0


def cmd_bench(args: argparse.Namespace) -> int:
    from services.capture.bench import run_bench

    result = run_bench(args)
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(result, indent=2) + "\n")
    print(f"wrote {out}")
    return 0


def register(cli: Any) -> None:
    p = cli.add("render", "render a scenario file into an RGS recording folder (colour, depth, audio)", cmd_render)
    p.add_argument("scenario", help="scenario YAML file")
    p.add_argument("--out", required=True, help="output recording folder")
    p.add_argument("--fps", type=float, default=15.0)
    p.add_argument("--width", type=int, default=640)
    p.add_argument("--height", type=int, default=480)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--frames", type=int, default=0, help="render only the first N frames")
    p.add_argument("--color-ext", dest="color_ext", choices=["png", "jpg"], default="png")

    p = cli.add(
        "record", "record the bus: everything into FILE.mcap, or sensor/* into an RGS recording folder", cmd_record
    )
    p.add_argument("--out", required=True, help="FILE.mcap (every sample, Foxglove channels) or a recording folder")
    p.add_argument("--overwrite", action="store_true", help="replace an existing MCAP file")
    p.add_argument("--duration", type=float, default=10.0, help="seconds to record")
    p.add_argument("--fps", type=float, default=15.0, help="nominal frame rate written to the metadata")
    p.add_argument("--timeout", type=float, default=10.0, help="seconds to wait for the capture node")
    p.add_argument("--color-ext", dest="color_ext", choices=["png", "jpg"], default="png")

    p = cli.add(
        "capture", "capture side: renderer, encoders, VAD, ASR, shared-memory vs TCP frames", cmd_bench, group="bench"
    )
    p.add_argument("--out", default="out/bench/capture.json")
    p.add_argument("--frames", type=int, default=30, help="frames per measurement")
