"""The events of a cycle's window: entrances and exits from the tracker, the scenario's actions as
perception reports them, and spurious looks.

An event (or an entrance) is perceived ``late_onset`` cycles late, missed in a cycle with
``miss_event``; a pointing or looking target is confused with the angularly nearest other
candidate (``target_confusion``); gestures need the actor's body in the frame.
"""

from __future__ import annotations

import math

from common.messages import Candidate, SceneEvent
from common.scenario import Scenario, ScenarioEvent
from simulation.observations.camera import View
from simulation.observations.draws import Draws
from simulation.observations.noise import NoiseConfig
from simulation.observations.speech import Speech
from simulation.observations.tracks import Tracks


class Events:
    """Turns the scenario's people and actions into a cycle's SceneEvents."""

    def __init__(
        self,
        scenario: Scenario,
        noise: NoiseConfig,
        draws: Draws,
        tracks: Tracks,
        speech: Speech,
        delays: dict[int, int],
    ):
        self.scenario = scenario
        self.noise = noise
        self.draws = draws
        self.tracks = tracks
        self.speech = speech
        self.delays = delays  # id(scenario event) -> cycles it is perceived late
        self._seen_people: set[str] = set()

    def entries(self, cycle: int, views: list[View], candidates: list[Candidate]) -> list[SceneEvent]:
        """'entered' for every person track perception has not seen before (after the first cycle)."""
        out = []
        for view, cand in zip(views, candidates):
            if view.category != "person" or cand.track_id in self._seen_people:
                continue
            self._seen_people.add(cand.track_id)
            if cycle > 0:
                out.append(
                    SceneEvent(
                        type="entered",
                        actor=cand.track_id,
                        actor_mark=cand.mark,
                        onset_s=self.draws.onset(),
                        confidence=cand.confidence,
                    )
                )
        return out

    def exits(self, cycle: int) -> list[SceneEvent]:
        """'left' for every tracked person whose presence ends at this cycle."""
        out = []
        for person in self.scenario.people:
            track = self.tracks.current.get(person.id)
            if track and self.scenario.presence(person.id)[1] == cycle:
                out.append(SceneEvent(type="left", actor=track, onset_s=self.draws.onset()))
        return out

    def actions(self, cycle: int, by_entity: dict[str, Candidate], candidates: list[Candidate]) -> list[SceneEvent]:
        """The scenario's actions active in this cycle, as perceived."""
        out = []
        for ev in self.scenario.events:
            start = ev.cycle + self.delays[id(ev)]
            if not start <= cycle < start + ev.duration or self.draws.chance(self.noise.miss_event):
                continue
            event = self._event(ev, cycle - start, by_entity, candidates)
            if event is not None:
                out.append(event)
        return out

    def spurious_looks(self, cycle: int, by_entity: dict[str, Candidate], cands: list[Candidate]) -> list[SceneEvent]:
        rng = self.draws.rng
        out = []
        for actor in by_entity.values():
            if actor.category != "person" or not self.draws.chance(self.noise.spurious_look):
                continue
            others = [c for c in cands if c.track_id != actor.track_id]
            if others:
                target = rng.choice(others)
                out.append(
                    SceneEvent(
                        type="looking",
                        actor=actor.track_id,
                        actor_mark=actor.mark,
                        target_mark=target.mark,
                        target_track=target.track_id,
                        onset_s=self.draws.onset(),
                        confidence=round(rng.uniform(0.5, 0.8), 3),
                    )
                )
        return out

    def _event(
        self, ev: ScenarioEvent, step: int, by_entity: dict[str, Candidate], cands: list[Candidate]
    ) -> SceneEvent | None:
        actor = by_entity.get(ev.actor)
        track = actor.track_id if actor else self.tracks.current.get(ev.actor)
        if ev.action == "speak":
            return self.speech.speak(ev, step, actor, track, by_entity)
        if ev.action in ("enter", "leave") or actor is None:
            return None  # entrances and exits come from the tracker; gestures need the body in the frame
        if ev.action == "wave":
            return SceneEvent(
                type="waving",
                actor=actor.track_id,
                actor_mark=actor.mark,
                onset_s=self.draws.onset(),
                confidence=actor.confidence,
            )
        return self._gesture(ev, actor, by_entity, cands)

    def _gesture(
        self, ev: ScenarioEvent, actor: Candidate, by_entity: dict[str, Candidate], cands: list[Candidate]
    ) -> SceneEvent:
        """A pointing or looking event, its target perhaps confused with a neighbour."""
        target = by_entity.get(ev.target or "")
        if target is not None and self.draws.chance(self.noise.target_confusion):
            target = self._nearest_other(actor, target, cands)
        kind = "pointing" if ev.action == "point" else "looking"
        return SceneEvent(
            type=kind,
            actor=actor.track_id,
            actor_mark=actor.mark,
            target_mark=target.mark if target else None,
            target_track=target.track_id if target else None,
            onset_s=self.draws.onset(),
            confidence=round(self.draws.rng.uniform(0.6, 0.95), 3),
        )

    def _nearest_other(self, actor: Candidate, target: Candidate, cands: list[Candidate]) -> Candidate:
        """The candidate closest in image angle to ``target`` (other than the actor and target)."""
        others = [c for c in cands if c.track_id not in (actor.track_id, target.track_id)]
        if not others:
            return target
        tx, ty = target.point_2d
        return min(others, key=lambda c: math.hypot(c.point_2d[0] - tx, c.point_2d[1] - ty))
