"""The simulated tracker: stable, opaque track ids, an occasional switch, and the ground truth behind them."""

from __future__ import annotations

import random
from dataclasses import dataclass, field


@dataclass
class Tracks:
    """Tracker state: entity -> current track id; ids come from a counter (opaque to the reasoner)."""

    rng: random.Random
    current: dict[str, str] = field(default_factory=dict)
    truth: dict[str, str] = field(default_factory=dict)  # track id -> scenario entity id ("" for spurious)
    counter: int = 0

    def new(self, entity: str) -> str:
        self.counter += 1 + self.rng.randrange(3)
        track = f"t{self.counter}"
        self.truth[track] = entity
        if entity:
            self.current[entity] = track
        return track

    def track_of(self, entity: str, category: str, switch: float) -> str:
        """The entity's track id; a person gets a new one with probability ``switch`` (a tracker switch)."""
        track = self.current.get(entity)
        if track is None or (category == "person" and self.rng.random() < switch):
            track = self.new(entity)
        return track
