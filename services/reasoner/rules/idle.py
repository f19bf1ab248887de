"""Idle behaviour: what the robot looks at when no cue is strong enough.

Without cues the robot keeps its target (persistence), engages the most engaged person (the
latest speaker, else the nearest person) and, after ``stare_limit`` cycles on one target,
glances briefly at someone or something else (no staring), then looks back.
"""

from __future__ import annotations

import math

from services.reasoner.rules.context import Part
from services.reasoner.rules.decision import Decision, decision


class Idle(Part):
    """Persistence, glances and engaging the most engaged person."""

    def decide(self, scores: dict[str, float]) -> Decision:
        st, s = self.state, self.settings
        if st.glance_return is not None and self.ctx.reachable(st.glance_return):
            back, st.glance_return = st.glance_return, None
            return decision(st, back, "idle", f"looks back at {self.ctx.name(back)} after a glance", scores)
        if st.target is not None and self.ctx.reachable(st.target):
            if st.dwell + 1 < s.stare_limit:
                return self._persist(scores)
            other = self._glance_target(st.target)
            if other is not None:
                st.glance_return = st.target
                return decision(st, other, "idle", f"glances at {self.ctx.name(other)} (no staring)", scores)
            return self._persist(scores)
        engaged = self._most_engaged()
        if engaged is None:
            return Decision(st.cycle, None, None, None, "none", "nothing to look at", scores=scores)
        return decision(st, engaged, "idle", f"engages {self.ctx.name(engaged)}, the most engaged person", scores)

    def _persist(self, scores: dict[str, float]) -> Decision:
        st = self.state
        return decision(st, st.target, "persist", f"keeps looking at {self.ctx.name(st.target)}", scores)

    def _glance_target(self, current: str) -> str | None:
        st = self.state
        others = [c for c in st.present if c != current]
        if not others:
            return None
        return min(others, key=lambda c: (st.tracks[c].category != "person", st.tracks[c].last_targeted, c))

    def _most_engaged(self) -> str | None:
        st, s = self.state, self.settings
        people = [c for c in st.present if st.tracks[c].category == "person"]
        speakers = [
            c
            for c in people
            if st.tracks[c].last_spoke is not None and st.cycle - st.tracks[c].last_spoke <= s.speaker_memory
        ]
        if speakers:
            return max(speakers, key=lambda c: (c == st.floor, st.tracks[c].last_spoke or 0))
        if people:
            return min(people, key=self._distance)
        return max(st.present, key=lambda c: st.present[c].confidence, default=None)

    def _distance(self, canonical: str) -> float:
        cand = self.state.present[canonical]
        if cand.point_3d is not None:
            return math.hypot(*cand.point_3d)
        box = cand.face_box or cand.box
        return 1.0 / max(1.0, box[2] - box[0])
