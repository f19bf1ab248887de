"""H3 cues: turn-taking over a cycle's voices.

The reasoner keeps who holds the floor. A new voice after another's takes the turn (several
at once: the one heard least lately); the holder who keeps talking is a weaker cue;
back-channels ("oh", "hmm") take no turn; the previous holder heard again within
``return_window`` cycles of losing the turn takes it back only when heard twice (a single such
cycle is more often speech misattributed by the speaker detector than a turn).
"""

from __future__ import annotations

import math

from services.reasoner.rules.context import Part
from services.reasoner.rules.model import Talk
from services.reasoner.text import is_backchannel


class Turns(Part):
    """Who holds the floor, and the speaker cues that follow from it."""

    def turns(self, talk: dict[str, Talk]) -> None:
        """Turn-taking over this cycle's voices (see the module docstring)."""
        st = self.state
        voices = {a: t for a, t in talk.items() if a and (t.voiced or t.words) and not t.late}
        if not voices:
            return
        turns = [a for a, t in voices.items() if not is_backchannel(t.words)]
        holder = st.floor
        takers = self._takers([a for a in turns if a != holder])
        if takers:
            self._take_turn(holder, takers, voices)
        if holder is not None and holder in turns:
            self._holder_speaks(holder, voices[holder])
        for actor in voices:
            self.spoke(actor, st.cycle)

    def spoke(self, actor: str, cycle: int) -> None:
        info = self.state.tracks.get(actor)
        if info is not None:
            info.last_spoke = cycle

    def _takers(self, claimants: list[str]) -> list[str]:
        """The claimants who take the turn; a previous holder heard once right after losing it only speaks."""
        st = self.state
        takers = []
        for actor in claimants:
            if self._returning(actor):
                st.return_attempt = (actor, st.cycle)
                self.ctx.add_cue("speaker", actor, "speaks again right after losing the turn")
            else:
                takers.append(actor)
        return takers

    def _take_turn(self, holder: str | None, takers: list[str], voices: dict[str, Talk]) -> None:
        """The voice heard least lately takes the floor from ``holder``; the other takers only speak."""
        st, s = self.state, self.settings
        new = max(takers, key=lambda a: (self._silence(a), voices[a].onset))
        fresh_voice = self._silence(new) > s.speaker_memory
        strength = (
            s.strengths["speaker_switch"] + (0.05 if fresh_voice else 0.0) + 0.02 * min(1.0, voices[new].onset / 1.5)
        )
        self.ctx.add_cue("speaker_switch", new, "started speaking (turn-taking)", strength)
        st.floor_prev, st.floor, st.floor_since, st.return_attempt = holder, new, st.cycle, None
        for other in takers:
            if other != new:
                self.ctx.add_cue("speaker", other, "speaks at the same time")

    def _holder_speaks(self, holder: str, voice: Talk) -> None:
        """The holder of the floor before this cycle is heard: over a new turn, again after a gap, or on."""
        st, s = self.state, self.settings
        if holder != st.floor:
            self.ctx.add_cue("speaker", holder, "keeps speaking over the new turn")
        elif self._silence(holder) > s.turn_gap:
            strength = s.strengths["speaker_switch"] + 0.02 * min(1.0, voice.onset / 1.5)
            self.ctx.add_cue("speaker_switch", holder, "started speaking again (turn-taking)", strength)
            st.floor_since = st.cycle
        elif ("speaker_switch", holder) not in st.cues or st.cues[("speaker_switch", holder)].cycle != st.cycle:
            self.ctx.add_cue("speaker", holder, "keeps speaking")

    def _returning(self, actor: str) -> bool:
        """The previous holder heard once right after losing the turn (a second time takes it back)."""
        st, s = self.state, self.settings
        if actor != st.floor_prev or st.cycle - st.floor_since > s.return_window:
            return False
        return st.return_attempt is None or st.return_attempt[0] != actor or st.return_attempt[1] != st.cycle - 1

    def _silence(self, actor: str) -> float:
        """Cycles since ``actor`` last spoke (infinite if never)."""
        info = self.state.tracks.get(actor)
        last = info.last_spoke if info else None
        return math.inf if last is None else float(self.state.cycle - last)
