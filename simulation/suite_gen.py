"""Seeded generator of the public H1–H4 scenario suite (``simulation/suite``).

Every scenario is a small, unambiguous social scene in the spirit of the paper's clips: 1–4
people seated around the robot's table, everyday objects (some of them distractors that share
a colour or a noun with the target), a little chatter before the cue, and one triggering cue
at ``t0``. Positions are drawn inside the camera's field of view. The same seed always writes
the same files: ``rgs dataset reasoning-suite --out DIR --seed 6``.

Unseen scenes (checks on scenes perception was never tuned on): another seed gives other
positions, people, objects and phrases, and ``far_m`` lets people sit farther than the public
suite's 2 m, e.g. ``python -m simulation.suite_gen --out DIR --seed 11 --far-m 4``.
"""

from __future__ import annotations

import math
import random
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from common.geometry import invert_transform, project, transform_points
from common.robot import load_robot
from common.scenario import parse_scenario

NAMES = (
    "alice",
    "bob",
    "carol",
    "dave",
    "erin",
    "frank",
    "grace",
    "henry",
    "iris",
    "jack",
    "kate",
    "liam",
    "mia",
    "noah",
)
COLOURS = ("red", "blue", "green", "yellow", "black", "white", "orange", "purple")
NOUNS = (
    "cup",
    "mug",
    "book",
    "bottle",
    "ball",
    "phone",
    "apple",
    "box",
    "toy car",
    "plant",
    "vase",
    "clock",
    "hat",
    "remote",
    "notebook",
    "banana",
    "teddy bear",
    "lamp",
    "camera",
    "bowl",
)
CHATTER = (
    "how was your weekend",
    "it was really nice thanks",
    "I went hiking with my family",
    "the weather is lovely today",
    "did you watch the game last night",
    "yes it was exciting",
    "I am a bit tired today",
    "we should get lunch later",
    "that sounds like a good plan",
    "I agree with you",
    "maybe next week then",
    "I have been busy with work",
    "the project is going well",
    "tell me more about it",
    "I think it will rain tomorrow",
    "we finished the report yesterday",
    "my train was late again",
    "I love this time of year",
)
REPLIES = (
    "actually I see it differently",
    "yes and I would add one thing",
    "well it depends on the weather",
    "I think so too",
    "no I do not agree",
    "let me tell you what happened",
    "that reminds me of last summer",
    "honestly I am not sure about that",
    "oh I can answer that",
    "wait I have a question",
)
OBJECT_REFERENCES = (
    "look at the {label}",
    "can you see the {label} over there",
    "there is the {label}",
    "check out this {label}",
    "have you seen my {label}",
    "that {label} is mine",
    "could you pass me the {label}",
    "what do you think of the {label}",
    "the {label} is new",
    "I just bought this {label}",
)
PERSON_REFERENCES = (
    "this is my friend {name}",
    "let me introduce {name}",
    "say hello to {name}",
    "look here is {name}",
    "meet {name} my colleague",
)
GREETINGS = ("hello everyone", "hi sorry I am late", "good morning all", "hey there", "hi can I join you")
FAR_M = 2.0  # the public suite's farthest head, in m ahead of the robot
REMARKS = ("hmm", "oh", "interesting", "oh look at that", "wow")


class _Room:
    """Samples positions that the robot's camera sees, apart from each other."""

    def __init__(self, rng: random.Random, far_m: float = FAR_M):
        self.rng, self.far_m = rng, far_m
        cam = load_robot("head").camera
        self.cam = cam
        self.T = invert_transform(cam.T_base_cam())
        self.pixels: list[tuple[float, float]] = []

    def _pixel(self, p: tuple[float, float, float], margin: float) -> tuple[float, float] | None:
        q = transform_points(self.T, np.asarray(p))
        if q[2] < 0.3:
            return None
        u, v = project(q, self.cam.fx, self.cam.fy, self.cam.cx, self.cam.cy)
        ok = margin <= u <= self.cam.width - margin and margin <= v <= self.cam.height - margin
        return (float(u), float(v)) if ok else None

    def _sample(self, draw: Callable[[], tuple[float, float, float]], min_px: float) -> list[float]:
        for _ in range(500):
            p = draw()
            pix = self._pixel(p, 45)
            if pix and all(math.dist(pix, q) >= min_px for q in self.pixels):
                self.pixels.append(pix)
                return [round(c, 2) for c in p]
        raise RuntimeError("no free place left in the camera's view")

    def head(self) -> list[float]:
        def draw() -> tuple[float, float, float]:
            x = self.rng.uniform(0.9, self.far_m)
            return x, self.rng.uniform(-0.5, 0.5) * x, self.rng.uniform(0.0, 0.22)

        return self._sample(draw, 110)

    def table(self) -> list[float]:
        def draw() -> tuple[float, float, float]:
            x = self.rng.uniform(0.45, 0.95)
            return x, self.rng.uniform(-0.45, 0.45) * x, self.rng.uniform(-0.28, -0.12)

        return self._sample(draw, 70)


class _Builder:
    """One scenario under construction."""

    def __init__(self, rng: random.Random, regularity: str, index: int, far_m: float = 2.0):
        self.rng, self.regularity, self.index = rng, regularity, index
        self.room = _Room(rng, far_m)
        self.people: list[dict[str, Any]] = []
        self.objects: list[dict[str, Any]] = []
        self.events: list[dict[str, Any]] = []
        self.notes: list[str] = []

    def person(self, present_from: int = 0) -> str:
        used = {p["id"] for p in self.people}
        name = self.rng.choice([n for n in NAMES if n not in used])
        self.people.append({"id": name, "head": self.room.head(), "present_from": present_from})
        return name

    def obj(self, label: str | None = None) -> str:
        labels = {o["label"] for o in self.objects}
        while label is None or label in labels:
            label = f"{self.rng.choice(COLOURS)} {self.rng.choice(NOUNS)}"
        oid = label.replace(" ", "_")
        self.objects.append(
            {"id": oid, "label": label, "position": self.room.table(), "size_m": round(self.rng.uniform(0.06, 0.2), 2)}
        )
        return oid

    def label(self, oid: str) -> str:
        return next(o["label"] for o in self.objects if o["id"] == oid)

    def similar_object(self, oid: str) -> str:
        """A distractor sharing the noun (another colour) or the colour (another noun)."""
        colour, noun = self.label(oid).split(" ", 1)
        if self.rng.random() < 0.5:
            label = f"{self.rng.choice([c for c in COLOURS if c != colour])} {noun}"
        else:
            label = f"{colour} {self.rng.choice([n for n in NOUNS if n != noun])}"
        return self.obj(label)

    def event(self, cycle: int, actor: str, action: str, **kw: Any) -> None:
        self.events.append({"cycle": cycle, "actor": actor, "action": action, **kw})

    def say(self, cycle: int, actor: str, text: str, duration: int | None = None) -> None:
        words = len(text.split())
        self.event(
            cycle, actor, "speak", text=text, duration=duration or (1 if words <= 4 else self.rng.choice((1, 2)))
        )

    def chatter(self, speakers: list[str], start: int, end: int) -> None:
        """Turn-taking small talk in cycles [start, end), listeners looking at the speaker."""
        cycle = start
        while cycle < end and speakers:
            who = self.rng.choice(speakers)
            self.say(cycle, who, self.rng.choice(CHATTER), duration=1)
            cycle += self.rng.choice((1, 2))

    def build(self, cycles: int, t0: int, target: str, kind: str) -> dict[str, Any]:
        name = f"{self.regularity.lower()}-{self.index:03d}-{kind}"
        who = f"{len(self.people)} person" if len(self.people) == 1 else f"{len(self.people)} people"
        desc = f"{who}, {len(self.objects)} objects; " + "; ".join(self.notes)
        return {
            "name": name,
            "regularity": self.regularity,
            "description": desc,
            "cycles": cycles,
            "people": self.people,
            "objects": self.objects,
            "events": sorted(self.events, key=lambda e: (e["cycle"], e["actor"])),
            "expect": {"t0": t0, "target": target},
        }


# --------------------------------------------------------------------------- regularities


def _h1(b: _Builder) -> dict[str, Any]:
    rng = b.rng
    people = [b.person() for _ in range(rng.randint(1, 4))]
    target = b.obj()
    if rng.random() < 0.3:
        b.similar_object(target)
    for _ in range(rng.randint(0, 3)):
        b.obj()
    t0 = rng.randint(2, 5)
    b.chatter(people, 0, t0 - 1)
    actor = rng.choice(people)
    kind = rng.choices(["point-speech", "point", "speech", "person"], weights=[40, 20, 25, 15])[0]
    if kind == "person" and len(people) < 2:
        kind = "speech"
    if kind == "person":
        target = rng.choice([p for p in people if p != actor])
        b.say(t0, actor, rng.choice(PERSON_REFERENCES).format(name=target))
        if rng.random() < 0.5:
            b.event(t0, actor, "point", target=target, duration=rng.choice((1, 2)))
        b.notes.append(f"{actor} introduces {target}")
    else:
        if kind in ("point-speech", "point"):
            b.event(t0, actor, "point", target=target, duration=rng.choice((1, 2, 2)))
        if kind in ("point-speech", "speech"):
            b.say(t0, actor, rng.choice(OBJECT_REFERENCES).format(label=b.label(target)))
        b.notes.append(f"{actor} refers to the {b.label(target)} ({kind})")
    for other in people:
        if other != actor and rng.random() < 0.4:
            b.event(t0 + 1, other, "look", target=target, duration=2)
    return b.build(t0 + rng.randint(4, 6), t0, target, kind)


def _h2(b: _Builder) -> dict[str, Any]:
    rng = b.rng
    present = [b.person() for _ in range(rng.randint(0, 3))]
    for _ in range(rng.randint(1, 3)):
        b.obj()
    t0 = rng.randint(2, 5)
    newcomer = b.person(present_from=t0)
    b.chatter(present, 0, t0)
    kind = rng.choices(["silent", "wave", "greet"], weights=[40, 20, 40])[0]
    if kind == "wave":
        b.event(t0, newcomer, "wave", duration=rng.choice((1, 2)))
    elif kind == "greet":
        b.say(t0 + rng.choice((0, 1)), newcomer, rng.choice(GREETINGS))
    if present and rng.random() < 0.3:
        b.say(t0, rng.choice(present), rng.choice(CHATTER), duration=1)
        b.notes.append("someone keeps talking as the newcomer enters")
    b.notes.append(f"{newcomer} enters ({kind})")
    return b.build(t0 + rng.randint(4, 6), t0, newcomer, kind)


def _h3(b: _Builder) -> dict[str, Any]:
    rng = b.rng
    people = [b.person() for _ in range(rng.randint(2, 4))]
    for _ in range(rng.randint(0, 3)):
        b.obj()
    t0 = rng.randint(3, 6)
    first, second = rng.sample(people, 2)
    start = rng.randint(0, 1)
    for cycle in range(start, t0, 2):
        b.say(cycle, first, rng.choice(CHATTER), duration=min(2, t0 - cycle))
    b.say(t0, second, rng.choice(REPLIES), duration=rng.choice((1, 2, 3)))
    for other in people:
        if other not in (first, second) and rng.random() < 0.5:
            b.event(t0 + 1, other, "look", target=second, duration=2)
    b.notes.append(f"{first} talks, then {second} takes the turn")
    return b.build(t0 + rng.randint(4, 6), t0, second, "turn")


def _h4(b: _Builder) -> dict[str, Any]:
    rng = b.rng
    people = [b.person() for _ in range(rng.randint(2, 4))]
    kind = "object"
    if len(people) >= 3 and rng.random() < 0.2:
        kind, target = "person", rng.choice(people)
    else:
        target = b.obj()
    for _ in range(rng.randint(1, 3)):
        b.obj()
    t0 = rng.randint(2, 5)
    b.chatter(people, 0, t0 - 1)
    lookers = [p for p in people if p != target]
    lookers = rng.sample(lookers, rng.randint(2, len(lookers)) if len(lookers) > 2 else 2)
    for n, who in enumerate(lookers):
        start = t0 if n else t0 - rng.choice((0, 1))
        b.event(start, who, "look", target=target, duration=rng.randint(2, 4) + (t0 - start))
    if rng.random() < 0.3:
        b.say(t0, rng.choice(lookers), rng.choice(REMARKS))
    b.notes.append(f"{', '.join(lookers)} look at {target}")
    return b.build(t0 + rng.randint(4, 6), t0, target, kind)


GENERATORS: dict[str, Callable[[_Builder], dict[str, Any]]] = {"H1": _h1, "H2": _h2, "H3": _h3, "H4": _h4}


def generate(seed: int = 6, per_regularity: int = 24, far_m: float = FAR_M) -> dict[str, list[dict[str, Any]]]:
    """Scenario documents per regularity (validated against the scenario schema); people's
    heads 0.9 m to ``far_m`` ahead of the robot."""
    out: dict[str, list[dict[str, Any]]] = {}
    for regularity, make in GENERATORS.items():
        rng = random.Random(f"{seed}:{regularity}")
        docs = [make(_Builder(rng, regularity, i + 1, far_m)) for i in range(per_regularity)]
        for doc in docs:
            parse_scenario(doc, doc["name"])
        out[regularity] = docs
    return out


class _FlowDumper(yaml.SafeDumper):
    """Block style for the document, flow style for small leaf mappings and lists."""


def _represent_list(dumper: yaml.SafeDumper, data: list) -> yaml.Node:
    flow = all(not isinstance(x, (dict, list)) for x in data)
    return dumper.represent_sequence("tag:yaml.org,2002:seq", data, flow_style=flow)


def _represent_dict(dumper: yaml.SafeDumper, data: dict) -> yaml.Node:
    flow = all(
        not isinstance(v, dict) and not (isinstance(v, list) and v and isinstance(v[0], dict)) for v in data.values()
    )
    flow = flow and "name" not in data
    return dumper.represent_mapping("tag:yaml.org,2002:map", data.items(), flow_style=flow)


_FlowDumper.add_representer(list, _represent_list)
_FlowDumper.add_representer(dict, _represent_dict)


def write_suite(folder: str | Path, seed: int = 6, per_regularity: int = 24, far_m: float = FAR_M) -> list[Path]:
    """Write ``<folder>/<H>/<name>.yaml`` for every generated scenario; return the paths."""
    folder = Path(folder)
    paths = []
    for regularity, docs in generate(seed, per_regularity, far_m).items():
        (folder / regularity).mkdir(parents=True, exist_ok=True)
        for old in (folder / regularity).glob("*.yaml"):
            old.unlink()
        for doc in docs:
            path = folder / regularity / f"{doc['name']}.yaml"
            far = f", people up to {far_m:g} m" if far_m != FAR_M else ""
            header = f"# generated by simulation/suite_gen.py (seed {seed}{far}); {doc['description']}\n"
            path.write_text(header + yaml.dump(doc, Dumper=_FlowDumper, sort_keys=False, width=120))
            paths.append(path)
    return paths


def main(argv: list[str] | None = None) -> int:
    import argparse

    parser = argparse.ArgumentParser(description="write a seeded H1-H4 scenario suite (unseen scenes: another seed)")
    parser.add_argument("--out", required=True, help="folder to write <H>/<name>.yaml into")
    parser.add_argument("--seed", type=int, default=6, help="6: the public suite")
    parser.add_argument("--per-regularity", type=int, default=24)
    parser.add_argument("--far-m", type=float, default=FAR_M, help="farthest person, in m ahead of the robot")
    args = parser.parse_args(argv)
    paths = write_suite(args.out, args.seed, args.per_regularity, args.far_m)
    print(f"wrote {len(paths)} scenarios under {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
