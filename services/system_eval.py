"""``rgs eval system``: the paper's Table I at sensor level — scenarios rendered to pixels and
sound, the real perception models on them, then the reasoner with its memory, scored as the
paper does (correct when the expected target is chosen at t0+1 or t0+2).

This is a cross-service tool like the demo: it runs perception's offline pipeline
(``services.perception.evaluate.run_scenario``) and feeds each cycle's scene to a
``Reasoner`` with a ``MemoryBuffer``, in one process and without the bus. A chosen track is
named by the scenario entity under it in the renderer's instance labels of that cycle's final
frame (``track_map``), so no simulator ground truth is involved.
"""

from __future__ import annotations

import argparse
import json
import logging
from pathlib import Path
from typing import Any

from simulation import SUITE_DIR

log = logging.getLogger(__name__)


def run_trial(scenario: Any, make_reasoner: Any, fps: float = 10.0, seed: int = 0, k: int = 10) -> Any:
    """Render, perceive and reason over one scenario; the scored Trial."""
    from common.history import MemoryBuffer
    from services.perception.evaluate import run_scenario, track_map
    from services.reasoner.evaluate import Trial

    run = run_scenario(scenario, fps=fps, seed=seed)
    per_cycle, overall = track_map(run)
    reasoner = make_reasoner()
    memory = MemoryBuffer(k)
    chosen, sources = [], []
    try:
        for scene in sorted(run.scenes, key=lambda s: s.cycle):
            target = reasoner.reason(scene, memory.history(before=scene.cycle))
            memory.add_scene(scene)
            memory.add_target(target)
            track = target.track_id or ""
            entity = per_cycle.get(scene.cycle, {}).get(track) or overall.get(track, "")
            chosen.append("hold" if target.mark is None else entity)
            sources.append(target.source)
        fallbacks = reasoner.stats["fallback"]
    finally:
        reasoner.close()
    expect = scenario.expect
    window = [t for t in (expect.t0 + 1, expect.t0 + 2) if t < len(chosen)]
    correct = any(chosen[t] == expect.target for t in window)
    return Trial(scenario.name, scenario.regularity, expect.t0, expect.target, chosen, sources, correct, fallbacks)


def cmd_eval_system(args: argparse.Namespace) -> int:
    from common.cli import file_config
    from common.config import load_settings
    from services.perception.evaluate import pick
    from services.reasoner.core import Reasoner, ReasonerSettings
    from services.reasoner.evaluate import SuiteResult, format_table

    settings = load_settings(ReasonerSettings, "reasoner", file_config(args), {"backend": args.reasoner})
    scenarios = [s for s in pick(args.suite, args.limit) if s.expect is not None and s.regularity != "none"]
    result = SuiteResult()
    for n, scenario in enumerate(scenarios, 1):
        trial = run_trial(scenario, lambda: Reasoner(settings), fps=args.fps, seed=args.seed)
        result.trials.append(trial)
        print(
            f"[{n}/{len(scenarios)}] {scenario.name}: expected {trial.expected} at {trial.t0 + 1}/{trial.t0 + 2}, "
            f"chose {trial.chosen[trial.t0 + 1 : trial.t0 + 3]} -> {'correct' if trial.correct else 'wrong'}",
            flush=True,
        )
    table = result.table()
    title = f"Sensor-level gaze-target selection: rendered scenes, real perception, reasoner={args.reasoner}"
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(
        json.dumps(
            {
                "table": table,
                "fps": args.fps,
                "seed": args.seed,
                "reasoner": args.reasoner,
                "trials": [vars(t) for t in result.trials],
            },
            indent=2,
        )
        + "\n"
    )
    print(format_table(table, title))
    print(f"wrote {out}")
    if args.json:
        print(json.dumps(table))
    return 0


def register(cli: Any) -> None:
    p = cli.add(
        "system",
        "Table I at sensor level: rendered scenes, real perception, then the reasoner",
        cmd_eval_system,
        group="eval",
    )
    p.add_argument("--suite", default=str(SUITE_DIR))
    p.add_argument("--limit", type=int, default=None, help="at most N scenarios per regularity")
    p.add_argument("--reasoner", choices=["rules", "vlm", "auto"], default="rules")
    p.add_argument("--fps", type=float, default=10.0, help="rendered frames per second")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", default="out/eval/system.json")
    p.add_argument("--json", action="store_true", help="also print the table as JSON")
