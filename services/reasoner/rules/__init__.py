"""The rule reasoner: the four gaze regularities, idle behaviour and persistence, as rules.

It reads the same mark-indexed observation a VLM reads (candidates, events, transcript) and
keeps a small state keyed by track id, because marks change every cycle. Each cycle turns
what happened into cues on tracks, each with a strength, one module per regularity:

* H1 ``references``: a pointing gesture, a referring expression heard in speech, or a deictic
  "look at that" from someone looking at something;
* H2 ``newcomers``: a newcomer or a wave;
* H3 ``turns``: who takes or keeps the floor, over the voices ``talk`` attributes;
* H4 ``attention``: joint attention and gaze following.

``tracks`` keeps track identity (undoing tracker switches by position), ``choice`` picks the
strongest track under the live cues, ``idle`` decides without one, ``decision`` names the
choice as perception does; ``model`` holds the state they share, ``settings`` the constants.
"""

from __future__ import annotations

from common.messages import Candidate, InteractionHistory, SceneEvent, SceneObservation
from services.reasoner.rules.attention import Attention
from services.reasoner.rules.choice import Choice
from services.reasoner.rules.context import Context
from services.reasoner.rules.decision import Decision
from services.reasoner.rules.model import CUE_REGULARITY, LABEL_MEMORY, TIE_EPS, Cue, State, TrackInfo
from services.reasoner.rules.newcomers import Newcomers
from services.reasoner.rules.references import References
from services.reasoner.rules.settings import DEFAULT_STRENGTHS, RuleSettings
from services.reasoner.rules.talk import TalkAttribution
from services.reasoner.rules.tracks import TrackBook
from services.reasoner.rules.turns import Turns

__all__ = [
    "CUE_REGULARITY",
    "DEFAULT_STRENGTHS",
    "LABEL_MEMORY",
    "TIE_EPS",
    "Cue",
    "Decision",
    "RuleReasoner",
    "RuleSettings",
    "TrackInfo",
]


class RuleReasoner:
    """Stateful rule-based gaze-target selection; one instance per robot and interaction."""

    def __init__(self, settings: RuleSettings | None = None):
        self.ctx = Context(settings)
        self._tracks = TrackBook(self.ctx)
        self._talk = TalkAttribution(self.ctx)
        self._references = References(self.ctx)
        self._newcomers = Newcomers(self.ctx)
        self._turns = Turns(self.ctx)
        self._attention = Attention(self.ctx)
        self._choice = Choice(self.ctx)

    @property
    def settings(self) -> RuleSettings:
        return self.ctx.settings

    @property
    def state(self) -> State:
        return self.ctx.state

    def reset(self) -> None:
        self.ctx.reset()

    # ------------------------------------------------------------------ public API
    def reason(self, scene: SceneObservation, history: InteractionHistory | None = None) -> Decision:
        """Observe the scene, decide, and take the decision as the current target."""
        if self.state.start_cycle is None and history is not None:
            self.warm_start(history)
        self.observe(scene)
        decision = self.decide()
        self.commit(decision.canonical, decision.regularity)
        return decision

    def warm_start(self, history: InteractionHistory) -> None:
        """Rebuild the state after a restart from the memory's history (previous scene, targets)."""
        if history.previous_scene is not None:
            self.observe(history.previous_scene)
            self.state.cues.clear()
            if history.previous_target and history.previous_target.track_id:
                self.commit(self.canonical(history.previous_target.track_id), history.previous_target.regularity)
        for entry in history.entries:
            for event in entry.events:
                if event.type == "speaking":
                    self._turns.spoke(self.canonical(event.actor), entry.cycle)
                    self.state.floor = self.canonical(event.actor)  # the latest speaker holds the turn

    def canonical(self, track: str) -> str:
        return self.ctx.canonical(track)

    def observe(self, scene: SceneObservation) -> None:
        """Update tracks and cues from one cycle's observation."""
        st = self.state
        if scene.cycle < st.cycle:
            self.reset()  # perception restarted its cycle count: a new interaction
            st = self.state
        if st.start_cycle is None:
            st.start_cycle = scene.cycle
        st.cycle = scene.cycle
        self._tracks.update(scene)
        self.ctx.expire_cues()
        for info in st.tracks.values():
            self._newcomers.newcomer(info)
        events = sorted(scene.events, key=lambda e: e.onset_s)
        for event in events:
            if event.type == "looking":
                self._cue_event(event, scene)
        talk = self._talk.talk(scene)
        self._references.speech(talk)
        for event in events:
            if event.type != "looking":
                self._cue_event(event, scene)
        self._turns.turns(talk)
        self._references.deictic()
        self._attention.joint_attention()

    def decide(self) -> Decision:
        """The best track under the current cues, or idle behaviour."""
        return self._choice.decide()

    def commit(self, canonical: str | None, regularity: str = "none") -> None:
        """Take ``canonical`` as the current target (whoever chose it: rules or a VLM)."""
        self._choice.commit(canonical, regularity)

    def regularity_of(self, canonical: str) -> str:
        """The regularity of the strongest live cue on a track ('none' if there is none)."""
        cue = self.ctx.best_cue(canonical)
        return cue.regularity if cue else "none"

    def present_candidate(self, canonical: str) -> Candidate | None:
        return self.state.present.get(canonical)

    def track_info(self, canonical: str) -> TrackInfo | None:
        return self.state.tracks.get(canonical)

    # ------------------------------------------------------------------ events
    def _cue_event(self, event: SceneEvent, scene: SceneObservation) -> None:
        """A waving, pointing or looking event, to the part that makes its cue."""
        actor = self.canonical(event.actor)
        if event.type == "waving":
            self._newcomers.waving(actor)
        elif event.type in ("pointing", "looking"):
            target = self._target_of(event, scene)
            if target == actor:
                return
            if event.type == "pointing":
                if target is not None:
                    self._references.pointing(actor, target)
            else:
                self._attention.look(actor, target)

    def _target_of(self, event: SceneEvent, scene: SceneObservation) -> str | None:
        if event.target_track:
            return self.canonical(event.target_track)
        cand = scene.candidate(event.target_mark) if event.target_mark else None
        return self.canonical(cand.track_id) if cand else None
