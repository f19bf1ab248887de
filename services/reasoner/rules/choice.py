"""The choice among tracks under the live cues, and taking a choice as the current target.

A cue keeps its grip for ``hold_cycles`` cycles, decaying by ``decay`` per cycle; the current
target gets a persistence bonus. The strongest track wins; between equal ones a detected
candidate beats a missing one, and when a cue is ambiguous (two objects match the words, two
targets share the lookers) the robot looks at each in turn. Below ``min_score`` idle behaviour
decides (``services.reasoner.rules.idle``).
"""

from __future__ import annotations

import math

from services.reasoner.rules.context import Context, Part
from services.reasoner.rules.decision import Decision, decision
from services.reasoner.rules.idle import Idle
from services.reasoner.rules.model import TIE_EPS


class Choice(Part):
    """Scores the tracks, picks one (or lets idle behaviour pick) and keeps the current target."""

    def __init__(self, ctx: Context):
        super().__init__(ctx)
        self.idle = Idle(ctx)

    def decide(self) -> Decision:
        """The best track under the current cues, or idle behaviour."""
        st, s = self.state, self.settings
        raw = self._scores()
        scores = dict(raw)
        if st.target is not None and st.target in scores:
            scores[st.target] += s.persistence_bonus
        if scores:
            best = max(scores, key=lambda t: (scores[t], t in st.present, t == st.target))
            if scores[best] >= s.min_score:
                return self._cued(best, raw, scores)
        return self.idle.decide(scores)

    def commit(self, canonical: str | None, regularity: str = "none") -> None:
        """Take ``canonical`` as the current target (whoever chose it: rules or a VLM)."""
        st = self.state
        if canonical is None:
            return
        cued = regularity in ("H1", "H2", "H3", "H4")
        if canonical != st.target or cued:
            st.dwell = 0
        else:
            st.dwell += 1
        if canonical != st.target and regularity != "idle":
            st.glance_return = None
        st.target = canonical
        info = st.tracks.get(canonical)
        if info is not None:
            info.last_targeted = st.cycle

    def _cued(self, best: str, raw: dict[str, float], scores: dict[str, float]) -> Decision:
        """The decision for the best-scored track, or another reading of its ambiguous cue."""
        best, other_reading = self._break_tie(best, raw)
        cue = self.ctx.best_cue(best)
        name = self.ctx.name(best)
        if cue is not None:
            why = cue.why + (", another reading of the same cue" if other_reading else "")
            return decision(self.state, best, cue.regularity, f"{name} {why}", scores)
        return decision(self.state, best, "persist", f"keeps looking at {name}", scores)

    def _scores(self) -> dict[str, float]:
        """Per track: the strongest cue of each regularity, combined as independent evidence
        (1 - prod(1 - s)); without the persistence bonus."""
        st, s = self.state, self.settings
        best: dict[str, dict[str, float]] = {}
        for cue in st.cues.values():
            if not self.ctx.reachable(cue.track):
                continue
            family = best.setdefault(cue.track, {})
            family[cue.regularity] = max(family.get(cue.regularity, 0.0), cue.effective(st.cycle, s.decay))
        return {track: 1.0 - math.prod(1.0 - v for v in fam.values()) for track, fam in best.items()}

    def _break_tie(self, best: str, raw: dict[str, float]) -> tuple[str, bool]:
        """Between equally scored readings of an ambiguous cue, one not yet looked at since the cue
        began; True when that replaced ``best``."""
        st = self.state
        cue = self.ctx.best_cue(best)
        if cue is None or not cue.ambiguous:
            return best, False
        tied = [t for t, v in raw.items() if v >= raw[best] - TIE_EPS and t in st.present]
        unvisited = [t for t in tied if self._cue_unvisited(t, cue.kind)]
        if best in unvisited or not unvisited:
            return best, False
        return min(unvisited), True

    def _cue_unvisited(self, track: str, kind: str) -> bool:
        cue = self.state.cues.get((kind, track))
        info = self.state.tracks.get(track)
        return cue is not None and cue.ambiguous and info is not None and info.last_targeted < cue.first
