"""The simulator's seeded random streams.

Two streams per scenario and seed: ``rng`` draws the base noise, ``prng`` the label and speech
timing noise, so a ``perception`` run sees the same base noise as a ``default`` run of the same
seed. The order of the draws is part of the output: a change of order changes every figure
computed on simulated scenes.
"""

from __future__ import annotations

import hashlib
import random

from common.scenario import Scenario


def scenario_seed(seed: int, name: str) -> int:
    """A stable per-scenario seed (independent of Python's hash randomisation)."""
    digest = hashlib.sha256(f"{seed}:{name}".encode()).digest()
    return int.from_bytes(digest[:8], "little")


class Draws:
    """The random streams of one simulated scenario, and the draws several parts of the simulator share."""

    def __init__(self, scenario: Scenario, seed: int):
        self.rng = random.Random(scenario_seed(seed, scenario.name))
        self.prng = random.Random(scenario_seed(seed, scenario.name + ":perception"))  # label and speech timing noise
        self.cycle_s = scenario.cycle_s

    def chance(self, p: float) -> bool:
        return self.rng.random() < p

    def uniform(self, lo_hi: tuple[float, float]) -> float:
        return self.rng.uniform(*lo_hi)

    def delay(self, late_onset: float) -> int:
        """1 when something is perceived one cycle late, else 0."""
        return 1 if self.rng.random() < late_onset else 0

    def onset(self) -> float:
        """An event's onset within its window, seconds."""
        return round(self.rng.uniform(0.0, self.cycle_s), 3)
