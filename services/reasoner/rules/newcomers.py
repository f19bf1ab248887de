"""H2 cues: a newcomer (a person track never seen before, not a re-identified one; weaker for a
low-confidence detection) and a wave."""

from __future__ import annotations

from services.reasoner.rules.context import Part
from services.reasoner.rules.model import TrackInfo


class Newcomers(Part):
    """Newcomer and waving cues."""

    def newcomer(self, info: TrackInfo) -> None:
        st, s = self.state, self.settings
        if info.category != "person" or info.newcomer_cued or info.track not in st.present:
            return
        fresh = info.first_seen > (st.start_cycle or 0) and st.cycle - info.first_seen <= 1
        if fresh and info.confidence >= s.newcomer_min_confidence:
            info.newcomer_cued = True
            strength = s.strengths["newcomer"] * min(1.0, info.confidence / s.newcomer_full_confidence)
            self.ctx.add_cue("newcomer", info.track, "just entered the scene", strength)

    def waving(self, actor: str) -> None:
        self.ctx.add_cue("waving", actor, "is waving")
