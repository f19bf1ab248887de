"""``rgs dataset|train|eval|sample|plot|bench motion`` (heavy imports stay inside the handlers)."""

from __future__ import annotations

import argparse
import json
import logging
import shlex
import sys
from pathlib import Path
from typing import Any

log = logging.getLogger(__name__)
DEFAULT_BENCH_OUT = "out/bench/motion.json"


def _robot(args: argparse.Namespace):
    from common.robot import load_robot

    return load_robot(getattr(args, "robot_model", None) or getattr(args, "robot", None) or "head")


def _checkpoint(args: argparse.Namespace):
    from services.motion.model import load_checkpoint, load_default

    return load_checkpoint(args.checkpoint) if args.checkpoint else load_default()


def _at_least(args: argparse.Namespace, low: float, *names: str, above: bool = False) -> None:
    """ConfigError naming the first flag of ``names`` that is not a finite number >= (or >) ``low``."""
    import math

    from common.errors import ConfigError

    for name in names:
        value = getattr(args, name, None)
        if value is None:
            continue
        if not math.isfinite(value) or value < low or (above and value == low):
            flag = "--" + name.replace("_", "-")
            raise ConfigError(
                f"{flag} must be a finite number {'above' if above else 'of at least'} {low:g}, got {value}"
            )


def _json(data: Any) -> str:
    return json.dumps(data, indent=2, sort_keys=True)


# --------------------------------------------------------------------------- dataset


def cmd_dataset(args: argparse.Namespace) -> int:
    from services.motion.data import write_csv
    from services.motion.importer import ImportConfig, import_recording
    from services.motion.synthetic import generate

    _at_least(args, 1, "samples")
    _at_least(args, 0, "assumed_distance", above=True)
    robot = _robot(args)
    if args.import_file:
        cfg = ImportConfig(
            degrees=args.degrees, assumed_distance_m=args.assumed_distance, eye_offset_m=tuple(robot.eye_offset_m)
        )
        data = import_recording(args.import_file, args.format, cfg)
    else:
        data = generate(robot, args.samples, args.seed)
    path = write_csv(data, args.out)
    subjects = len(set(data.subject)) if data.subject else 0
    print(f"wrote {len(data)} gaze shifts ({subjects} subjects) to {path}")
    return 0


# --------------------------------------------------------------------------- train


def _default_codes() -> int:
    from services.motion.synthetic import DEFAULT_CODES

    return DEFAULT_CODES


def reproduce_command(args: argparse.Namespace) -> str:
    parts = ["rgs", "train", "motion", "--out", str(args.out), "--seed", str(args.seed)]
    if args.data:
        parts += ["--data", str(args.data)]
    else:
        parts += ["--samples", str(args.samples)]
    for flag, value, default in (
        ("--epochs", args.epochs, 200),
        ("--prior-epochs", args.prior_epochs, 100),
        ("--threads", args.threads, 1),
        ("--codes", args.codes, _default_codes()),
    ):
        if value != default:
            parts += [flag, str(value)]
    return shlex.join(parts)


def cmd_train(args: argparse.Namespace) -> int:
    from services.motion.data import read_csv
    from services.motion.model import ModelConfig, RobotInfo, save_checkpoint
    from services.motion.plots import plot_curves
    from services.motion.pose import limits_tensor
    from services.motion.synthetic import generate
    from services.motion.train import TrainConfig, train_all

    _at_least(args, 1, "samples", "epochs", "prior_epochs", "threads", "jobs", "heldout_samples")
    _at_least(args, 2, "codes")
    if args.seeds:
        return _train_seeds(args)
    robot = _robot(args)
    data = read_csv(args.data) if args.data else generate(robot, args.samples, args.seed)
    cfg = TrainConfig(epochs=args.epochs, prior_epochs=args.prior_epochs, seed=args.seed, threads=args.threads)
    info = RobotInfo(robot.name, tuple(robot.eye_offset_m))
    result = train_all(
        data,
        info,
        limits_tensor(robot),
        cfg,
        ModelConfig(codes=args.codes),
        progress=not args.no_progress and sys.stderr.isatty(),
    )
    out = Path(args.out)
    command = reproduce_command(args)
    metrics = {
        **result.metrics,
        "command": command,
        "data": str(args.data) if args.data else f"generated: {args.samples} samples, seed {args.seed}",
    }
    save_checkpoint(out, result.model, result.baseline, info, {"command": command})
    (out / "metrics.json").write_text(_json(metrics) + "\n")
    (out / "curves.json").write_text(
        json.dumps({"stage1": result.curves.stage1, "stage2": result.curves.stage2, "baseline": result.curves.baseline})
        + "\n"
    )
    (out / "command.txt").write_text(command + "\n")
    plot_curves(result.curves.stage1, result.curves.stage2, result.curves.baseline, out / "curves.png")
    print(_summary(metrics))
    print(f"wrote {out}/model.pt, metrics.json, curves.png")
    return 0


def _train_seeds(args: argparse.Namespace) -> int:
    from common.errors import ConfigError
    from services.motion.seeds import parse_seeds, table, train_seeds

    seeds = parse_seeds(args.seeds)
    if args.data:
        raise ConfigError("--seeds draws one population per seed: it takes no --data")
    robot = _robot(args)
    summary = train_seeds(
        seeds,
        Path(args.out),
        robot=robot.name,
        samples=args.samples,
        epochs=args.epochs,
        prior_epochs=args.prior_epochs,
        heldout_seed=args.heldout_seed,
        heldout_samples=args.heldout_samples,
        codes=args.codes,
        jobs=args.jobs,
        report=lambda line: print(line, file=sys.stderr),
    )
    print(_json(summary) if args.json else table(summary))
    print(f"wrote {args.out}/seeds.json and one checkpoint per seed (seed-<n>/)")
    return 0


def _summary(m: dict[str, Any]) -> str:
    lines = [
        f"validation MGD eye/head (deg): reconstruction {m['recon_mgd_eye_deg']:.2f}/{m['recon_mgd_head_deg']:.2f}, "
        f"prior {m['prior_mgd_eye_deg']:.2f}/{m['prior_mgd_head_deg']:.2f}, "
        f"best of 10 {m['best_of_10_mgd_eye_deg']:.2f}/{m['best_of_10_mgd_head_deg']:.2f}",
    ]
    if "regression_mgd_eye_deg" in m:
        lines.append(f"regression baseline {m['regression_mgd_eye_deg']:.2f}/{m['regression_mgd_head_deg']:.2f}")
    lines.append(
        f"codes used {m['codes_used']}/{len(m['code_counts'])}, gaze error {m['gaze_error_deg']:.2f} deg "
        f"(refined {m['gaze_error_refined_deg']:.3f} deg)"
        + (f", NMI(code, style) {m['nmi_code_style']:.3f}" if "nmi_code_style" in m else "")
    )
    if "train_seconds" in m:
        lines.append(f"training both stages {m['train_seconds']:.1f} s, baseline {m['baseline_seconds']:.1f} s")
    return "\n".join(lines)


# --------------------------------------------------------------------------- eval, sample, plot


def cmd_eval(args: argparse.Namespace) -> int:
    from services.motion.data import read_csv
    from services.motion.evaluate import evaluate
    from services.motion.pose import limits_tensor

    ck = _checkpoint(args)
    metrics = evaluate(ck.model, ck.baseline, read_csv(args.data), limits_tensor(_robot(args)), seed=args.seed)
    print(_json(metrics) if args.json else _summary(metrics))
    return 0


def _angles(values: list[float] | None, n: int, degrees: bool) -> list[float]:
    import math

    values = values or [0.0] * n
    return [math.radians(v) for v in values] if degrees else list(values)


def cmd_sample(args: argparse.Namespace) -> int:
    import numpy as np

    from services.motion.shift import MotionGenerator, ShiftSettings

    _at_least(args, 1, "n")
    _at_least(args, 0, "temperature", above=True)
    robot = _robot(args)
    gen = MotionGenerator.from_checkpoint(
        _checkpoint(args),
        robot,
        ShiftSettings(temperature=args.temperature, seed=args.seed, refine_eyes=args.refine_eyes),
    )
    eye, head = _angles(args.eye, 2, args.degrees), _angles(args.head, 3, args.degrees)
    probs, ys = gen.all_codes(eye, head, args.target)
    shifts = [gen.shift(eye, head, args.target) for _ in range(args.n)]
    to = (lambda v: float(np.degrees(v))) if args.degrees else float
    report = {
        "unit": "deg" if args.degrees else "rad",
        "probs": [float(p) for p in probs],
        "codes": {
            str(k): {"p": float(probs[k]), "d_eye": [to(v) for v in ys[k, :2]], "d_head": [to(v) for v in ys[k, 2:]]}
            for k in range(len(probs))
        },
        "samples": [
            {
                "code": s.code,
                "d_eye": [to(v) for v in s.d_eye.as_tuple()],
                "d_head": [to(v) for v in s.d_head.as_tuple()],
                "clamped": s.clamped,
                "refined": s.refined,
            }
            for s in shifts
        ],
    }
    if args.json:
        print(_json(report))
    else:
        print(f"code  p      d_eye (yaw, pitch)   d_head (yaw, pitch, roll)   [{report['unit']}, decoder output]")
        for k, c in report["codes"].items():
            print(
                f"{k:>4}  {c['p']:.3f}  {c['d_eye'][0]:7.3f} {c['d_eye'][1]:7.3f}   "
                f"{c['d_head'][0]:7.3f} {c['d_head'][1]:7.3f} {c['d_head'][2]:7.3f}"
            )
        counts = np.bincount([s["code"] for s in report["samples"]], minlength=len(probs))
        print("sampled codes:", {k: int(c) for k, c in enumerate(counts) if c})
    return 0


def cmd_plot(args: argparse.Namespace) -> int:
    from services.motion.plots import plot_curves, plot_diversity
    from services.motion.shift import MotionGenerator

    _at_least(args, 0, "min_prob")
    if args.curves:
        curves = json.loads(Path(args.curves).read_text())
        print(f"wrote {plot_curves(curves['stage1'], curves['stage2'], curves.get('baseline', []), args.out)}")
        return 0
    gen = MotionGenerator.from_checkpoint(_checkpoint(args), _robot(args))
    print(f"wrote {plot_diversity(gen, args.out, args.min_prob)}")
    return 0


def cmd_bench(args: argparse.Namespace) -> int:
    from services.motion.bench import run_bench

    _at_least(args, 1, "shifts", "epochs", "prior_epochs", "samples")
    report = run_bench(
        _robot(args), args.shifts, args.epochs, args.prior_epochs, args.samples, args.seed, _checkpoint(args)
    )
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(_json(report) + "\n")
    print(report["summary"])
    print(f"wrote {out}")
    return 0


# --------------------------------------------------------------------------- registration


def _common(p: argparse.ArgumentParser) -> None:
    p.add_argument("--robot-model", dest="robot_model", help="robot model file name or path (default: --robot or head)")


def register(cli: Any) -> None:
    from services.motion.synthetic import DEFAULT_CODES, DEFAULT_SAMPLES

    p = cli.add("motion", "generate synthetic gaze shifts or import a recording (CSV)", cmd_dataset, group="dataset")
    _common(p)
    p.add_argument("--out", required=True, help="output CSV file")
    p.add_argument(
        "--samples", type=int, default=DEFAULT_SAMPLES, help=f"number of gaze shifts (default {DEFAULT_SAMPLES})"
    )
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--import", dest="import_file", metavar="FILE", help="convert a recording instead of generating")
    p.add_argument(
        "--format", choices=["shifts", "timeseries"], default="shifts", help="recording layout (see docs/motion.md)"
    )
    p.add_argument("--degrees", action="store_true", help="the recording's angles are in degrees")
    p.add_argument(
        "--assumed-distance", type=float, default=1.0, help="target distance (m) when a recording has no target columns"
    )

    p = cli.add("motion", "train the VQ-VAE, its prior and the regression baseline", cmd_train, group="train")
    _common(p)
    p.add_argument("--data", help="data CSV (default: generate --samples shifts with --seed)")
    p.add_argument("--out", required=True, help="checkpoint directory to write")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--samples", type=int, default=DEFAULT_SAMPLES)
    p.add_argument("--epochs", type=int, default=200, help="stage 1 and baseline epochs (paper: 200)")
    p.add_argument("--prior-epochs", type=int, default=100, help="stage 2 epochs (paper: 100)")
    p.add_argument(
        "--codes",
        type=int,
        default=DEFAULT_CODES,
        help=f"codebook size K (default {DEFAULT_CODES}, fitted to the synthetic population; paper: 10)",
    )
    p.add_argument("--threads", type=int, default=1, help="torch CPU threads (1 is fastest for these small networks)")
    p.add_argument("--no-progress", action="store_true", help="no progress bars")
    p.add_argument(
        "--seeds",
        help="train one model per seed (e.g. 0-4 or 0,1,5) and report mean ± sd over them, also on a held-out population",
    )
    p.add_argument("--heldout-seed", type=int, default=7, help="with --seeds: seed of the held-out population")
    p.add_argument("--heldout-samples", type=int, default=DEFAULT_SAMPLES, help="with --seeds: its gaze shifts")
    p.add_argument("--jobs", type=int, default=1, help="with --seeds: seeds trained at the same time (processes)")
    p.add_argument("--json", action="store_true", help="with --seeds: print the summary as JSON")

    p = cli.add("motion", "MGD and gaze error of a checkpoint on a data file", cmd_eval, group="eval")
    _common(p)
    p.add_argument("--checkpoint", help="checkpoint directory (default: the shipped model)")
    p.add_argument("--data", required=True, help="data CSV")
    p.add_argument("--seed", type=int, default=0, help="seed of the best-of-10 sampling")
    p.add_argument("--json", action="store_true")

    p = cli.add("motion", "prior probabilities and sampled codes for one condition", cmd_sample, group="sample")
    _common(p)
    p.add_argument("--checkpoint")
    p.add_argument(
        "--eye", type=float, nargs=2, metavar=("YAW", "PITCH"), help="eye pose relative to the head (rad; --degrees)"
    )
    p.add_argument("--head", type=float, nargs=3, metavar=("YAW", "PITCH", "ROLL"), help="head pose (rad; --degrees)")
    p.add_argument(
        "--target", type=float, nargs=3, metavar=("X", "Y", "Z"), required=True, help="target in the base frame (m)"
    )
    p.add_argument("--n", type=int, default=20, help="number of samples")
    p.add_argument("--temperature", type=float, default=1.0)
    p.add_argument("--seed", type=int, default=None)
    p.add_argument("--refine-eyes", dest="refine_eyes", action=argparse.BooleanOptionalAction, default=True)
    p.add_argument("--degrees", action="store_true", help="angles in and out in degrees")
    p.add_argument("--json", action="store_true")

    p = cli.add(
        "motion", "draw the codes with p > 5%% for fixed conditions (Fig. 6), or redraw curves", cmd_plot, group="plot"
    )
    _common(p)
    p.add_argument("--checkpoint")
    p.add_argument("--out", required=True, help="PNG file")
    p.add_argument("--min-prob", type=float, default=0.05)
    p.add_argument("--curves", help="redraw Fig. 5 from a checkpoint's curves.json instead")

    p = cli.add(
        "motion", "inference latency and training time beside the regression baseline", cmd_bench, group="bench"
    )
    _common(p)
    p.add_argument("--checkpoint", help="checkpoint for the latency part (default: the shipped model)")
    p.add_argument("--out", default=DEFAULT_BENCH_OUT)
    p.add_argument("--shifts", type=int, default=5000, help="timed shifts per path")
    p.add_argument("--epochs", type=int, default=200)
    p.add_argument("--prior-epochs", type=int, default=100)
    p.add_argument("--samples", type=int, default=DEFAULT_SAMPLES)
    p.add_argument("--seed", type=int, default=0)
