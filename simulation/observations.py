"""Observation-level simulator: a scenario becomes the SceneObservations perception would publish.

Each cycle yields what the perception service sends at the end of its window: the marked
candidates of the final frame (people with face and body boxes, objects), the events of the
window (entered, left, waving, pointing, looking, speaking) and the transcript. Geometry is
real: 3-D positions (base frame) are projected with the robot's camera model, so a person
outside the field of view is not a candidate. Marks are re-assigned every cycle, as Set-of-Mark
does; track ids are stable (unless the tracker switches, one of the noise sources).

Noise (``NoiseConfig``) is seeded and documented field by field; ``NoiseConfig.preset`` gives
``none``, ``default``, ``heavy`` and ``perception``. The simulator also keeps the ground truth,
the scenario id behind each track, so an evaluation can score the chosen track.

Label styles (``NoiseConfig.label_style``):

* ``scenario`` (default): objects carry their scenario labels ("red cup"), people their ids
  (when ``names_known``), as a detector with class names and enrolled face recognition would.
* ``perception``: what the perception service's models produce. Objects are named by the depth
  segmenter, by size and colour: ``"<small|medium|large> <colour> object"`` (size from
  ``size_m`` with a relative measurement error ``size_noise``, bins below 0.08 m and above
  0.20 m; colour from the object's ``color``, else the first colour word of its label, else the
  colour the scenario renderer draws that kind in, else grey). People are named by the colour
  of their clothes: ``"person in <colour>"``, from a colour word in ``appearance``, else the
  suit colour the renderer gives the person (orange, blue, green, purple by the appearance
  variant or the person's index). Each cycle a colour is misnamed as a neighbouring one with
  ``colour_confusion``. Spurious detections are ``"person"`` and ``"<size> <colour> object"``.

Speech timing like the perception service's (both off in ``default``, on in ``perception``):
``transcript_late``: the words of a cycle are recognised after the window closes, so the
speaking event comes without text and the text arrives in the next cycle, on a speaking event
of the same person; ``speaker_unknown``: the words come without any speaking event (no
speaker decided), in the transcript only. These draws (and the label noise) use a random
stream of their own, so a ``perception`` run sees the same base noise as a ``default`` run of
the same seed.
"""

from __future__ import annotations

import hashlib
import math
import random
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from common.geometry import invert_transform, project, transform_points
from common.messages import Candidate, SceneEvent, SceneObservation
from common.robot import RobotModel, load_robot
from common.scenario import Scenario, ScenarioEvent
from common.scene import describe

FACE_HALF_W_M = 0.08  # half width of a face box, metres
FACE_HALF_H_M = 0.11  # half height (chin to forehead)
BODY_HALF_W_M = 0.24
BODY_BELOW_M = 0.65  # body box bottom below the face centre
MIN_DEPTH_M = 0.15

SPURIOUS_LABELS = ("bottle", "chair", "bag", "plant", "box", "lamp", "cup", "book")
# perception-style labels: the colour words of perception's colour namer and its likely confusions
COLOUR_NEIGHBOURS = {
    "red": ("orange", "pink", "brown"),
    "orange": ("red", "yellow", "brown"),
    "yellow": ("orange", "green"),
    "green": ("cyan", "yellow"),
    "cyan": ("blue", "green"),
    "blue": ("cyan", "purple"),
    "purple": ("pink", "blue"),
    "pink": ("red", "purple"),
    "white": ("grey",),
    "grey": ("white", "black"),
    "black": ("grey", "brown"),
    "brown": ("orange", "red", "black"),
}
COLOUR_SYNONYMS = {"gray": "grey", "violet": "purple", "gold": "yellow", "silver": "grey", "beige": "white"}
# colour the scenario renderer draws a kind of object in when its label names no colour
KIND_COLOURS = {
    "cup": "red",
    "mug": "red",
    "coffee": "red",
    "glass": "white",
    "book": "blue",
    "notebook": "green",
    "bottle": "green",
    "ball": "orange",
    "apple": "red",
    "orange": "orange",
    "box": "brown",
    "block": "yellow",
    "cube": "yellow",
    "phone": "black",
}
SUIT_COLOURS = ("orange", "blue", "green", "purple")  # the renderer's person variants, by index
SMALL_M, LARGE_M = 0.08, 0.20  # perception's size bins (largest extent)
FILLERS = ("uh", "um", "the", "a", "and", "so")
CONFUSIONS = ("it", "at", "the", "that", "then", "a", "on", "in", "and", "this", "is", "see", "sea", "you")


class NoiseConfig(BaseModel):
    """Perception noise of the simulator. Probabilities are per entity (or event) and cycle."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)

    miss_person: float = Field(0.03, ge=0, le=1, description="a present person is not detected in the final frame")
    miss_object: float = Field(0.06, ge=0, le=1, description="a visible object is not detected (depth segmentation)")
    box_jitter_px: float = Field(4.0, ge=0, description="std-dev of box corner and point noise, pixels")
    depth_noise: float = Field(0.01, ge=0, description="std-dev of the range error, as a fraction of the range")
    depth_missing: float = Field(0.03, ge=0, le=1, description="a candidate has no valid depth (point_3d None)")
    late_onset: float = Field(0.15, ge=0, le=1, description="an event (or an entrance) is perceived one cycle late")
    miss_event: float = Field(0.05, ge=0, le=1, description="an active event is not perceived in a cycle")
    target_confusion: float = Field(
        0.10, ge=0, le=1, description="a pointing/looking target is taken for the angularly nearest other candidate"
    )
    speaker_confusion: float = Field(0.05, ge=0, le=1, description="speech is attributed to another present person")
    asr_wer: float = Field(
        0.12, ge=0, le=1, description="ASR word error rate (60% substitutions, 25% deletions, 15% insertions)"
    )
    spurious_person: float = Field(0.03, ge=0, le=1, description="a false person detection appears for one cycle")
    spurious_object: float = Field(0.05, ge=0, le=1, description="a false object detection appears for one cycle")
    spurious_look: float = Field(0.03, ge=0, le=1, description="a person is reported looking at a random candidate")
    track_switch: float = Field(0.02, ge=0, le=1, description="the tracker gives a person a new track id")
    person_confidence: tuple[float, float] = (0.70, 0.99)
    object_confidence: tuple[float, float] = (0.55, 0.95)
    spurious_confidence: tuple[float, float] = (0.25, 0.65)
    names_known: bool = Field(
        True, description="person candidates carry their names (face recognition of enrolled people)"
    )
    label_style: Literal["scenario", "perception"] = Field(
        "scenario", description="scenario labels and names, or perception's colour/size and clothing-colour labels"
    )
    colour_confusion: float = Field(
        0.05, ge=0, le=1, description="perception style: a colour is named as a neighbouring one (per entity and cycle)"
    )
    size_noise: float = Field(0.15, ge=0, description="perception style: relative error of an object's measured size")
    transcript_late: float = Field(0.0, ge=0, le=1, description="words arrive one cycle after their speaking event")
    speaker_unknown: float = Field(
        0.0, ge=0, le=1, description="words arrive without a speaking event (transcript only)"
    )

    @classmethod
    def preset(cls, name: str) -> "NoiseConfig":
        """``none`` (perfect perception), ``default``, ``heavy`` (every rate doubled) or ``perception``
        (the default noise with perception-style labels and speech timing)."""
        return NOISE_PRESETS[name]()


def _no_noise() -> NoiseConfig:
    rates = {n: 0.0 for n, f in NoiseConfig.model_fields.items() if f.annotation is float}
    return NoiseConfig(**rates, person_confidence=(0.95, 0.95), object_confidence=(0.9, 0.9))


def _heavy_noise() -> NoiseConfig:
    base = NoiseConfig()
    rates = {n: min(1.0, 2 * getattr(base, n)) for n, f in NoiseConfig.model_fields.items() if f.annotation is float}
    rates["box_jitter_px"] = 2 * base.box_jitter_px
    return NoiseConfig(**rates)


def _perception_noise() -> NoiseConfig:
    """The default noise with perception-style labels and speech timing."""
    return NoiseConfig(label_style="perception", names_known=False, transcript_late=0.25, speaker_unknown=0.10)


NOISE_PRESETS = {"none": _no_noise, "default": NoiseConfig, "heavy": _heavy_noise, "perception": _perception_noise}


def scenario_seed(seed: int, name: str) -> int:
    """A stable per-scenario seed (independent of Python's hash randomisation)."""
    digest = hashlib.sha256(f"{seed}:{name}".encode()).digest()
    return int.from_bytes(digest[:8], "little")


@dataclass
class SimCycle:
    """One simulated cycle: the observation and the ground truth behind its tracks."""

    scene: SceneObservation
    truth: dict[str, str]  # track id -> scenario entity id ("" for spurious detections)


@dataclass
class _View:
    """An entity as the camera sees it in one cycle."""

    entity: str
    category: str
    label: str
    point_3d: tuple[float, float, float]
    pixel: tuple[float, float]
    box: tuple[float, float, float, float]
    face_box: tuple[float, float, float, float] | None
    confidence: float
    track: str = ""
    size_m: float = 0.0


@dataclass
class _Tracks:
    """Tracker state: entity -> current track id; ids come from a counter (opaque to the reasoner)."""

    rng: random.Random
    current: dict[str, str] = field(default_factory=dict)
    truth: dict[str, str] = field(default_factory=dict)
    counter: int = 0

    def new(self, entity: str) -> str:
        self.counter += 1 + self.rng.randrange(3)
        track = f"t{self.counter}"
        self.truth[track] = entity
        if entity:
            self.current[entity] = track
        return track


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
        self.rng = random.Random(scenario_seed(seed, scenario.name))
        self.prng = random.Random(scenario_seed(seed, scenario.name + ":perception"))  # label and speech timing noise
        self.robot = robot or load_robot("head")
        self.render = render
        self.start_ns = start_ns
        cam = self.robot.camera
        self._T_cam_base = invert_transform(cam.T_base_cam())
        self._tracks = _Tracks(self.rng)
        self._delays = {id(ev): self._delay() for ev in scenario.events}
        self._entry_delay = {p.id: self._delay() for p in scenario.people}
        self._seen_people: set[str] = set()
        self._late: list[tuple[int, str, str]] = []  # (cycle due, track, text) recognised after their window
        self._unattributed: list[str] = []  # this cycle's words without a speaking event
        self._colours = self._entity_colours()

    # ------------------------------------------------------------------ public
    def run(self) -> list[SimCycle]:
        return [self.step(t) for t in range(self.scenario.cycles)]

    def step(self, cycle: int) -> SimCycle:
        views = self._views(cycle)
        spurious = self._spurious(cycle)
        views += spurious
        self.rng.shuffle(views)  # Set-of-Mark numbering is not stable across cycles
        candidates = [self._candidate(i + 1, v) for i, v in enumerate(views)]
        by_entity = {v.entity: c for v, c in zip(views, candidates) if v.entity}
        events = self._entries(cycle, views, candidates) + self._exits(cycle)
        events += self._events(cycle, by_entity, candidates)
        events += self._spurious_looks(cycle, by_entity, candidates)
        events = self._late_words(cycle, events)
        heard = [e.text for e in sorted(events, key=lambda e: e.onset_s) if e.type == "speaking" and e.text]
        transcript = " ".join(heard + self._unattributed)
        self._unattributed = []
        scene = self._scene(cycle, candidates, events, transcript, views)
        return SimCycle(scene, dict(self._tracks.truth))

    # ------------------------------------------------------------------ noise helpers
    def _delay(self) -> int:
        return 1 if self.rng.random() < self.noise.late_onset else 0

    def _chance(self, p: float) -> bool:
        return self.rng.random() < p

    def _uniform(self, lo_hi: tuple[float, float]) -> float:
        return self.rng.uniform(*lo_hi)

    # ------------------------------------------------------------------ geometry
    def _pixel(self, point: tuple[float, float, float]) -> tuple[tuple[float, float], float] | None:
        """Pixel and optical depth of a base-frame point, or None outside the image."""
        cam = self.robot.camera
        p = transform_points(self._T_cam_base, np.asarray(point))
        if p[2] < MIN_DEPTH_M:
            return None
        u, v = project(p, cam.fx, cam.fy, cam.cx, cam.cy)
        if not (0 <= u < cam.width and 0 <= v < cam.height):
            return None
        return (float(u), float(v)), float(p[2])

    def _clip_box(self, x0: float, y0: float, x1: float, y1: float) -> tuple[float, float, float, float]:
        cam = self.robot.camera
        j = self.noise.box_jitter_px
        x0, x1 = sorted((x0 + self.rng.gauss(0, j), x1 + self.rng.gauss(0, j)))
        y0, y1 = sorted((y0 + self.rng.gauss(0, j), y1 + self.rng.gauss(0, j)))
        x0, x1 = min(max(x0, 0.0), cam.width - 2.0), min(max(x1, 1.0), cam.width - 1.0)
        y0, y1 = min(max(y0, 0.0), cam.height - 2.0), min(max(y1, 1.0), cam.height - 1.0)
        return (x0, y0, max(x1, x0 + 1.0), max(y1, y0 + 1.0))

    def _person_view(self, pid: str, head: tuple[float, float, float], confidence: float) -> _View | None:
        seen = self._pixel(head)
        if seen is None:
            return None
        (u, v), z = seen
        cam = self.robot.camera
        fw, fh = cam.fx * FACE_HALF_W_M / z, cam.fy * FACE_HALF_H_M / z
        bw, bb = cam.fx * BODY_HALF_W_M / z, cam.fy * BODY_BELOW_M / z
        face = self._clip_box(u - fw, v - fh, u + fw, v + fh)
        body = self._clip_box(u - bw, v - fh, u + bw, v + bb)
        label = pid if self.noise.names_known else "person"
        return _View(pid, "person", label, head, (u, v), body, face, confidence)

    def _object_view(
        self, oid: str, label: str, pos: tuple[float, float, float], size_m: float, conf: float
    ) -> _View | None:
        seen = self._pixel(pos)
        if seen is None:
            return None
        (u, v), z = seen
        half = self.robot.camera.fx * size_m / 2 / z
        box = self._clip_box(u - half, v - half, u + half, v + half)
        return _View(oid, "object", label, pos, (u, v), box, None, conf, size_m=size_m)

    # ------------------------------------------------------------------ candidates
    def _present(self, pid: str, cycle: int) -> bool:
        start, end = self.scenario.presence(pid)
        if start > 0:
            start += self._entry_delay[pid]
        return start <= cycle < end

    def _views(self, cycle: int) -> list[_View]:
        n = self.noise
        views = []
        for person in self.scenario.people:
            if not self._present(person.id, cycle) or self._chance(n.miss_person):
                continue
            view = self._person_view(person.id, person.head, self._uniform(n.person_confidence))
            if view is not None:
                views.append(view)
        for obj in self.scenario.objects:
            if self._chance(n.miss_object):
                continue
            view = self._object_view(obj.id, obj.label, obj.position, obj.size_m, self._uniform(n.object_confidence))
            if view is not None:
                views.append(view)
        for view in views:
            view.track = self._track_of(view.entity, view.category)
        return views

    # ------------------------------------------------------------------ perception-style labels
    def _entity_colours(self) -> dict[str, str]:
        """Clothing colour of each person and colour of each object, as perception would see them."""
        out = {}
        for index, person in enumerate(self.scenario.people):
            hint = _colour_word(person.appearance or "")
            variant = index
            if person.appearance and person.appearance.rsplit("-", 1)[-1].isdigit():
                variant = int(person.appearance.rsplit("-", 1)[-1])
            out[person.id] = hint or SUIT_COLOURS[variant % len(SUIT_COLOURS)]
        for obj in self.scenario.objects:
            kind = next((KIND_COLOURS[w] for w in reversed(obj.label.lower().split()) if w in KIND_COLOURS), "grey")
            out[obj.id] = _colour_word(obj.color or "") or _colour_word(obj.label) or kind
        return out

    def _seen_colour(self, colour: str) -> str:
        if self.prng.random() < self.noise.colour_confusion:
            return self.prng.choice(COLOUR_NEIGHBOURS.get(colour, ("grey",)))
        return colour

    def _perception_label(self, v: _View) -> str:
        if v.category == "person":
            return f"person in {self._seen_colour(self._colours[v.entity])}" if v.entity else "person"
        colour = self._colours.get(v.entity) or self.prng.choice(sorted(COLOUR_NEIGHBOURS))
        size = max(0.0, v.size_m * (1.0 + self.prng.gauss(0.0, self.noise.size_noise)))
        word = "small" if size < SMALL_M else "large" if size > LARGE_M else "medium"
        return f"{word} {self._seen_colour(colour)} object"

    def _track_of(self, entity: str, category: str) -> str:
        track = self._tracks.current.get(entity)
        if track is None or (category == "person" and self._chance(self.noise.track_switch)):
            track = self._tracks.new(entity)
        return track

    def _spurious(self, cycle: int) -> list[_View]:
        n, cam = self.noise, self.robot.camera
        out = []
        for category, rate in (("person", n.spurious_person), ("object", n.spurious_object)):
            if not self._chance(rate):
                continue
            u, v = self.rng.uniform(40, cam.width - 40), self.rng.uniform(40, cam.height - 40)
            z = self.rng.uniform(0.6, 2.5)
            point = self._base_point(u, v, z)
            conf = self._uniform(n.spurious_confidence)
            if category == "person":
                view = self._person_view("", point, conf)
            else:
                view = self._object_view(
                    "", self.rng.choice(SPURIOUS_LABELS), point, self.rng.uniform(0.05, 0.25), conf
                )
            if view is not None:
                view.label = "person" if category == "person" else view.label
                view.track = self._tracks.new("")
                out.append(view)
        return out

    def _base_point(self, u: float, v: float, z: float) -> tuple[float, float, float]:
        cam = self.robot.camera
        optical = np.array([(u - cam.cx) * z / cam.fx, (v - cam.cy) * z / cam.fy, z])
        p = transform_points(cam.T_base_cam(), optical)
        return (float(p[0]), float(p[1]), float(p[2]))

    def _candidate(self, mark: int, v: _View) -> Candidate:
        n = self.noise
        point_3d: tuple[float, float, float] | None = None
        if not self._chance(n.depth_missing):
            scale = 1.0 + self.rng.gauss(0, n.depth_noise)
            point_3d = tuple(float(c) * scale for c in v.point_3d)  # range error along the ray from the head
        anchor = v.face_box or v.box
        point_2d = ((anchor[0] + anchor[2]) / 2, (anchor[1] + anchor[3]) / 2)
        label = self._perception_label(v) if n.label_style == "perception" else v.label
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

    # ------------------------------------------------------------------ events
    def _entries(self, cycle: int, views: list[_View], candidates: list[Candidate]) -> list[SceneEvent]:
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
                        onset_s=self._onset(),
                        confidence=cand.confidence,
                    )
                )
        return out

    def _exits(self, cycle: int) -> list[SceneEvent]:
        """'left' for every tracked person whose presence ends at this cycle."""
        out = []
        for person in self.scenario.people:
            track = self._tracks.current.get(person.id)
            if track and self.scenario.presence(person.id)[1] == cycle:
                out.append(SceneEvent(type="left", actor=track, onset_s=self._onset()))
        return out

    def _onset(self) -> float:
        return round(self.rng.uniform(0.0, self.scenario.cycle_s), 3)

    def _events(self, cycle: int, by_entity: dict[str, Candidate], candidates: list[Candidate]) -> list[SceneEvent]:
        out = []
        for ev in self.scenario.events:
            start = ev.cycle + self._delays[id(ev)]
            if not start <= cycle < start + ev.duration or self._chance(self.noise.miss_event):
                continue
            event = self._event(ev, cycle - start, by_entity, candidates)
            if event is not None:
                out.append(event)
        return out

    def _event(
        self, ev: ScenarioEvent, step: int, by_entity: dict[str, Candidate], cands: list[Candidate]
    ) -> SceneEvent | None:
        actor = by_entity.get(ev.actor)
        track = actor.track_id if actor else self._tracks.current.get(ev.actor)
        if ev.action == "speak":
            return self._speech(ev, step, actor, track, by_entity)
        if ev.action in ("enter", "leave") or actor is None:
            return None  # entrances and exits come from the tracker; gestures need the body in the frame
        if ev.action == "wave":
            return SceneEvent(
                type="waving",
                actor=actor.track_id,
                actor_mark=actor.mark,
                onset_s=self._onset(),
                confidence=actor.confidence,
            )
        target = by_entity.get(ev.target or "")
        if target is not None and self._chance(self.noise.target_confusion):
            target = self._nearest_other(actor, target, cands)
        kind = "pointing" if ev.action == "point" else "looking"
        return SceneEvent(
            type=kind,
            actor=actor.track_id,
            actor_mark=actor.mark,
            target_mark=target.mark if target else None,
            target_track=target.track_id if target else None,
            onset_s=self._onset(),
            confidence=round(self.rng.uniform(0.6, 0.95), 3),
        )

    def _nearest_other(self, actor: Candidate, target: Candidate, cands: list[Candidate]) -> Candidate:
        """The candidate closest in image angle to ``target`` (other than the actor and target)."""
        others = [c for c in cands if c.track_id not in (actor.track_id, target.track_id)]
        if not others:
            return target
        tx, ty = target.point_2d
        return min(others, key=lambda c: math.hypot(c.point_2d[0] - tx, c.point_2d[1] - ty))

    def _speech(
        self, ev: ScenarioEvent, step: int, actor: Candidate | None, track: str | None, by_entity: dict[str, Candidate]
    ) -> SceneEvent | None:
        words = (ev.text or "").split()
        per = math.ceil(len(words) / ev.duration)
        part = words[step * per : (step + 1) * per]
        if not part:
            return None
        people = [c for e, c in by_entity.items() if c.category == "person" and e != ev.actor]
        if people and self._chance(self.noise.speaker_confusion):
            actor = self.rng.choice(people)
            track = actor.track_id
        if track is None:
            return None
        text = " ".join(self._asr(part))
        event = SceneEvent(
            type="speaking",
            actor=track,
            actor_mark=actor.mark if actor else None,
            text=text or None,
            onset_s=self._onset(),
            confidence=round(self.rng.uniform(0.7, 0.98), 3),
        )
        return self._speech_timing(event, ev.cycle + step)

    def _speech_timing(self, event: SceneEvent, cycle: int) -> SceneEvent | None:
        """Perception's speech timing: words recognised a cycle late, or without a speaker."""
        n = self.noise
        if not event.text or (n.transcript_late <= 0 and n.speaker_unknown <= 0):
            return event
        if self.prng.random() < n.transcript_late:
            self._late.append((cycle + 1, event.actor, event.text))
            return event.model_copy(update={"text": None})
        if self.prng.random() < n.speaker_unknown:
            self._unattributed.append(event.text)
            return None
        return event

    def _late_words(self, cycle: int, events: list[SceneEvent]) -> list[SceneEvent]:
        """Deliver words recognised after their window: on the speaker's speaking event of this cycle (or a new
        one), or, with ``speaker_unknown``, in the transcript only."""
        due = [(track, text) for c, track, text in self._late if c <= cycle]
        self._late = [item for item in self._late if item[0] > cycle]
        for track, text in due:
            if self.prng.random() < self.noise.speaker_unknown:
                self._unattributed.insert(0, text)
                continue
            same = next((e for e in events if e.type == "speaking" and e.actor == track), None)
            if same is not None:
                events[events.index(same)] = same.model_copy(update={"text": " ".join(filter(None, (text, same.text)))})
            else:
                events.append(SceneEvent(type="speaking", actor=track, text=text, onset_s=0.0, confidence=0.8))
        return events

    def _asr(self, words: list[str]) -> list[str]:
        """Word errors at rate ``asr_wer``: substitutions by a near sound-alike, deletions, insertions."""
        wer, out = self.noise.asr_wer, []
        for word in words:
            r = self.rng.random()
            if r < 0.60 * wer:
                out.append(self._sound_alike(word))
            elif r < 0.85 * wer:
                continue
            elif r < wer:
                out += [word, self.rng.choice(FILLERS)]
            else:
                out.append(word)
        return out

    def _sound_alike(self, word: str) -> str:
        core = word.strip(".,!?").lower()
        vowels = [i for i, ch in enumerate(core) if ch in "aeiou"]
        if len(core) < 3 or not vowels or self._chance(0.3):
            return self.rng.choice(CONFUSIONS)
        i = self.rng.choice(vowels)
        return core[:i] + self.rng.choice([v for v in "aeiou" if v != core[i]]) + core[i + 1 :]

    def _spurious_looks(self, cycle: int, by_entity: dict[str, Candidate], cands: list[Candidate]) -> list[SceneEvent]:
        out = []
        for entity, actor in by_entity.items():
            if actor.category != "person" or not self._chance(self.noise.spurious_look):
                continue
            others = [c for c in cands if c.track_id != actor.track_id]
            if others:
                target = self.rng.choice(others)
                out.append(
                    SceneEvent(
                        type="looking",
                        actor=actor.track_id,
                        actor_mark=actor.mark,
                        target_mark=target.mark,
                        target_track=target.track_id,
                        onset_s=self._onset(),
                        confidence=round(self.rng.uniform(0.5, 0.8), 3),
                    )
                )
        return out

    # ------------------------------------------------------------------ scene
    def _scene(
        self, cycle: int, candidates: list[Candidate], events: list[SceneEvent], transcript: str, views: list[_View]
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


def _colour_word(text: str) -> str | None:
    """The first colour word of a text, in perception's colour vocabulary, or None."""
    for word in text.lower().replace("-", " ").split():
        word = COLOUR_SYNONYMS.get(word, word)
        if word in COLOUR_NEIGHBOURS:
            return word
    return None
