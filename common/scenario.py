"""The scenario format: a timeline of a small social scene (YAML), shared by the reasoner's
observation-level simulator, perception's sensor-level renderer, tests, benchmarks and the demo.

```yaml
name: h1-point-cup-01
regularity: H1                # H1 | H2 | H3 | H4 | none
cycles: 8                     # inference cycles of cycle_s seconds (default 1.5)
people:
  - {id: alice, head: [1.2, 0.3, 0.15], present_from: 0, present_until: null}
objects:
  - {id: cup, label: red cup, position: [0.6, -0.2, -0.25]}
events:                       # actions: enter, leave, speak, point, look, wave, move
  - {cycle: 3, actor: alice, action: point, target: cup}
  - {cycle: 3, actor: alice, action: speak, text: "look at the red cup", duration: 2}
  - {cycle: 5, actor: alice, action: move, to: [1.2, -0.3, 0.15], speed_mps: 0.5}
expect: {t0: 3, target: cup}  # cue onset cycle; whom/what a human would look at
```

Positions are metres in the robot base frame (x forward, y left, z up); ``head`` is the face
centre. ``present_from`` later than 0 is an entrance (an ``enter`` event at cycle c is the
same as ``present_from: c``; a ``leave`` event the same as ``present_until: c``). A person is
present in cycles ``present_from <= t < present_until``. ``duration`` (cycles) defaults to 1.

``move`` walks a person's face centre in a straight line, at constant speed, from where it is
when the cycle starts to ``to`` (m, base frame): at ``speed_mps`` (m/s) when given, else over
``duration`` cycles. The person stays at ``to`` afterwards (a later ``move`` starts there). Moves
of one person must not overlap in time. ``head`` is where the person is before their first
move; ``Scenario.head_at(pid, t)`` is where they are ``t`` seconds into the scenario, the
position the renderer draws and the observation simulator sees (at the end of each cycle).
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Literal

import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from common.errors import ConfigError, describe_validation

Action = Literal["enter", "leave", "speak", "point", "look", "wave", "move"]
TARGETED = ("point", "look")


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)


class ScenarioPerson(_Strict):
    id: str = Field(min_length=1)
    head: tuple[float, float, float]
    present_from: int = Field(0, ge=0)
    present_until: int | None = Field(None, ge=0)
    appearance: str | None = None  # renderer hint: which photo to use


class ScenarioObject(_Strict):
    id: str = Field(min_length=1)
    label: str
    position: tuple[float, float, float]
    size_m: float = Field(0.10, gt=0)  # largest extent
    color: str | None = None  # renderer hint; else taken from the label


class ScenarioEvent(_Strict):
    cycle: int = Field(ge=0)
    actor: str
    action: Action
    target: str | None = None
    text: str | None = None
    duration: int = Field(1, ge=1)
    to: tuple[float, float, float] | None = None  # move: destination of the face centre (m)
    speed_mps: float | None = Field(None, gt=0)  # move: walking speed; else over ``duration`` cycles

    def active(self, cycle: int) -> bool:
        return self.cycle <= cycle < self.cycle + self.duration


class Expectation(_Strict):
    t0: int = Field(ge=0)
    target: str


class Scenario(_Strict):
    name: str = Field(min_length=1)
    regularity: Literal["H1", "H2", "H3", "H4", "none"] = "none"
    cycles: int = Field(gt=0)
    cycle_s: float = Field(1.5, gt=0)
    description: str = ""
    people: list[ScenarioPerson] = Field(default_factory=list)
    objects: list[ScenarioObject] = Field(default_factory=list)
    events: list[ScenarioEvent] = Field(default_factory=list)
    expect: Expectation | None = None

    @model_validator(mode="after")
    def _consistent(self) -> Scenario:
        ids = [p.id for p in self.people] + [o.id for o in self.objects]
        dupes = sorted({i for i in ids if ids.count(i) > 1})
        if dupes:
            raise ValueError(f"ids must be unique across people and objects: {dupes}")
        people = {p.id for p in self.people}
        for n, ev in enumerate(self.events):
            where = f"events[{n}]"
            if ev.actor not in people:
                raise ValueError(f"{where}.actor: {ev.actor!r} is not a person of the scenario")
            if ev.cycle >= self.cycles:
                raise ValueError(f"{where}.cycle: {ev.cycle} is past the last cycle ({self.cycles - 1})")
            if ev.action in TARGETED and ev.target not in ids:
                raise ValueError(f"{where}.target: {ev.action} needs a target among {ids}, got {ev.target!r}")
            if ev.target is not None and ev.target not in ids:
                raise ValueError(f"{where}.target: unknown id {ev.target!r}")
            if ev.action == "speak" and not (ev.text and ev.text.strip()):
                raise ValueError(f"{where}.text: speak needs a text")
            if ev.action == "move" and ev.to is None:
                raise ValueError(f"{where}.to: move needs a destination [x, y, z]")
            if ev.action != "move" and (ev.to is not None or ev.speed_mps is not None):
                field = "to" if ev.to is not None else "speed_mps"
                raise ValueError(f"{where}.{field}: only a move has a {field}")
        last_end: dict[str, float] = {}
        for start, end, ev, _, _ in self.moves():
            n = self.events.index(ev)
            if start < last_end.get(ev.actor, -1.0) - 1e-9:
                raise ValueError(f"events[{n}].cycle: {ev.actor} is still moving at cycle {ev.cycle}")
            last_end[ev.actor] = end
        if self.expect is not None:
            if self.expect.target not in ids:
                raise ValueError(f"expect.target: unknown id {self.expect.target!r}")
            if self.expect.t0 >= self.cycles:
                raise ValueError(f"expect.t0: {self.expect.t0} is past the last cycle ({self.cycles - 1})")
        return self

    # ------------------------------------------------------------------ queries
    def person(self, pid: str) -> ScenarioPerson | None:
        return next((p for p in self.people if p.id == pid), None)

    def obj(self, oid: str) -> ScenarioObject | None:
        return next((o for o in self.objects if o.id == oid), None)

    def position_of(self, entity_id: str) -> tuple[float, float, float]:
        """Face centre of a person or position of an object."""
        p = self.person(entity_id)
        if p is not None:
            return p.head
        o = self.obj(entity_id)
        if o is None:
            raise KeyError(entity_id)
        return o.position

    def moves(self) -> list[tuple[float, float, ScenarioEvent, tuple[float, float, float], tuple[float, float, float]]]:
        """Every move as (start s, end s, event, from, to), in time order, each from where the
        person stands when it starts."""
        at = {p.id: p.head for p in self.people}
        out = []
        for ev in sorted((e for e in self.events if e.action == "move"), key=lambda e: e.cycle):
            assert ev.to is not None
            start = ev.cycle * self.cycle_s
            src = at[ev.actor]
            dist = math.dist(src, ev.to)
            span = dist / ev.speed_mps if ev.speed_mps is not None else ev.duration * self.cycle_s
            out.append((start, start + span, ev, src, ev.to))
            at[ev.actor] = ev.to
        return out

    def head_at(self, pid: str, t: float) -> tuple[float, float, float]:
        """A person's face centre ``t`` seconds into the scenario (moves interpolated linearly)."""
        person = self.person(pid)
        if person is None:
            raise KeyError(pid)
        here = person.head
        for start, end, ev, src, dst in self.moves():
            if ev.actor != pid or t < start:
                continue
            if t >= end or end <= start:
                here = dst
                continue
            f = (t - start) / (end - start)
            return (src[0] + f * (dst[0] - src[0]), src[1] + f * (dst[1] - src[1]), src[2] + f * (dst[2] - src[2]))
        return here

    def head_positions(self, pid: str) -> list[tuple[float, float, float]]:
        """Every place a person stands: ``head`` and each move's destination."""
        person = self.person(pid)
        if person is None:
            raise KeyError(pid)
        return [person.head, *(dst for _, _, ev, _, dst in self.moves() if ev.actor == pid)]

    def presence(self, pid: str) -> tuple[int, int]:
        """[first, end) cycles in which a person is in the scene (enter/leave events included)."""
        person = self.person(pid)
        if person is None:
            raise KeyError(pid)
        start = person.present_from
        end = person.present_until if person.present_until is not None else self.cycles
        for ev in self.events:
            if ev.actor == pid and ev.action == "enter":
                start = ev.cycle
            elif ev.actor == pid and ev.action == "leave":
                end = ev.cycle
        return start, end

    def present(self, pid: str, cycle: int) -> bool:
        start, end = self.presence(pid)
        return start <= cycle < end

    def active_events(self, cycle: int) -> list[ScenarioEvent]:
        """Events happening during ``cycle`` (start cycle up to start + duration)."""
        return [ev for ev in self.events if ev.active(cycle)]


def parse_scenario(data: object, origin: str = "<scenario>") -> Scenario:
    """Validate a parsed YAML document; errors name the origin and the field."""
    if not isinstance(data, dict):
        raise ConfigError(f"{origin}: a scenario is a mapping")
    try:
        return Scenario.model_validate(data)
    except ValidationError as exc:
        raise ConfigError(f"{origin}: {describe_validation(exc)}") from None


def load_scenario(path: str | Path) -> Scenario:
    path = Path(path)
    try:
        data = yaml.safe_load(path.read_text())
    except (OSError, yaml.YAMLError) as exc:
        raise ConfigError(f"{path}: cannot read scenario: {exc}") from None
    return parse_scenario(data, str(path))


def load_suite(folder: str | Path) -> list[Scenario]:
    """All ``*.yaml`` scenarios below a folder, sorted by file name."""
    folder = Path(folder)
    if not folder.is_dir():
        raise ConfigError(f"{folder}: not a folder of scenarios")
    return [load_scenario(p) for p in sorted(folder.rglob("*.yaml"))]
