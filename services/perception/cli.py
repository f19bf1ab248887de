"""Perception commands: ``rgs perceive`` (one image or one WAV file), ``rgs eval perception``
(rendered scenarios, detection rate per cue) and ``rgs bench perception``.

Heavy imports stay inside the handlers so that ``rgs --help`` stays fast.
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import logging
import sys
from pathlib import Path
from typing import Any

log = logging.getLogger(__name__)
DEFAULT_OUT = Path("out/perceive")


def register(cli: Any) -> None:
    p = cli.add(
        "perceive",
        "describe one image (marks, candidates, 3-D anchors) or one WAV file (voice, transcript)",
        cmd_perceive,
    )
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--image", help="colour image (JPEG, PNG, ...)")
    src.add_argument("--audio", help="WAV file: prints voice segments and the transcript")
    src.add_argument(
        "--sample", action="store_true", help="use the built-in sample RGB-D frame (a person behind a table)"
    )
    p.add_argument(
        "--depth", help="depth aligned to the image: 16-bit PNG (× --depth-scale) or .npy (uint16, or float metres)"
    )
    p.add_argument(
        "--depth-scale", type=float, default=0.001, help="metres per depth unit of a 16-bit depth image (default 0.001)"
    )
    p.add_argument("--fx", type=float, help="focal length in pixels (default: the robot model's camera, scaled)")
    p.add_argument("--fy", type=float)
    p.add_argument("--cx", type=float)
    p.add_argument("--cy", type=float)
    p.add_argument("--faces", choices=["mediapipe", "haar"], help="face detector (default mediapipe)")
    p.add_argument("--objects", choices=["depth", "onnx", "none"], help="object detector (default depth)")
    p.add_argument("--object-model", dest="object_model", help="ONNX detector file (with --objects onnx)")
    p.add_argument("--asr", help="speech recogniser backend for --audio (default pocketsphinx; none: voice only)")
    p.add_argument("--vocabulary", help="comma-separated scene words to favour in recognition (--audio)")
    p.add_argument(
        "--language-model",
        dest="language_model",
        choices=["combined", "scene", "general"],
        help="language model for --audio (default combined: general English with the scene words favoured)",
    )
    p.add_argument("--out", help=f"where to write the marked image (default {DEFAULT_OUT}/<name>_marked.jpg)")
    p.add_argument("--json", action="store_true", help="print JSON instead of text")

    b = cli.add(
        "perception", "per-model and per-frame cost at 640x480 beside baselines (JSON file)", cmd_bench, group="bench"
    )
    b.add_argument("--frames", type=int, default=40, help="frames measured per model (default 40)")
    b.add_argument("--cycles", type=int, default=6, help="cycles for the window-close latency (default 6)")
    b.add_argument("--out", default="out/bench/perception.json", help="JSON file (default out/bench/perception.json)")

    e = cli.add(
        "perception",
        "render scenarios offline, run perception on them, detection rate per cue (JSON file)",
        cmd_eval,
        group="eval",
    )
    e.add_argument("--suite", required=True, help="folder of scenario YAML files (searched recursively)")
    e.add_argument("--limit", type=int, help="at most N scenarios per regularity (first by file name)")
    e.add_argument("--fps", type=float, default=10.0, help="rendered frames per second (default 10)")
    e.add_argument("--seed", type=int, default=0, help="renderer noise seed (default 0)")
    e.add_argument("--out", default="out/eval/perception.json", help="JSON file (default out/eval/perception.json)")
    e.add_argument("--json", action="store_true", help="print the JSON report instead of the table")

    if importlib.util.find_spec("services.capture.cli") is not None:
        importlib.import_module("services.capture.cli").register(cli)


# --------------------------------------------------------------------------- rgs perceive


def cmd_perceive(args: argparse.Namespace) -> int:
    if args.audio:
        return _perceive_audio(args)
    from services.perception.perceive import perceive_image

    result = perceive_image(args)
    if args.json:
        print(json.dumps(result, indent=2))
    else:
        print(result["description"])
        print(f"marked image: {result['marked_image']}")
    return 0


def _perceive_audio(args: argparse.Namespace) -> int:
    from services.perception.perceive import perceive_audio

    result = perceive_audio(args)
    if args.json:
        print(json.dumps(result, indent=2))
    else:
        for start, end in result["segments"]:
            print(f"voice {start:.2f}-{end:.2f} s")
        print(f'transcript: "{result["transcript"]}"')
    return 0


# --------------------------------------------------------------------------- rgs eval perception


def cmd_eval(args: argparse.Namespace) -> int:
    from common.cli import settings_from_args
    from services.perception.evaluate import evaluate, format_report, pick
    from services.perception.settings import Settings

    scenarios = pick(args.suite, args.limit)
    if not scenarios:
        print(f"no scenarios in {args.suite}", file=sys.stderr)
        return 2

    def progress(n: int, total: int, name: str, tallies: dict) -> None:
        got = ", ".join(f"{cue} {t.hits}/{t.cues}" for cue, t in tallies.items() if t.cues)
        print(f"[{n}/{total}] {name}: {got or 'no cues'}", file=sys.stderr)

    settings = settings_from_args(Settings, "perception", args)  # the config file's perception section
    report = evaluate(scenarios, fps=args.fps, seed=args.seed, perception=settings, progress=progress)
    report["suite"] = str(args.suite)
    report["limit"] = args.limit
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(report, indent=2) + "\n")
    print(json.dumps(report, indent=2) if args.json else format_report(report))
    print(f"wrote {out}", file=sys.stderr)
    return 0


# --------------------------------------------------------------------------- rgs bench perception


def cmd_bench(args: argparse.Namespace) -> int:
    from services.perception.bench import run_bench

    report = run_bench(frames=args.frames, cycles=args.cycles)
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(report, indent=2) + "\n")
    from services.perception.bench import format_report

    print(format_report(report))
    print(f"wrote {out}", file=sys.stderr)
    return 0
