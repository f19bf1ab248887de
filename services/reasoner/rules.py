"""The rule reasoner: the four gaze regularities, idle behaviour and persistence, as rules.

It reads the same mark-indexed observation a VLM reads (candidates, events, transcript) and
keeps a small state keyed by track id, because marks change every cycle:

* **Cues.** Each cycle turns what happened into cues on tracks, each with a strength:
  H2 a newcomer (a person track never seen before, not a re-identified one; weaker for a
  low-confidence detection) or a wave; H1 a pointing gesture, a referring expression (an object
  label, a colour-and-size description, a person's name or clothing colour heard in speech, see
  ``services.reasoner.text``) or a deictic "look at that" from someone looking at something;
  H3 the turn (below); H4 an entity that at least ``min_joint_lookers`` people look at (one
  sustained looker is a weak gaze-following cue).
* **Turns.** The reasoner keeps who holds the floor. A new voice after another's takes the
  turn (several at once: the one heard least lately); the holder who keeps talking is a weaker
  cue; back-channels ("oh", "hmm") take no turn; the previous holder heard again within
  ``return_window`` cycles of losing the turn takes it back only when heard twice (a single
  such cycle is more often speech misattributed by the speaker detector than a turn).
* **Speech without a speaker.** Text in the transcript that no speaking event carries goes to
  the person whose voice was detected without words in this cycle or the previous one (a
  transcript arriving a cycle late); otherwise its speaker is unknown and it counts only as a
  reference.
* **Looks persist.** A person's last reported gaze target stands for ``look_persist`` cycles
  (a look whose target is not detected keeps it), so lookers reported in different cycles
  still make joint attention.
* **Choice.** A cue keeps its grip for ``hold_cycles`` cycles, decaying by ``decay`` per
  cycle; the current target gets a persistence bonus. The strongest track wins; between equal
  ones a detected candidate beats a missing one, and when a cue is ambiguous (two objects
  match the words, two targets share the lookers) the robot looks at each in turn.
* **Idle.** Without cues the robot keeps its target (persistence), engages the most engaged
  person (the latest speaker, else the nearest person) and, after ``stare_limit`` cycles on
  one target, glances briefly at someone or something else (no staring).
* **Missing detections.** A chosen track that is missing from this cycle's candidates but was
  seen within ``hold_missing`` cycles is held at its last known place (``hold``).

Track switches of the tracker are undone by position: a new person track that appears where
a lost track was seen lately takes the lost track's identity (not a newcomer).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from pydantic import BaseModel, ConfigDict, Field

from common.messages import Candidate, InteractionHistory, SceneEvent, SceneObservation
from services.reasoner.text import (
    is_backchannel,
    is_deictic,
    is_person_description,
    match_label,
    names_person,
    parse_label,
    tokens,
)

DEFAULT_STRENGTHS: dict[str, float] = {
    "newcomer": 0.95,
    "reference": 0.90,
    "pointing": 0.85,
    "joint_attention": 0.85,
    "deictic": 0.80,
    "speaker_switch": 0.70,
    "waving": 0.75,
    "speaker": 0.50,
    "gaze_follow": 0.40,
}
CUE_REGULARITY = {
    "newcomer": "H2",
    "waving": "H2",
    "pointing": "H1",
    "reference": "H1",
    "deictic": "H1",
    "speaker_switch": "H3",
    "speaker": "H3",
    "joint_attention": "H4",
    "gaze_follow": "H4",
}
TIE_EPS = 1e-6
LABEL_MEMORY = 8  # sightings whose labels are kept per track


class RuleSettings(BaseModel):
    """Tunable constants of the rule reasoner (cycles are inference cycles)."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)

    strengths: dict[str, float] = Field(default_factory=lambda: dict(DEFAULT_STRENGTHS))
    hold_cycles: int = Field(2, ge=0, description="cycles a cue keeps its grip after it was last seen")
    decay: float = Field(0.8, gt=0, le=1, description="strength factor per cycle since the cue was last seen")
    persistence_bonus: float = Field(0.05, ge=0, description="added to the current target's score")
    min_score: float = Field(0.30, ge=0, description="below this, idle behaviour decides")
    stare_limit: int = Field(4, ge=1, description="cycles on one target without a cue before a glance")
    newcomer_min_confidence: float = Field(0.6, ge=0, le=1)
    newcomer_full_confidence: float = Field(
        0.8, gt=0, le=1, description="a newcomer detected less confidently than this is a proportionally weaker cue"
    )
    reid_distance_m: float = Field(0.35, gt=0, description="a new track this close to a lost one is that person")
    reid_pixels: float = Field(45.0, gt=0, description="the same test in the image when depth is missing")
    reid_window: int = Field(3, ge=0, description="cycles a lost track can be re-identified")
    min_joint_lookers: int = Field(2, ge=1)
    look_window: int = Field(2, ge=1, description="cycles over which lookers are counted")
    look_persist: int = Field(2, ge=0, description="cycles a person's last gaze target stands without a new report")
    turn_gap: int = Field(2, ge=1, description="silent cycles after which a speaker 'starts' again")
    return_window: int = Field(
        1,
        ge=0,
        description="cycles after losing the turn in which the previous speaker must be heard twice to retake it",
    )
    speaker_memory: int = Field(8, ge=0, description="cycles a past speaker stays the most engaged person")
    hold_missing: int = Field(1, ge=0, description="cycles a missing chosen target is held at its last place")
    word_similarity: float = Field(0.8, gt=0, le=1)
    min_label_score: float = Field(0.6, gt=0, le=1, description="weighted share of a label's words that must be heard")


@dataclass
class Cue:
    """Evidence for looking at one track (canonical id)."""

    kind: str
    track: str
    strength: float
    cycle: int  # last cycle it was seen
    why: str
    actor: str = ""  # who gave the cue (pointer, speaker), canonical id
    first: int = -1  # the cycle it began (kept while it is renewed); -1: this cycle
    ambiguous: bool = False  # one of several equally good readings of the same evidence

    @property
    def regularity(self) -> str:
        return CUE_REGULARITY[self.kind]

    def effective(self, now: int, decay: float) -> float:
        return self.strength * decay ** max(0, now - self.cycle)


@dataclass
class TrackInfo:
    """What the reasoner remembers of one tracked entity."""

    track: str  # canonical id (the first track id of the entity)
    category: str
    label: str
    first_seen: int
    last_seen: int
    point_3d: tuple[float, float, float] | None = None
    point_3d_cycle: int | None = None
    point_2d: tuple[float, float] = (0.0, 0.0)
    box: tuple[float, float, float, float] | None = None
    confidence: float = 1.0
    last_spoke: int | None = None
    last_targeted: int = -1
    newcomer_cued: bool = False
    recent_labels: list[str] = field(default_factory=list)  # the labels of the last LABEL_MEMORY sightings

    def labels(self) -> list[tuple[str, float]]:
        """Labels to match speech against, with weights. A descriptive label flickers (a colour
        misnamed or a size bin crossed in one frame), so each colour of the recent sightings is
        tried with the most frequent size, weighted by how often it was seen (1.0 for the most
        frequent, down to 0.85 for a rare one)."""
        parts = parse_label(self.label)
        if not parts.descriptive or len(self.recent_labels) < 2:
            return [(self.label, 1.0)]
        seen = [parse_label(x) for x in self.recent_labels]
        colours = [p.colours[0] for p in seen if p.colours]
        sizes = [p.size for p in seen if p.size]
        if not colours:
            return [(self.label, 1.0)]
        size = max(sizes[::-1], key=sizes.count) if sizes else None  # ties: the latest
        top = max(colours.count(c) for c in colours)
        out = []
        for colour in dict.fromkeys(colours[::-1]):
            weight = 0.85 + 0.15 * colours.count(colour) / top
            if self.category == "person":
                out.append((f"person in {colour}", weight))
            else:
                out.append((" ".join(w for w in (size, colour, parts.words[-1]) if w), weight))
        return out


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


@dataclass
class _Talk:
    """One person's speech in one cycle (all their speaking events merged)."""

    words: list[str] = field(default_factory=list)
    onset: float = 0.0
    voiced: bool = False  # a speaking event (voice and mouth) was reported this cycle
    late: bool = False  # only words recognised late, of a voice heard in the previous cycle


@dataclass
class _State:
    start_cycle: int | None = None
    cycle: int = -1
    tracks: dict[str, TrackInfo] = field(default_factory=dict)
    alias: dict[str, str] = field(default_factory=dict)  # perception track id -> canonical id
    present: dict[str, Candidate] = field(default_factory=dict)  # canonical -> candidate (this cycle)
    cues: dict[tuple[str, str], Cue] = field(default_factory=dict)
    looks: list[tuple[int, str, str]] = field(default_factory=list)  # (cycle, looker, target)
    gaze: dict[str, tuple[int, str]] = field(default_factory=dict)  # looker -> (cycle, last target)
    heard: dict[str, tuple[int, list[str]]] = field(default_factory=dict)  # speaker -> (cycle, words)
    mute_voices: dict[str, int] = field(default_factory=dict)  # speaker -> cycle voiced without words
    deictic: dict[str, int] = field(default_factory=dict)  # speaker -> cycle of a "look at that"
    floor: str | None = None  # who holds the turn
    floor_prev: str | None = None  # who held it before
    floor_since: int = -1
    return_attempt: tuple[str, int] | None = None  # (previous holder, cycle) heard once right after losing it
    target: str | None = None
    dwell: int = 0
    glance_return: str | None = None


class RuleReasoner:
    """Stateful rule-based gaze-target selection; one instance per robot and interaction."""

    def __init__(self, settings: RuleSettings | None = None):
        self.settings = settings or RuleSettings()
        self.state = _State()

    def reset(self) -> None:
        self.state = _State()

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
                    self._spoke(self.canonical(event.actor), entry.cycle)
                    self.state.floor = self.canonical(event.actor)  # the latest speaker holds the turn

    def canonical(self, track: str) -> str:
        return self.state.alias.get(track, track)

    def observe(self, scene: SceneObservation) -> None:
        """Update tracks and cues from one cycle's observation."""
        st = self.state
        if scene.cycle < st.cycle:
            self.reset()  # perception restarted its cycle count: a new interaction
            st = self.state
        if st.start_cycle is None:
            st.start_cycle = scene.cycle
        st.cycle = scene.cycle
        self._update_tracks(scene)
        self._expire_cues()
        for info in st.tracks.values():
            self._cue_newcomer(info)
        events = sorted(scene.events, key=lambda e: e.onset_s)
        for event in events:
            if event.type == "looking":
                self._cue_event(event, scene)
        talk = self._talk(scene)
        self._cue_speech(talk)
        for event in events:
            if event.type != "looking":
                self._cue_event(event, scene)
        self._cue_turns(talk)
        self._cue_deictic()
        self._cue_joint_attention()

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
                best, other_reading = self._break_tie(best, raw)
                cue = self._best_cue(best)
                if cue is not None:
                    why = cue.why + (", another reading of the same cue" if other_reading else "")
                    return self._decision(best, cue.regularity, f"{self._name(best)} {why}", scores)
                return self._decision(best, "persist", f"keeps looking at {self._name(best)}", scores)
        return self._idle(scores)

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

    def regularity_of(self, canonical: str) -> str:
        """The regularity of the strongest live cue on a track ('none' if there is none)."""
        cue = self._best_cue(canonical)
        return cue.regularity if cue else "none"

    def present_candidate(self, canonical: str) -> Candidate | None:
        return self.state.present.get(canonical)

    def track_info(self, canonical: str) -> TrackInfo | None:
        return self.state.tracks.get(canonical)

    # ------------------------------------------------------------------ tracks
    def _update_tracks(self, scene: SceneObservation) -> None:
        st = self.state
        lost = self._lost_people(scene)
        st.present = {}
        for cand in scene.candidates:
            canon = self._identify(cand, lost, scene.cycle)
            st.present[canon] = cand
            info = st.tracks.get(canon)
            if info is None:
                info = TrackInfo(canon, cand.category, cand.label, scene.cycle, scene.cycle)
                st.tracks[canon] = info
            info.last_seen, info.label, info.confidence = scene.cycle, cand.label, cand.confidence
            info.recent_labels = [*info.recent_labels[-(LABEL_MEMORY - 1) :], cand.label]
            info.point_2d, info.box = cand.point_2d, cand.box
            if cand.point_3d is not None:
                info.point_3d, info.point_3d_cycle = cand.point_3d, scene.cycle

    def _lost_people(self, scene: SceneObservation) -> list[TrackInfo]:
        """People seen lately whose tracks are not in this scene (candidates for re-identification)."""
        st = self.state
        here = {self.canonical(c.track_id) for c in scene.candidates}
        return [
            t
            for t in st.tracks.values()
            if t.category == "person" and t.track not in here and scene.cycle - t.last_seen <= self.settings.reid_window
        ]

    def _identify(self, cand: Candidate, lost: list[TrackInfo], cycle: int) -> str:
        st = self.state
        known = self.canonical(cand.track_id)
        if known in st.tracks or cand.category != "person":
            return known
        match = next((t for t in lost if self._same_place(t, cand)), None)
        if match is not None:
            st.alias[cand.track_id] = match.track
            lost.remove(match)
            return match.track
        return known

    def _same_place(self, info: TrackInfo, cand: Candidate) -> bool:
        if info.point_3d is not None and cand.point_3d is not None:
            return math.dist(info.point_3d, cand.point_3d) <= self.settings.reid_distance_m
        return math.dist(info.point_2d, cand.point_2d) <= self.settings.reid_pixels

    # ------------------------------------------------------------------ cues
    def _add_cue(
        self, kind: str, track: str, why: str, strength: float | None = None, actor: str = "", ambiguous: bool = False
    ) -> None:
        st = self.state
        value = self.settings.strengths[kind] if strength is None else strength
        old = st.cues.get((kind, track))
        first = old.first if old is not None and st.cycle - old.cycle <= 1 else st.cycle
        st.cues[(kind, track)] = Cue(kind, track, value, st.cycle, why, actor, first, ambiguous)

    def _expire_cues(self) -> None:
        st, s = self.state, self.settings
        st.cues = {k: c for k, c in st.cues.items() if st.cycle - c.cycle <= s.hold_cycles}
        horizon = st.cycle - s.look_window
        st.looks = [look for look in st.looks if look[0] > horizon]
        st.gaze = {who: g for who, g in st.gaze.items() if st.cycle - g[0] <= s.look_persist}
        st.deictic = {who: c for who, c in st.deictic.items() if st.cycle - c <= 1}

    def _cue_newcomer(self, info: TrackInfo) -> None:
        st, s = self.state, self.settings
        if info.category != "person" or info.newcomer_cued or info.track not in st.present:
            return
        fresh = info.first_seen > (st.start_cycle or 0) and st.cycle - info.first_seen <= 1
        if fresh and info.confidence >= s.newcomer_min_confidence:
            info.newcomer_cued = True
            strength = s.strengths["newcomer"] * min(1.0, info.confidence / s.newcomer_full_confidence)
            self._add_cue("newcomer", info.track, "just entered the scene", strength)

    def _target_of(self, event: SceneEvent, scene: SceneObservation) -> str | None:
        if event.target_track:
            return self.canonical(event.target_track)
        cand = scene.candidate(event.target_mark) if event.target_mark else None
        return self.canonical(cand.track_id) if cand else None

    def _cue_event(self, event: SceneEvent, scene: SceneObservation) -> None:
        actor = self.canonical(event.actor)
        if event.type == "waving":
            self._add_cue("waving", actor, "is waving")
        elif event.type in ("pointing", "looking"):
            target = self._target_of(event, scene)
            if target == actor:
                return
            if event.type == "pointing":
                if target is not None:
                    self._cue_pointing(actor, target)
            else:
                self._look(actor, target)

    def _cue_pointing(self, actor: str, target: str) -> None:
        """Pointing and speech of one person co-refer: a gesture at Y while naming X is taken for X."""
        st = self.state
        named = [c for c in st.cues.values() if c.kind == "reference" and c.actor == actor and c.track != actor]
        if named and all(c.track != target for c in named):
            said = max(named, key=lambda c: c.strength)
            self._add_cue("pointing", said.track, f"is named and pointed at by {self._name(actor)}", actor=actor)
            return
        self._add_cue("pointing", target, f"is pointed at by {self._name(actor)}", actor=actor)

    def _look(self, actor: str, target: str | None) -> None:
        """A reported look; one whose target is not detected keeps the looker's last target if that is missing too."""
        st = self.state
        if target is None:
            last = st.gaze.get(actor)
            if last is None or last[1] in st.present:
                return
            target = last[1]
        st.gaze[actor] = (st.cycle, target)
        st.looks.append((st.cycle, actor, target))

    # ------------------------------------------------------------------ speech
    def _talk(self, scene: SceneObservation) -> dict[str, _Talk]:
        """Who said what this cycle. Transcript text no event carries goes to a voice detected without
        words (this cycle, else the previous one: words recognised late); failing that, when other
        people's words were heard too (and nobody's in the previous cycle, whose late words these
        could be) and just one other person is in view, to that person; else to the unknown
        speaker ''."""
        st = self.state
        talk: dict[str, _Talk] = {}
        carried = scene.transcript
        for event in sorted((e for e in scene.events if e.type == "speaking"), key=lambda e: e.onset_s):
            actor = self.canonical(event.actor)
            entry = talk.setdefault(actor, _Talk(onset=event.onset_s))
            entry.voiced = True
            if event.text:
                entry.words += tokens(event.text)
                carried = carried.replace(event.text, " ", 1)
        rest = tokens(carried)
        if rest:
            silent_now = [a for a, t in talk.items() if not t.words]
            late = [a for a, c in st.mute_voices.items() if c == st.cycle - 1 and a not in talk]
            owner = silent_now[-1] if silent_now else (max(late, key=lambda a: st.mute_voices[a]) if late else "")
            if owner and not silent_now:
                talk[owner] = _Talk(late=True)
            spoke_before = any(c == st.cycle - 1 for c, _ in st.heard.values())  # late words of theirs could be these
            if not owner and not spoke_before and any(t.words for t in talk.values()):
                # words besides those of the people heard: another voice; with one other person present, theirs
                others = [c for c, cand in st.present.items() if cand.category == "person" and c not in talk]
                owner = others[0] if len(others) == 1 else ""
            talk.setdefault(owner, _Talk(onset=0.0)).words += rest
        st.mute_voices = {a: st.cycle for a, t in talk.items() if a and t.voiced and not t.words}
        return talk

    def _cue_speech(self, talk: dict[str, _Talk]) -> None:
        """Referring expressions: labels, descriptions and names heard this cycle (with the speaker's last words)."""
        st = self.state
        for speaker, said in talk.items():
            if not said.words:
                continue
            before = st.heard.get(speaker)
            prev = before[1] if before and st.cycle - before[0] == 1 else []
            st.heard[speaker] = (st.cycle, said.words)
            if not self._cue_reference(speaker, prev, prev + said.words) and speaker and is_deictic(said.words):
                st.deictic[speaker] = st.cycle

    def _cue_reference(self, speaker: str, prev: list[str], heard: list[str]) -> bool:
        """A cue on the entity the words name best; a tie cues every tied entity, weaker."""
        scores: dict[str, float] = {}
        fresh = range(len(prev), len(heard))
        for canon in self._recent_tracks():
            if canon != speaker:
                score = self._reference_score(self.state.tracks[canon], heard, fresh)
                if score > 0:
                    scores[canon] = score
        if not scores:
            return False
        top = max(scores.values())
        best = [c for c, v in scores.items() if v >= top - TIE_EPS]
        gaze = self.state.gaze.get(speaker)
        if len(best) > 1 and gaze is not None and gaze[1] in best and self.state.cycle - gaze[0] <= 1:
            best = [gaze[1]]  # the speaker looks at one of the things the words fit
        who = self._name(speaker) if speaker else "someone"
        strength = self.settings.strengths["reference"] * (1.0 if len(best) == 1 else 0.9)
        for canon in best:
            why = f"was mentioned by {who}" + ("" if len(best) == 1 else f" (one of {len(best)} that match)")
            self._add_cue("reference", canon, why, strength, actor=speaker, ambiguous=len(best) > 1)
        return True

    def _reference_score(self, info: TrackInfo, heard: list[str], fresh: range) -> float:
        return max(w * self._label_score(info.category, label, heard, fresh) for label, w in info.labels())

    def _label_score(self, category: str, label: str, heard: list[str], fresh: range) -> float:
        s = self.settings
        if category == "object":
            match = match_label(label, heard, s.word_similarity)
            ok = match.score >= s.min_label_score and any(p in fresh for p in match.positions)
            return match.score if ok else 0.0
        if label in ("", "person"):
            return 0.0
        pos = names_person(label, heard, s.word_similarity)
        if pos is None or pos not in fresh:
            return 0.0
        return 0.8 if is_person_description(label) else 0.9

    def _recent_tracks(self) -> list[str]:
        """Entities present now or seen within the re-identification window (objects stay put)."""
        st = self.state
        return [c for c, t in st.tracks.items() if st.cycle - t.last_seen <= self.settings.reid_window]

    def _cue_turns(self, talk: dict[str, _Talk]) -> None:
        """Turn-taking over this cycle's voices (see the module docstring)."""
        st, s = self.state, self.settings
        voices = {a: t for a, t in talk.items() if a and (t.voiced or t.words) and not t.late}
        if not voices:
            return
        turns = [a for a, t in voices.items() if not is_backchannel(t.words)]
        holder = st.floor
        claimants = [a for a in turns if a != holder]
        takers = []
        for actor in claimants:
            if self._returning(actor):
                st.return_attempt = (actor, st.cycle)
                self._add_cue("speaker", actor, "speaks again right after losing the turn")
            else:
                takers.append(actor)
        if takers:
            new = max(takers, key=lambda a: (self._silence(a), voices[a].onset))
            fresh_voice = self._silence(new) > s.speaker_memory
            strength = (
                s.strengths["speaker_switch"]
                + (0.05 if fresh_voice else 0.0)
                + 0.02 * min(1.0, voices[new].onset / 1.5)
            )
            self._add_cue("speaker_switch", new, "started speaking (turn-taking)", strength)
            st.floor_prev, st.floor, st.floor_since, st.return_attempt = holder, new, st.cycle, None
            for other in takers:
                if other != new:
                    self._add_cue("speaker", other, "speaks at the same time")
        if holder is not None and holder in turns and holder != st.floor:
            self._add_cue("speaker", holder, "keeps speaking over the new turn")
        elif holder is not None and holder in turns:
            if self._silence(holder) > s.turn_gap:
                strength = s.strengths["speaker_switch"] + 0.02 * min(1.0, voices[holder].onset / 1.5)
                self._add_cue("speaker_switch", holder, "started speaking again (turn-taking)", strength)
                st.floor_since = st.cycle
            elif ("speaker_switch", holder) not in st.cues or st.cues[("speaker_switch", holder)].cycle != st.cycle:
                self._add_cue("speaker", holder, "keeps speaking")
        for actor in voices:
            self._spoke(actor, st.cycle)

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

    def _spoke(self, actor: str, cycle: int) -> None:
        info = self.state.tracks.get(actor)
        if info is not None:
            info.last_spoke = cycle

    def _cue_deictic(self) -> None:
        """'Look at that' from someone looking at something: that thing (H1; a pointer is cued by the gesture)."""
        st = self.state
        for speaker in st.deictic:
            gaze = st.gaze.get(speaker)
            if gaze is None or gaze[1] == speaker or st.cycle - gaze[0] > 1 or not self._reachable(gaze[1]):
                continue
            self._add_cue(
                "deictic", gaze[1], f'is what {self._name(speaker)} points out ("look at that")', actor=speaker
            )

    def _cue_joint_attention(self) -> None:
        st, s = self.state, self.settings
        lookers: dict[str, set[str]] = {}
        for _, looker, target in st.looks:
            lookers.setdefault(target, set()).add(looker)
        for looker, (_, target) in st.gaze.items():
            lookers.setdefault(target, set()).add(looker)
        now = {target for c, _, target in st.looks if c == st.cycle}
        counts = {t: len(w) for t, w in lookers.items() if t in st.present and t in now}
        joint = [t for t, n in counts.items() if n >= s.min_joint_lookers]
        for target, who in lookers.items():  # insertion order: deterministic whatever the hash seed
            if target not in counts:
                continue
            if len(who) >= s.min_joint_lookers:
                strength = s.strengths["joint_attention"] + 0.03 * (len(who) - s.min_joint_lookers)
                names = ", ".join(sorted(self._name(w) for w in who))
                tied = sum(1 for t in joint if counts[t] == counts[target]) > 1
                self._add_cue(
                    "joint_attention", target, f"is looked at by {names} (joint attention)", strength, ambiguous=tied
                )
            else:
                self._add_cue("gaze_follow", target, f"is looked at by {self._name(next(iter(who)))}")

    # ------------------------------------------------------------------ choice
    def _scores(self) -> dict[str, float]:
        """Per track: the strongest cue of each regularity, combined as independent evidence
        (1 - prod(1 - s)); without the persistence bonus."""
        st, s = self.state, self.settings
        best: dict[str, dict[str, float]] = {}
        for cue in st.cues.values():
            if not self._reachable(cue.track):
                continue
            family = best.setdefault(cue.track, {})
            family[cue.regularity] = max(family.get(cue.regularity, 0.0), cue.effective(st.cycle, s.decay))
        return {track: 1.0 - math.prod(1.0 - v for v in fam.values()) for track, fam in best.items()}

    def _break_tie(self, best: str, raw: dict[str, float]) -> tuple[str, bool]:
        """Between equally scored readings of an ambiguous cue, one not yet looked at since the cue
        began; True when that replaced ``best``."""
        st = self.state
        cue = self._best_cue(best)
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

    def _reachable(self, canonical: str) -> bool:
        info = self.state.tracks.get(canonical)
        return info is not None and self.state.cycle - info.last_seen <= self.settings.hold_missing

    def _best_cue(self, canonical: str) -> Cue | None:
        st = self.state
        cues = [c for c in st.cues.values() if c.track == canonical]
        return max(cues, key=lambda c: c.effective(st.cycle, self.settings.decay), default=None)

    def _idle(self, scores: dict[str, float]) -> Decision:
        st, s = self.state, self.settings
        if st.glance_return is not None and self._reachable(st.glance_return):
            back, st.glance_return = st.glance_return, None
            return self._decision(back, "idle", f"looks back at {self._name(back)} after a glance", scores)
        if st.target is not None and self._reachable(st.target):
            if st.dwell + 1 < s.stare_limit:
                return self._decision(st.target, "persist", f"keeps looking at {self._name(st.target)}", scores)
            other = self._glance_target(st.target)
            if other is not None:
                st.glance_return = st.target
                return self._decision(other, "idle", f"glances at {self._name(other)} (no staring)", scores)
            return self._decision(st.target, "persist", f"keeps looking at {self._name(st.target)}", scores)
        engaged = self._most_engaged()
        if engaged is None:
            return Decision(st.cycle, None, None, None, "none", "nothing to look at", scores=scores)
        return self._decision(engaged, "idle", f"engages {self._name(engaged)}, the most engaged person", scores)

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

    def _decision(self, canonical: str, regularity: str, reason: str, scores: dict[str, float]) -> Decision:
        st = self.state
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
        return Decision(
            st.cycle, cand.track_id, canonical, cand.mark, regularity, f"[{cand.mark}] {reason}", scores=scores
        )

    def _name(self, canonical: str) -> str:
        info = self.state.tracks.get(canonical)
        if info is None:
            return f"track {canonical}"
        label = info.label if info.label and info.label != info.category else info.category
        return f"{info.category} '{label}'" if label != info.category else f"{label} (track {canonical})"
