"""What the parts of the rule reasoner share: its settings, its state, and the operations on them that
several parts need (canonical ids, names, reachability, adding and ageing cues)."""

from __future__ import annotations

from services.reasoner.rules.model import Cue, State
from services.reasoner.rules.settings import RuleSettings


class Context:
    """The settings and the state of one reasoner; ``reset`` replaces the state, so parts read it from here."""

    def __init__(self, settings: RuleSettings | None = None):
        self.settings = settings or RuleSettings()
        self.state = State()

    def reset(self) -> None:
        self.state = State()

    def canonical(self, track: str) -> str:
        return self.state.alias.get(track, track)

    def name(self, canonical: str) -> str:
        info = self.state.tracks.get(canonical)
        if info is None:
            return f"track {canonical}"
        label = info.label if info.label and info.label != info.category else info.category
        return f"{info.category} '{label}'" if label != info.category else f"{label} (track {canonical})"

    def reachable(self, canonical: str) -> bool:
        info = self.state.tracks.get(canonical)
        return info is not None and self.state.cycle - info.last_seen <= self.settings.hold_missing

    def best_cue(self, canonical: str) -> Cue | None:
        st = self.state
        cues = [c for c in st.cues.values() if c.track == canonical]
        return max(cues, key=lambda c: c.effective(st.cycle, self.settings.decay), default=None)

    def add_cue(
        self, kind: str, track: str, why: str, strength: float | None = None, actor: str = "", ambiguous: bool = False
    ) -> None:
        st = self.state
        value = self.settings.strengths[kind] if strength is None else strength
        old = st.cues.get((kind, track))
        first = old.first if old is not None and st.cycle - old.cycle <= 1 else st.cycle
        st.cues[(kind, track)] = Cue(kind, track, value, st.cycle, why, actor, first, ambiguous)

    def expire_cues(self) -> None:
        """Forget cues, looks, gazes and deictic phrases older than their windows."""
        st, s = self.state, self.settings
        st.cues = {k: c for k, c in st.cues.items() if st.cycle - c.cycle <= s.hold_cycles}
        horizon = st.cycle - s.look_window
        st.looks = [look for look in st.looks if look[0] > horizon]
        st.gaze = {who: g for who, g in st.gaze.items() if st.cycle - g[0] <= s.look_persist}
        st.deictic = {who: c for who, c in st.deictic.items() if st.cycle - c <= 1}


class Part:
    """One piece of the reasoner, working on the shared context."""

    def __init__(self, ctx: Context):
        self.ctx = ctx

    @property
    def state(self) -> State:
        return self.ctx.state

    @property
    def settings(self) -> RuleSettings:
        return self.ctx.settings
