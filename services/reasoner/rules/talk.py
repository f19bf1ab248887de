"""Who said what in a cycle, from the speaking events and the transcript.

Text in the transcript that no speaking event carries goes to the person whose voice was
detected without words in this cycle or the previous one (a transcript arriving a cycle late);
otherwise its speaker is unknown and it counts only as a reference.
"""

from __future__ import annotations

from common.messages import SceneObservation
from services.reasoner.rules.context import Part
from services.reasoner.rules.model import Talk
from services.reasoner.text import tokens


class TalkAttribution(Part):
    """Merges a cycle's speaking events per person and finds an owner for words no event carries."""

    def talk(self, scene: SceneObservation) -> dict[str, Talk]:
        """Who said what this cycle. Transcript text no event carries goes to a voice detected without
        words (this cycle, else the previous one: words recognised late); failing that, when other
        people's words were heard too (and nobody's in the previous cycle, whose late words these
        could be) and just one other person is in view, to that person; else to the unknown
        speaker ''."""
        st = self.state
        talk, carried = self._voiced(scene)
        rest = tokens(carried)
        if rest:
            owner = self._owner(talk)
            talk.setdefault(owner, Talk(onset=0.0)).words += rest
        st.mute_voices = {a: st.cycle for a, t in talk.items() if a and t.voiced and not t.words}
        return talk

    def _voiced(self, scene: SceneObservation) -> tuple[dict[str, Talk], str]:
        """The speaking events merged per person, and the transcript less the text they carry."""
        talk: dict[str, Talk] = {}
        carried = scene.transcript
        for event in sorted((e for e in scene.events if e.type == "speaking"), key=lambda e: e.onset_s):
            actor = self.ctx.canonical(event.actor)
            entry = talk.setdefault(actor, Talk(onset=event.onset_s))
            entry.voiced = True
            if event.text:
                entry.words += tokens(event.text)
                carried = carried.replace(event.text, " ", 1)
        return talk, carried

    def _owner(self, talk: dict[str, Talk]) -> str:
        """Whose are the words no speaking event carries ('' for unknown); a late voice gets an entry."""
        st = self.state
        silent_now = [a for a, t in talk.items() if not t.words]
        late = [a for a, c in st.mute_voices.items() if c == st.cycle - 1 and a not in talk]
        owner = silent_now[-1] if silent_now else (max(late, key=lambda a: st.mute_voices[a]) if late else "")
        if owner and not silent_now:
            talk[owner] = Talk(late=True)
        spoke_before = any(c == st.cycle - 1 for c, _ in st.heard.values())  # late words of theirs could be these
        if not owner and not spoke_before and any(t.words for t in talk.values()):
            # words besides those of the people heard: another voice; with one other person present, theirs
            others = [c for c, cand in st.present.items() if cand.category == "person" and c not in talk]
            owner = others[0] if len(others) == 1 else ""
        return owner
