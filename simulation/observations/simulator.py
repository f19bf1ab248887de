"""The observation-level ``Simulator``: one scenario, cycle by cycle, as the SceneObservations
perception would publish, with the ground truth behind their tracks."""

from __future__ import annotations

from dataclasses import dataclass

from common.messages import Candidate, SceneEvent, SceneObservation
from common.robot import RobotModel, load_robot
from common.scenario import Scenario
from common.scene import describe
from simulation.observations.camera import Camera, View
from simulation.observations.detections import Detections
from simulation.observations.draws import Draws
from simulation.observations.events import Events
from simulation.observations.noise import NoiseConfig
from simulation.observations.speech import Speech
from simulation.observations.tracks import Tracks


@dataclass
class SimCycle:
    """One simulated cycle: the observation and the ground truth behind its tracks."""

    scene: SceneObservation
    truth: dict[str, str]  # track id -> scenario entity id ("" for spurious detections)


class Simulator:
    """Turns one scenario into per-cycle SceneObservations with seeded perception noise."""

    def __init__(
        self,
        scenario: Scenario,
        noise: NoiseConfig | None = None,
        seed: int = 0,
        robot: RobotModel | None = None,
        render: bool = False,
        start_ns: int = 1_700_000_000_000_000_000,
    ):
        self.scenario = scenario
        self.noise = noise or NoiseConfig()
        self.draws = Draws(scenario, seed)
        self.rng, self.prng = self.draws.rng, self.draws.prng
        self.robot = robot or load_robot("head")
        self.render = render
        self.start_ns = start_ns
        self._tracks = Tracks(self.rng)
        late = self.noise.late_onset
        delays = {id(ev): self.draws.delay(late) for ev in scenario.events}  # drawn first, then the entrances
        entry_delay = {p.id: self.draws.delay(late) for p in scenario.people}
        camera = Camera(self.robot, self.noise, self.rng)
        self._speech = Speech(self.noise, self.draws)
        self._events = Events(scenario, self.noise, self.draws, self._tracks, self._speech, delays)
        self._detections = Detections(scenario, self.noise, self.draws, camera, self._tracks, entry_delay)

    def run(self) -> list[SimCycle]:
        return [self.step(t) for t in range(self.scenario.cycles)]

    def step(self, cycle: int) -> SimCycle:
        views = self._detections.views(cycle)
        views += self._detections.spurious(cycle)
        self.rng.shuffle(views)  # Set-of-Mark numbering is not stable across cycles
        candidates = [self._detections.candidate(i + 1, v) for i, v in enumerate(views)]
        by_entity = {v.entity: c for v, c in zip(views, candidates) if v.entity}
        events = self._events.entries(cycle, views, candidates) + self._events.exits(cycle)
        events += self._events.actions(cycle, by_entity, candidates)
        events += self._events.spurious_looks(cycle, by_entity, candidates)
        events = self._speech.late_words(cycle, events)
        transcript = self._speech.transcript(events)
        scene = self._scene(cycle, candidates, events, transcript, views)
        return SimCycle(scene, dict(self._tracks.truth))

    def _scene(
        self, cycle: int, candidates: list[Candidate], events: list[SceneEvent], transcript: str, views: list[View]
    ) -> SceneObservation:
        cycle_ns = int(self.scenario.cycle_s * 1e9)
        start = self.start_ns + cycle * cycle_ns
        cam = self.robot.camera
        scene = SceneObservation(
            cycle=cycle,
            stamp_ns=start + cycle_ns,
            window_start_ns=start,
            window_end_ns=start + cycle_ns,
            candidates=candidates,
            events=events,
            transcript=transcript,
            image_width=cam.width,
            image_height=cam.height,
            source=f"simulator:{self.scenario.name}",
        )
        scene.description = describe(scene)
        if self.render:
            from simulation.marked import render_marked

            scene.image = render_marked(scene)
        return scene


def simulate(
    scenario: Scenario,
    noise: NoiseConfig | None = None,
    seed: int = 0,
    render: bool = False,
    robot: RobotModel | None = None,
) -> list[SimCycle]:
    """All cycles of a scenario (deterministic for a given scenario, noise and seed)."""
    return Simulator(scenario, noise, seed, robot=robot, render=render).run()
