"""Fault injection: which replies of which servo the simulator spoils, counted or at a rate."""

from __future__ import annotations

import random
from dataclasses import dataclass, field

FAULTS = ("drop", "corrupt", "late", "vanish")


@dataclass
class FaultPlan:
    """Which replies to spoil. Counted faults per id (``None`` count = until cleared) and rates."""

    counted: dict[int, dict[str, int | None]] = field(default_factory=dict)
    rates: dict[str, float] = field(default_factory=dict)
    late_s: float = 0.05
    rng: random.Random = field(default_factory=lambda: random.Random(0))

    def take(self, servo_id: int, kind: str) -> bool:
        """Whether the next reply of ``servo_id`` suffers ``kind`` (consumes one count)."""
        per_id = self.counted.get(servo_id, {})
        if kind in per_id:
            left = per_id[kind]
            if left is None:
                return True
            if left > 0:
                per_id[kind] = left - 1
                if per_id[kind] == 0:
                    del per_id[kind]
                return True
        rate = self.rates.get(kind, 0.0)
        return rate > 0 and self.rng.random() < rate
