"""Commands of the reasoner package: eval reasoning, bench reasoning, dataset reasoning-suite / simulate."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from simulation import SUITE_DIR

DEFAULT_SUITE = SUITE_DIR
NOISE_CHOICES = ["default", "none", "heavy", "perception"]  # simulation.observations.NOISE_PRESETS


def register(cli) -> None:
    p = cli.add(
        "reasoning", "score a reasoner on an H1-H4 scenario suite (the paper's Table I)", cmd_eval, group="eval"
    )
    p.add_argument(
        "--suite", default=str(DEFAULT_SUITE), help="folder of scenario YAML files (default: the public suite)"
    )
    p.add_argument("--reasoner", choices=["rules", "vlm"], default="rules")
    p.add_argument("--seed", type=int, default=0, help="noise seed (default 0)")
    p.add_argument("--seeds", help="sweep several noise seeds ('0-9', '0,3,5'): per-seed tables and min/median/max")
    p.add_argument(
        "--noise",
        choices=NOISE_CHOICES,
        default="default",
        help="simulator noise preset (perception: default noise, perception-style labels and speech timing)",
    )
    p.add_argument("--json", action="store_true", help="print the JSON table on stdout (Table I goes to stderr)")
    p.add_argument(
        "--out", help="also write per-trial details (with --seeds: per-seed tables and the summary) to this JSON file"
    )
    _vlm_flags(p)

    p = cli.add("reasoning", "per-cycle reasoner overhead beyond the VLM call (JSON file)", cmd_bench, group="bench")
    p.add_argument("--suite", default=str(DEFAULT_SUITE))
    p.add_argument("--per", type=int, default=6, help="scenarios per regularity (default 6)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", default="out/bench/reasoning.json")

    p = cli.add("reasoning-suite", "write the seeded public H1-H4 scenario suite", cmd_suite, group="dataset")
    p.add_argument("--out", default=str(DEFAULT_SUITE), help="output folder (default: the shipped suite)")
    p.add_argument("--seed", type=int, default=6)
    p.add_argument("--per", type=int, default=24, help="scenarios per regularity (default 24)")

    p = cli.add(
        "simulate",
        "print the SceneObservations the simulator makes of a scenario (JSON lines)",
        cmd_simulate,
        group="dataset",
    )
    p.add_argument("scenario", help="scenario YAML file")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--noise", choices=NOISE_CHOICES, default="default")


def _vlm_flags(p: argparse.ArgumentParser) -> None:
    from common.cli import add_settings_arguments
    from services.reasoner.settings import Settings

    add_settings_arguments(
        p,
        Settings,
        title="VLM (for --reasoner vlm; also config section 'reasoner' and RGS_REASONER_*)",
        include=("preset", "base_url", "model", "api_key_env", "budget_s", "template"),
    )


def cmd_eval(args: argparse.Namespace) -> int:
    from common.cli import file_config
    from common.config import load_settings
    from common.scenario import load_suite
    from services.reasoner.core import Reasoner
    from services.reasoner.evaluate import evaluate, format_table, write_details
    from services.reasoner.settings import Settings as ReasonerSettings
    from simulation.observations import NoiseConfig

    flags = {k: v for k, v in vars(args).items() if k not in ("reasoner", "seed", "json", "out", "suite", "noise")}
    settings = load_settings(ReasonerSettings, "reasoner", file_config(args), {**flags, "backend": args.reasoner})
    probe = Reasoner(settings)  # fails early on a bad VLM config
    probe.close()
    scenarios = load_suite(args.suite)
    if args.seeds:
        return _sweep(args, scenarios, settings)
    result = evaluate(
        scenarios, lambda: Reasoner(settings), NoiseConfig.preset(args.noise), args.seed, render=args.reasoner == "vlm"
    )
    table = result.table()
    title = f"Gaze-target selection, reasoner={args.reasoner}, suite={args.suite}, noise={args.noise}, seed={args.seed}"
    print(format_table(table, title), file=sys.stderr if args.json else sys.stdout)
    if args.json:
        print(json.dumps(table))
    if args.out:
        write_details(
            result,
            args.out,
            {
                "reasoner": args.reasoner,
                "suite": str(args.suite),
                "seed": args.seed,
                "noise": args.noise,
                "model": settings.model,
            },
        )
    return 0


def _sweep(args: argparse.Namespace, scenarios, settings) -> int:
    from services.reasoner.core import Reasoner
    from services.reasoner.evaluate import evaluate, format_sweep, format_table, parse_seeds, sweep_summary
    from simulation.observations import NoiseConfig

    try:
        seeds = parse_seeds(args.seeds)
    except ValueError as exc:
        print(f"rgs eval reasoning: {exc}", file=sys.stderr)
        return 2
    log = sys.stderr if args.json else sys.stdout
    tables = {}
    for seed in seeds:
        result = evaluate(
            scenarios, lambda: Reasoner(settings), NoiseConfig.preset(args.noise), seed, render=args.reasoner == "vlm"
        )
        tables[seed] = result.table()
        print(format_table(tables[seed], f"seed {seed}"), file=log)
    summary = sweep_summary(tables)
    title = (
        f"Gaze-target selection over seeds {args.seeds}, reasoner={args.reasoner}, suite={args.suite}, "
        f"noise={args.noise}"
    )
    print(format_sweep(summary, title), file=log)
    data = {
        "seeds": seeds,
        "noise": args.noise,
        "reasoner": args.reasoner,
        "suite": str(args.suite),
        "per_seed": {str(k): v for k, v in tables.items()},
        "summary": summary,
    }
    if args.json:
        print(json.dumps(data))
    if args.out:
        Path(args.out).parent.mkdir(parents=True, exist_ok=True)
        Path(args.out).write_text(json.dumps(data, indent=1) + "\n")
    return 0


def _at_least_one(flag: str, value: int) -> None:
    from common.errors import ConfigError

    if value < 1:
        raise ConfigError(f"{flag} must be at least 1, got {value}")


def cmd_bench(args: argparse.Namespace) -> int:
    from services.reasoner.bench import format_bench, run_bench

    _at_least_one("--per", args.per)

    result = run_bench(Path(args.suite), Path(args.out), args.per, args.seed)
    print(format_bench(result))
    print(f"wrote {args.out}")
    return 0


def cmd_suite(args: argparse.Namespace) -> int:
    from simulation.suite_gen import write_suite

    _at_least_one("--per", args.per)

    paths = write_suite(args.out, args.seed, args.per)
    print(f"wrote {len(paths)} scenarios to {args.out}")
    return 0


def cmd_simulate(args: argparse.Namespace) -> int:
    from common.cli import json_default
    from common.messages import to_plain
    from common.scenario import load_scenario
    from simulation.observations import NoiseConfig, simulate

    for sim in simulate(load_scenario(args.scenario), NoiseConfig.preset(args.noise), args.seed):
        print(json.dumps({"scene": to_plain(sim.scene), "truth": sim.truth}, default=lambda v: json_default(v, False)))
    return 0
