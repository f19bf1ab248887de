"""What perception detects in a cycle's final frame, and the candidates it makes of it.

A present person is missed with ``miss_person``, a visible object with ``miss_object``; false
detections appear for one cycle; a candidate's depth has a range error or is missing; labels
follow ``NoiseConfig.label_style`` (``simulation.observations.labels``).
"""

from __future__ import annotations

from common.messages import Candidate
from common.scenario import Scenario
from simulation.observations.camera import Camera, View
from simulation.observations.draws import Draws
from simulation.observations.labels import PerceptionLabels
from simulation.observations.noise import NoiseConfig
from simulation.observations.tracks import Tracks

SPURIOUS_LABELS = ("bottle", "chair", "bag", "plant", "box", "lamp", "cup", "book")


class Detections:
    """The seen entities of a cycle (with their tracks), false detections, and candidates."""

    def __init__(
        self,
        scenario: Scenario,
        noise: NoiseConfig,
        draws: Draws,
        camera: Camera,
        tracks: Tracks,
        entry_delay: dict[str, int],
    ):
        self.scenario = scenario
        self.noise = noise
        self.draws = draws
        self.camera = camera
        self.tracks = tracks
        self.entry_delay = entry_delay  # person id -> cycles an entrance is perceived late
        self.labels = PerceptionLabels(scenario, noise, draws.prng)

    def views(self, cycle: int) -> list[View]:
        """The people and objects detected in this cycle's final frame, each with its track."""
        n, d = self.noise, self.draws
        views = []
        for person in self.scenario.people:
            if not self._present(person.id, cycle) or d.chance(n.miss_person):
                continue
            head = self.scenario.head_at(person.id, (cycle + 1) * self.scenario.cycle_s)  # the final frame
            view = self.camera.person_view(person.id, head, d.uniform(n.person_confidence))
            if view is not None:
                views.append(view)
        for obj in self.scenario.objects:
            if d.chance(n.miss_object):
                continue
            view = self.camera.object_view(obj.id, obj.label, obj.position, obj.size_m, d.uniform(n.object_confidence))
            if view is not None:
                views.append(view)
        for view in views:
            view.track = self.tracks.track_of(view.entity, view.category, n.track_switch)
        return views

    def spurious(self, cycle: int) -> list[View]:
        """False detections of this cycle: a person, an object, each with a track of its own."""
        n, rng = self.noise, self.draws.rng
        cam = self.camera.cam
        out = []
        for category, rate in (("person", n.spurious_person), ("object", n.spurious_object)):
            if not self.draws.chance(rate):
                continue
            u, v = rng.uniform(40, cam.width - 40), rng.uniform(40, cam.height - 40)
            z = rng.uniform(0.6, 2.5)
            point = self.camera.base_point(u, v, z)
            conf = self.draws.uniform(n.spurious_confidence)
            if category == "person":
                view = self.camera.person_view("", point, conf)
            else:
                view = self.camera.object_view("", rng.choice(SPURIOUS_LABELS), point, rng.uniform(0.05, 0.25), conf)
            if view is not None:
                view.label = "person" if category == "person" else view.label
                view.track = self.tracks.new("")
                out.append(view)
        return out

    def candidate(self, mark: int, v: View) -> Candidate:
        n, rng = self.noise, self.draws.rng
        point_3d: tuple[float, float, float] | None = None
        if not self.draws.chance(n.depth_missing):
            scale = 1.0 + rng.gauss(0, n.depth_noise)
            point_3d = tuple(float(c) * scale for c in v.point_3d)  # range error along the ray from the head
        anchor = v.face_box or v.box
        point_2d = ((anchor[0] + anchor[2]) / 2, (anchor[1] + anchor[3]) / 2)
        label = self.labels.label(v) if n.label_style == "perception" else v.label
        return Candidate(
            mark=mark,
            category=v.category,  # type: ignore[arg-type]
            track_id=v.track,
            label=label,
            box=v.box,
            face_box=v.face_box,
            point_2d=point_2d,
            point_3d=point_3d,
            depth_valid=point_3d is not None,
            confidence=round(v.confidence, 3),
        )

    def _present(self, pid: str, cycle: int) -> bool:
        start, end = self.scenario.presence(pid)
        if start > 0:
            start += self.entry_delay[pid]
        return start <= cycle < end
