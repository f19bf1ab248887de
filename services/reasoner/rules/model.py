"""What the rule reasoner remembers between cycles: cues, tracked entities, a cycle's talk and the whole state.

The state is keyed by canonical track id (the first track id of an entity), because marks
change every cycle and the tracker sometimes gives a person a new id.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from common.messages import Candidate
from services.reasoner.text import parse_label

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
class Talk:
    """One person's speech in one cycle (all their speaking events merged)."""

    words: list[str] = field(default_factory=list)
    onset: float = 0.0
    voiced: bool = False  # a speaking event (voice and mouth) was reported this cycle
    late: bool = False  # only words recognised late, of a voice heard in the previous cycle


@dataclass
class State:
    """Everything the reasoner keeps between cycles (a new interaction starts a new one)."""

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
