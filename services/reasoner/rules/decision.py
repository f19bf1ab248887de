"""The rule reasoner's decision for a cycle, as perception names the chosen track.

Missing detections: a chosen track that is missing from this cycle's candidates but was seen
within ``hold_missing`` cycles is held at its last known place (``hold``).
"""

from __future__ import annotations

from dataclasses import dataclass, field

from services.reasoner.rules.model import State


@dataclass
class Decision:
    """The rule reasoner's choice for one cycle."""

    cycle: int
    track: str | None  # the track id as perception names it this cycle (None: nothing to look at)
    canonical: str | None
    mark: int | None
    regularity: str
    reason: str
    hold: bool = False
    scores: dict[str, float] = field(default_factory=dict)


def decision(st: State, canonical: str, regularity: str, reason: str, scores: dict[str, float]) -> Decision:
    """Look at ``canonical``: at its mark when it is detected, else held at its last place."""
    cand = st.present.get(canonical)
    if cand is None:
        info = st.tracks[canonical]
        return Decision(
            st.cycle,
            canonical,
            canonical,
            None,
            regularity,
            f"{reason}; not detected this cycle, holding its last place (cycle {info.last_seen})",
            hold=True,
            scores=scores,
        )
    return Decision(st.cycle, cand.track_id, canonical, cand.mark, regularity, f"[{cand.mark}] {reason}", scores=scores)
