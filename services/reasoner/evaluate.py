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

from common.messages import GazeTarget
from common.scenario import Scenario
from services.memory.buffer import MemoryBuffer
from services.reasoner.core import Reasoner
from services.reasoner.simulator import NoiseConfig, simulate

SUITE = Path(__file__).resolve().parent / "suite"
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


def run_trial(scenario: Scenario, reasoner: Reasoner, noise: NoiseConfig, seed: int, render: bool = False,
              k: int = 10) -> Trial:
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
    return Trial(scenario.name, scenario.regularity, expect.t0, expect.target, chosen, sources, correct,
                 reasoner.stats["fallback"] - before)


def evaluate(scenarios: Iterable[Scenario], make_reasoner: Callable[[], Reasoner], noise: NoiseConfig | None = None,
             seed: int = 0, render: bool = False) -> SuiteResult:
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
