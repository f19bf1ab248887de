"""H1 cues: what someone refers to, by words, by pointing or by a deictic phrase while looking.

A referring expression is an object label, a colour-and-size description, a person's name or
clothing colour heard in speech (see ``services.reasoner.text``); a deictic "look at that"
from someone looking at something cues that thing; pointing and speech of one person co-refer.
"""

from __future__ import annotations

from services.reasoner.rules.context import Part
from services.reasoner.rules.model import TIE_EPS, Talk, TrackInfo
from services.reasoner.text import is_deictic, is_person_description, match_label, names_person


class References(Part):
    """Reference, pointing and deictic cues."""

    def speech(self, talk: dict[str, Talk]) -> None:
        """Referring expressions: labels, descriptions and names heard this cycle (with the speaker's last words)."""
        st = self.state
        for speaker, said in talk.items():
            if not said.words:
                continue
            before = st.heard.get(speaker)
            prev = before[1] if before and st.cycle - before[0] == 1 else []
            st.heard[speaker] = (st.cycle, said.words)
            if not self._reference(speaker, prev, prev + said.words) and speaker and is_deictic(said.words):
                st.deictic[speaker] = st.cycle

    def pointing(self, actor: str, target: str) -> None:
        """Pointing and speech of one person co-refer: a gesture at Y while naming X is taken for X."""
        st = self.state
        named = [c for c in st.cues.values() if c.kind == "reference" and c.actor == actor and c.track != actor]
        if named and all(c.track != target for c in named):
            said = max(named, key=lambda c: c.strength)
            self.ctx.add_cue("pointing", said.track, f"is named and pointed at by {self.ctx.name(actor)}", actor=actor)
            return
        self.ctx.add_cue("pointing", target, f"is pointed at by {self.ctx.name(actor)}", actor=actor)

    def deictic(self) -> None:
        """'Look at that' from someone looking at something: that thing (H1; a pointer is cued by the gesture)."""
        st = self.state
        for speaker in st.deictic:
            gaze = st.gaze.get(speaker)
            if gaze is None or gaze[1] == speaker or st.cycle - gaze[0] > 1 or not self.ctx.reachable(gaze[1]):
                continue
            self.ctx.add_cue(
                "deictic", gaze[1], f'is what {self.ctx.name(speaker)} points out ("look at that")', actor=speaker
            )

    def _reference(self, speaker: str, prev: list[str], heard: list[str]) -> bool:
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
        who = self.ctx.name(speaker) if speaker else "someone"
        strength = self.settings.strengths["reference"] * (1.0 if len(best) == 1 else 0.9)
        for canon in best:
            why = f"was mentioned by {who}" + ("" if len(best) == 1 else f" (one of {len(best)} that match)")
            self.ctx.add_cue("reference", canon, why, strength, actor=speaker, ambiguous=len(best) > 1)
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
