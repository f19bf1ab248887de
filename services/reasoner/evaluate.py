"""Scoring a reasoner on a scenario suite, as the paper does (Table I).

Each scenario is simulated (observation level, seeded noise) and fed cycle by cycle to a
Reasoner, with the history from an in-process MemoryBuffer exactly as the memory service would
serve it. A trial is correct when the target chosen for cycle t0+1 or t0+2 is the expected
entity: the chosen candidate's track must belong to it (a ``hold`` of a missing detection does
not count, as the paper scores the selected candidate).
"""

from __future__ import annotations

import json
from collections.abc import Callable, Iterable
from dataclasses import asdict, dataclass, field
from pathlib import Path

from common.history import MemoryBuffer
from common.messages import GazeTarget
from common.scenario import Scenario
from services.reasoner.core import Reasoner
from simulation import SUITE_DIR
from simulation.observations import NoiseConfig, simulate

SUITE = SUITE_DIR
REGULARITY_NAMES = {
    "H1": "(H1) Deictic orienting of attention",
    "H2": "(H2) Social orienting reflex",
    "H3": "(H3) Turn-taking",
    "H4": "(H4) Responsive joint attention",
}


@dataclass
class Trial:
    scenario: str
    regularity: str
    t0: int
    expected: str
    chosen: list[str]  # the scenario entity chosen at each cycle ("" none/spurious, "hold:<id>" held)
    sources: list[str]
    correct: bool
    fallbacks: int = 0


@dataclass
class SuiteResult:
    trials: list[Trial] = field(default_factory=list)

    def table(self) -> dict[str, dict[str, float | int]]:
        """{"H1": {"clips": n, "correct": c, "rate": r}, ...} (rate in 0..1)."""
        out: dict[str, dict[str, float | int]] = {}
        for reg in sorted({t.regularity for t in self.trials}):
            trials = [t for t in self.trials if t.regularity == reg]
            correct = sum(t.correct for t in trials)
            out[reg] = {"clips": len(trials), "correct": correct, "rate": round(correct / len(trials), 4)}
        return out


def _entity(target: GazeTarget, truth: dict[str, str]) -> str:
    entity = truth.get(target.track_id or "", "")
    if target.source == "hold" and target.mark is None:
        return f"hold:{entity}" if entity else "hold"
    return entity


def run_trial(
    scenario: Scenario, reasoner: Reasoner, noise: NoiseConfig, seed: int, render: bool = False, k: int = 10
) -> Trial:
    """Simulate one scenario through ``reasoner`` and score it."""
    memory = MemoryBuffer(k)
    chosen, sources = [], []
    before = reasoner.stats["fallback"]
    for sim in simulate(scenario, noise, seed, render=render):
        history = memory.history(before=sim.scene.cycle, images=reasoner.settings.previous_image)
        target = reasoner.reason(sim.scene, history)
        memory.add_scene(sim.scene)
        memory.add_target(target)
        chosen.append(_entity(target, sim.truth))
        sources.append(target.source)
    expect = scenario.expect
    window = [t for t in (expect.t0 + 1, expect.t0 + 2) if t < len(chosen)]
    correct = any(chosen[t] == expect.target for t in window)
    return Trial(
        scenario.name,
        scenario.regularity,
        expect.t0,
        expect.target,
        chosen,
        sources,
        correct,
        reasoner.stats["fallback"] - before,
    )


def evaluate(
    scenarios: Iterable[Scenario],
    make_reasoner: Callable[[], Reasoner],
    noise: NoiseConfig | None = None,
    seed: int = 0,
    render: bool = False,
) -> SuiteResult:
    """Score every scenario that has an expectation, a fresh reasoner per scenario."""
    result = SuiteResult()
    for scenario in scenarios:
        if scenario.expect is None or scenario.regularity == "none":
            continue
        reasoner = make_reasoner()
        try:
            result.trials.append(run_trial(scenario, reasoner, noise or NoiseConfig(), seed, render))
        finally:
            reasoner.close()
    return result


def parse_seeds(text: str) -> list[int]:
    """'0-9' or '0,3,5' or '2' -> the seeds (a range includes both ends)."""
    seeds: list[int] = []
    for part in text.split(","):
        part = part.strip()
        lo, sep, hi = part.partition("-")
        if not lo.isdigit() or (sep and not hi.isdigit()):
            raise ValueError(f"bad seed list {text!r}: use e.g. 0-9 or 0,3,5")
        seeds += list(range(int(lo), int(hi) + 1)) if sep else [int(lo)]
    if not seeds:
        raise ValueError(f"bad seed list {text!r}: no seeds")
    return seeds


def sweep_summary(tables: dict[int, dict[str, dict[str, float | int]]]) -> dict[str, dict[str, float | int]]:
    """Per regularity over seeds: trials, correct, pooled rate, min / median / max of the per-seed rates."""
    import statistics

    out: dict[str, dict[str, float | int]] = {}
    for reg in sorted({r for t in tables.values() for r in t}):
        rows = [t[reg] for t in tables.values() if reg in t]
        rates = [float(r["rate"]) for r in rows]
        clips, correct = sum(int(r["clips"]) for r in rows), sum(int(r["correct"]) for r in rows)
        out[reg] = {
            "seeds": len(rows),
            "clips": clips,
            "correct": correct,
            "rate": round(correct / clips, 4),
            "min": min(rates),
            "median": round(statistics.median(rates), 4),
            "max": max(rates),
        }
    return out


def format_sweep(summary: dict[str, dict[str, float | int]], title: str = "") -> str:
    lines = [title] if title else []
    lines.append(f"{'Regularity':<40} {'Trials':>6} {'Rate (%)':>9} {'Min (%)':>8} {'Median (%)':>10} {'Max (%)':>8}")
    lines.append("-" * 86)
    for reg, row in summary.items():
        name = REGULARITY_NAMES.get(reg, reg)
        lines.append(
            f"{name:<40} {row['clips']:>6} {100 * row['rate']:>9.1f} {100 * row['min']:>8.1f} "
            f"{100 * row['median']:>10.1f} {100 * row['max']:>8.1f}"
        )
    return "\n".join(lines)


def format_table(table: dict[str, dict[str, float | int]], title: str = "") -> str:
    """The paper's Table I layout: regularity, clips, correct, success rate (%)."""
    lines = [title] if title else []
    lines.append(f"{'Regularity':<40} {'Clips':>5} {'Correct':>7} {'Success rate (%)':>17}")
    lines.append("-" * 72)
    for reg, row in table.items():
        name = REGULARITY_NAMES.get(reg, reg)
        lines.append(f"{name:<40} {row['clips']:>5} {row['correct']:>7} {100 * row['rate']:>17.1f}")
    return "\n".join(lines)


def write_details(result: SuiteResult, path: str | Path, meta: dict) -> None:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    data = {"meta": meta, "table": result.table(), "trials": [asdict(t) for t in result.trials]}
    path.write_text(json.dumps(data, indent=1) + "\n")
