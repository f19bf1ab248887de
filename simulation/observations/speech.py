"""Speech as perception hears it: a scenario utterance split across its cycles, attributed to a speaker,
recognised with word errors, and timed like the perception service's recogniser.

Speech timing (both off in ``default``, on in ``perception``): ``transcript_late``: the words
of a cycle are recognised after the window closes, so the speaking event comes without text
and the text arrives in the next cycle, on a speaking event of the same person;
``speaker_unknown``: the words come without any speaking event (no speaker decided), in the
transcript only. These draws use the ``prng`` stream (``simulation.observations.draws``).
"""

from __future__ import annotations

import math

from common.messages import Candidate, SceneEvent
from common.scenario import ScenarioEvent
from simulation.observations.draws import Draws
from simulation.observations.noise import NoiseConfig

FILLERS = ("uh", "um", "the", "a", "and", "so")
CONFUSIONS = ("it", "at", "the", "that", "then", "a", "on", "in", "and", "this", "is", "see", "sea", "you")


class Speech:
    """Speaking events and the transcript, with speaker confusion, ASR errors and late or unattributed words."""

    def __init__(self, noise: NoiseConfig, draws: Draws):
        self.noise = noise
        self.draws = draws
        self._late: list[tuple[int, str, str]] = []  # (cycle due, track, text) recognised after their window
        self._unattributed: list[str] = []  # this cycle's words without a speaking event

    def speak(
        self, ev: ScenarioEvent, step: int, actor: Candidate | None, track: str | None, by_entity: dict[str, Candidate]
    ) -> SceneEvent | None:
        """The speaking event of ``step`` (cycles into the utterance), or None (no words, no speaker, or withheld)."""
        rng = self.draws.rng
        words = (ev.text or "").split()
        per = math.ceil(len(words) / ev.duration)
        part = words[step * per : (step + 1) * per]
        if not part:
            return None
        people = [c for e, c in by_entity.items() if c.category == "person" and e != ev.actor]
        if people and self.draws.chance(self.noise.speaker_confusion):
            actor = rng.choice(people)
            track = actor.track_id
        if track is None:
            return None
        text = " ".join(self._asr(part))
        event = SceneEvent(
            type="speaking",
            actor=track,
            actor_mark=actor.mark if actor else None,
            text=text or None,
            onset_s=self.draws.onset(),
            confidence=round(rng.uniform(0.7, 0.98), 3),
        )
        return self._timing(event, ev.cycle + step)

    def late_words(self, cycle: int, events: list[SceneEvent]) -> list[SceneEvent]:
        """Deliver words recognised after their window: on the speaker's speaking event of this cycle (or a new
        one), or, with ``speaker_unknown``, in the transcript only."""
        due = [(track, text) for c, track, text in self._late if c <= cycle]
        self._late = [item for item in self._late if item[0] > cycle]
        for track, text in due:
            if self.draws.prng.random() < self.noise.speaker_unknown:
                self._unattributed.insert(0, text)
                continue
            same = next((e for e in events if e.type == "speaking" and e.actor == track), None)
            if same is not None:
                events[events.index(same)] = same.model_copy(update={"text": " ".join(filter(None, (text, same.text)))})
            else:
                events.append(SceneEvent(type="speaking", actor=track, text=text, onset_s=0.0, confidence=0.8))
        return events

    def transcript(self, events: list[SceneEvent]) -> str:
        """The cycle's transcript: the speaking events' words by onset, then the unattributed words."""
        heard = [e.text for e in sorted(events, key=lambda e: e.onset_s) if e.type == "speaking" and e.text]
        transcript = " ".join(heard + self._unattributed)
        self._unattributed = []
        return transcript

    def _timing(self, event: SceneEvent, cycle: int) -> SceneEvent | None:
        """Perception's speech timing: words recognised a cycle late, or without a speaker."""
        n, prng = self.noise, self.draws.prng
        if not event.text or (n.transcript_late <= 0 and n.speaker_unknown <= 0):
            return event
        if prng.random() < n.transcript_late:
            self._late.append((cycle + 1, event.actor, event.text))
            return event.model_copy(update={"text": None})
        if prng.random() < n.speaker_unknown:
            self._unattributed.append(event.text)
            return None
        return event

    def _asr(self, words: list[str]) -> list[str]:
        """Word errors at rate ``asr_wer``: substitutions by a near sound-alike, deletions, insertions."""
        rng = self.draws.rng
        wer, out = self.noise.asr_wer, []
        for word in words:
            r = rng.random()
            if r < 0.60 * wer:
                out.append(self._sound_alike(word))
            elif r < 0.85 * wer:
                continue
            elif r < wer:
                out += [word, rng.choice(FILLERS)]
            else:
                out.append(word)
        return out

    def _sound_alike(self, word: str) -> str:
        rng = self.draws.rng
        core = word.strip(".,!?").lower()
        vowels = [i for i, ch in enumerate(core) if ch in "aeiou"]
        if len(core) < 3 or not vowels or self.draws.chance(0.3):
            return rng.choice(CONFUSIONS)
        i = rng.choice(vowels)
        return core[:i] + rng.choice([v for v in "aeiou" if v != core[i]]) + core[i + 1 :]
