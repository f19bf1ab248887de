"""``rgs eval system``: the paper's Table I at sensor level — scenarios rendered to pixels and
sound, the real perception models on them, then the reasoner with its memory, scored as the
paper does (correct when the expected target is chosen at t0+1 or t0+2).

Two modes:

* offline (default, quick checks): perception's offline pipeline
  (``services.perception.evaluate.run_scenario``: every frame, as fast as the models run,
  waiting for speech recognition at each window close) feeds each cycle's scene to a
  ``Reasoner`` with a ``MemoryBuffer``, in one process and without the bus;
* ``--live`` (``services.system_live``): the real processes through a router, the scenario
  rendered in real time by the capture service, nothing waited for beyond the cycle; the
  figures of the running robot, with per-stage latencies and skipped inputs.

In both, a chosen track is named by the scenario entity under it in the renderer's instance
labels of that cycle's final frame (``track_map``), so no simulator ground truth is involved,
and perception's per-cue detection (``services.perception.evaluate.score``) is reported beside
the table (speech in time, speaker found, ...).
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import time
from collections import defaultdict
from pathlib import Path
from typing import Any

from simulation import SUITE_DIR

log = logging.getLogger(__name__)
OFFLINE_FPS = 10.0  # rendered frames per second offline (every one sampled at the default 10 Hz)
LIVE_FPS = 15.0  # the capture service's frame rate


def chosen_entities(run: Any, targets: dict[int, Any]) -> tuple[list[str], list[str]]:
    """(entity chosen, target source) per cycle of ``run``'s scenario: the scenario id under the
    chosen track in its cycle's final frame (else the track's most frequent id), "hold" for no
    mark, "" for a cycle without a target."""
    from services.perception.evaluate import track_map

    per_cycle, overall = track_map(run)
    chosen, sources = [], []
    for cycle in range(run.scenario.cycles):
        target = targets.get(cycle)
        if target is None:
            chosen.append("")
            sources.append("")
            continue
        track = target.track_id or ""
        entity = per_cycle.get(cycle, {}).get(track) or overall.get(track, "")
        chosen.append("hold" if target.mark is None else entity)
        sources.append(target.source)
    return chosen, sources


def make_trial(scenario: Any, chosen: list[str], sources: list[str], fallbacks: int = 0) -> Any:
    """The scored Trial: correct when the expected entity is chosen at t0+1 or t0+2."""
    from services.reasoner.evaluate import Trial

    expect = scenario.expect
    window = [t for t in (expect.t0 + 1, expect.t0 + 2) if t < len(chosen)]
    correct = any(chosen[t] == expect.target for t in window)
    return Trial(scenario.name, scenario.regularity, expect.t0, expect.target, chosen, sources, correct, fallbacks)


def cue_rates(tallies: dict[str, Any]) -> dict[str, Any]:
    """Perception's per-cue tallies as plain dicts (``services.perception.evaluate.Tally``)."""
    return {cue: t.as_dict() for cue, t in tallies.items() if t.cues or t.false_events}


def run_trial(scenario: Any, make_reasoner: Any, fps: float = OFFLINE_FPS, seed: int = 0, k: int = 10) -> Any:
    """Render, perceive and reason over one scenario offline; the scored Trial."""
    trial, _ = run_trial_details(scenario, make_reasoner, fps=fps, seed=seed, k=k)
    return trial


def run_trial_details(
    scenario: Any, make_reasoner: Any, fps: float = OFFLINE_FPS, seed: int = 0, k: int = 10
) -> tuple[Any, dict[str, Any]]:
    """``run_trial`` plus perception's per-cue tallies of the run."""
    from common.history import MemoryBuffer
    from services.perception.evaluate import run_scenario, score

    run = run_scenario(scenario, fps=fps, seed=seed)
    reasoner = make_reasoner()
    memory = MemoryBuffer(k)
    targets = {}
    try:
        for scene in sorted(run.scenes, key=lambda s: s.cycle):
            target = reasoner.reason(scene, memory.history(before=scene.cycle))
            memory.add_scene(scene)
            memory.add_target(target)
            targets[scene.cycle] = target
        fallbacks = reasoner.stats["fallback"]
    finally:
        reasoner.close()
    chosen, sources = chosen_entities(run, targets)
    return make_trial(scenario, chosen, sources, fallbacks), score(run)


def trial_line(n: int, total: int, trial: Any) -> str:
    return (
        f"[{n}/{total}] {trial.scenario}: expected {trial.expected} at {trial.t0 + 1}/{trial.t0 + 2}, "
        f"chose {trial.chosen[trial.t0 + 1 : trial.t0 + 3]} -> {'correct' if trial.correct else 'wrong'}"
    )


def merge_cues(per_trial: list[dict[str, Any]]) -> dict[str, Any]:
    """Per-cue tallies summed over trials (hits, cues, rates)."""
    from services.perception.evaluate import Tally

    totals: dict[str, Tally] = defaultdict(Tally)
    for tallies in per_trial:
        for cue, t in tallies.items():
            totals[cue].merge(t)
    return cue_rates(dict(sorted(totals.items())))


def format_cues(cues: dict[str, Any]) -> str:
    parts = []
    for cue, t in cues.items():
        extra = "".join(f", {k[:-5]} {v:.2f}" for k, v in t.items() if k.endswith("_rate") and v is not None)
        parts.append(f"{cue} {t['hits']}/{t['cues']}{extra}")
    return "perception cues: " + "; ".join(parts)


def cmd_eval_system(args: argparse.Namespace) -> int:
    from common.cli import file_config
    from common.config import load_settings
    from services.perception.evaluate import pick
    from services.reasoner.core import Reasoner
    from services.reasoner.evaluate import SuiteResult, format_table
    from services.reasoner.settings import Settings as ReasonerSettings

    scenarios = [s for s in pick(args.suite, args.limit) if s.expect is not None and s.regularity != "none"]
    if args.live:
        from services.system_live import run_live

        return run_live(args, scenarios)
    fps = args.fps or OFFLINE_FPS
    started = time.monotonic()
    settings = load_settings(ReasonerSettings, "reasoner", file_config(args), {"backend": args.reasoner})
    result = SuiteResult()
    tallies = []
    for n, scenario in enumerate(scenarios, 1):
        trial, cues = run_trial_details(scenario, lambda: Reasoner(settings), fps=fps, seed=args.seed)
        result.trials.append(trial)
        tallies.append(cues)
        print(trial_line(n, len(scenarios), trial), flush=True)
    table = result.table()
    title = f"Sensor-level gaze-target selection: rendered scenes, real perception, reasoner={args.reasoner}"
    out = Path(args.out or "out/eval/system.json")
    out.parent.mkdir(parents=True, exist_ok=True)
    cues = merge_cues(tallies)
    out.write_text(
        json.dumps(
            {
                "mode": "offline",
                "table": table,
                "fps": fps,
                "seed": args.seed,
                "reasoner": args.reasoner,
                "cues": cues,
                "seconds": round(time.monotonic() - started, 1),
                "load_average": [round(v, 2) for v in os.getloadavg()],
                "trials": [vars(t) for t in result.trials],
            },
            indent=2,
        )
        + "\n"
    )
    print(format_table(table, title))
    print(format_cues(cues))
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
    p.add_argument(
        "--fps",
        type=float,
        default=None,
        help=f"rendered frames per second (default {OFFLINE_FPS:g} offline, the capture's {LIVE_FPS:g} live)",
    )
    p.add_argument("--seed", type=int, default=0)
    p.add_argument(
        "--out", default=None, help="JSON file (default out/eval/system.json, live: out/eval/system-live.json)"
    )
    p.add_argument("--json", action="store_true", help="also print the table as JSON")
    p.add_argument(
        "--live",
        action="store_true",
        help="run the real services (router, capture in real time, perception, memory, reasoner) per scenario",
    )
    p.add_argument(
        "--render-realtime",
        action="store_true",
        help="live: the capture renders each frame as it plays it (about a core of the host taken from the"
        " services, which a camera on its own board does not take); default: every frame is rendered before"
        " the scenario's clock starts, then played back in real time",
    )
    p.add_argument("--start-timeout", type=float, default=120.0, help="live: seconds to wait for each service")
    p.add_argument("--grace", type=float, default=20.0, help="live: seconds past a scenario's length before giving up")
