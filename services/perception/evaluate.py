"""Sensor-level evaluation: scenarios rendered offline, the real perception pipeline on them,
and per-cue detection rates against the scenario's ground truth (``rgs eval perception``).

Each scenario is rendered frame by frame (``ScenarioRenderer``, ``fps`` frames per second),
its colour encoded as JPEG (quality 90, as the capture node sends it), and fed with its depth
and 40 ms audio chunks to a ``CycleBuilder`` in stamp order, as fast as the models run (no
real time). Speech recognition is waited for at each window close (``asr_wait_s`` raised),
so the figures measure what is recognised and where it lands, not the live latency, which
``rgs bench perception`` measures.

Perception's tracks are matched to scenario entities through the renderer's instance label
image of each cycle's final frame: a person candidate is the entity under most of its inner
face box, an object candidate the entity under most of its box. Ground truth per cue:

* entered: a person whose presence starts at cycle c > 0 → an 'entered' event for them in
  cycle c or c + 1; left: presence ends at cycle e → a 'left' event in cycle e or e + 1;
* speaking: every cycle an utterance overlaps by ≥ 0.2 s → a 'speaking' event by the speaker
  in that cycle;
* transcript keyword: each utterance's keywords (its words naming a scenario object, else its
  content words) → at least one of them in the transcript of a cycle the utterance overlaps
  (``in_time``) or of the next cycle (``within_1``);
* pointing / looking target: every cycle of a point / look event → that event by the actor
  with the target mapped to the event's target (``any`` counts the event with any or no
  target);
* object: every scenario object drawn on at least ``MIN_OBJECT_PX`` pixels of a cycle's final
  frame → an object candidate of that cycle mapped to it (two things merged into one
  candidate count one of them).

``false_events`` counts events of a type reported for an actor in a cycle where the ground
truth has no such cue for them (entered/left: within the tolerance above); for objects, object
candidates that map to no scenario object.
"""

from __future__ import annotations

import logging
import re
import time
from collections import Counter, defaultdict
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from common.messages import AudioChunk, ColorFrame, DepthFrame, SceneObservation
from common.scenario import Scenario

log = logging.getLogger(__name__)
CUES = ("entered", "left", "speaking", "transcript_keyword", "pointing_target", "looking_target", "object")
# an object drawn on fewer pixels of a final frame is not expected (the depth detector's least area)
MIN_OBJECT_PX = 120
STOP_WORDS = frozenset(
    """a an the this that these those here there is are was were be been am i you he she it we they me my your his
    her its our their to of in on at for with and or but so do does did can could would will shall should may might
    what where when who how why not no yes just very really too also then than about out up down over some any
    all one more most well now oh hmm okay ok please thanks thank hey hi hello""".split()
)
_WORD = re.compile(r"[a-z']+")
S = 1_000_000_000


@dataclass
class Tally:
    """Hits over ground-truth cues, plus events reported where there was none."""

    cues: int = 0
    hits: int = 0
    extra: dict[str, int] = field(default_factory=dict)  # other counts of the cue (e.g. any-target hits)
    false_events: int = 0

    def add(self, hit: bool, **extra: bool) -> None:
        self.cues += 1
        self.hits += int(hit)
        for k, v in extra.items():
            self.extra[k] = self.extra.get(k, 0) + int(v)

    def merge(self, other: Tally) -> None:
        self.cues += other.cues
        self.hits += other.hits
        self.false_events += other.false_events
        for k, v in other.extra.items():
            self.extra[k] = self.extra.get(k, 0) + v

    def as_dict(self) -> dict[str, Any]:
        rate = round(self.hits / self.cues, 3) if self.cues else None
        out: dict[str, Any] = {"cues": self.cues, "hits": self.hits, "rate": rate, "false_events": self.false_events}
        for k, v in sorted(self.extra.items()):
            out[k] = v
            out[f"{k}_rate"] = round(v / self.cues, 3) if self.cues else None
        return out


@dataclass
class ScenarioRun:
    """What perception published for one scenario, with the label image of each final frame."""

    scenario: Scenario
    scenes: list[SceneObservation]
    final_labels: dict[int, np.ndarray]  # cycle -> label image of its final frame
    label_ids: list[str]
    speech: list[Any]  # the renderer's SpeechSpan list
    seconds: float


# --------------------------------------------------------------------------- running


def run_scenario(scenario: Scenario, fps: float = 10.0, seed: int = 0, perception: Any = None) -> ScenarioRun:
    """Render ``scenario`` and run the real perception pipeline on it, offline."""
    import cv2

    from services.perception.cycle import CycleBuilder
    from services.perception.settings import Settings as PerceptionSettings
    from simulation.render import RenderSettings, ScenarioRenderer

    started = time.perf_counter()
    renderer = ScenarioRenderer(scenario, settings=RenderSettings(fps=fps, seed=seed))
    cam = renderer.camera
    settings = perception or PerceptionSettings()
    settings = settings.model_copy(deep=True)
    settings.speech.asr_wait_s = max(settings.speech.asr_wait_s, 30.0)  # offline: wait for recognition
    builder = CycleBuilder(settings, camera=cam.scaled(cam.width, cam.height))  # a plain copy of the camera
    t0_ns = 10 * S
    audio, chunk = renderer.audio, 640  # 40 ms at 16 kHz
    next_chunk = 0
    scenes: list[SceneObservation] = []
    labels: dict[int, tuple[int, np.ndarray]] = {}  # frame stamp -> labels, kept for final frames only
    frame_labels: dict[int, np.ndarray] = {}
    try:
        for i in range(renderer.n_frames):
            frame = renderer.frame(i)
            stamp = t0_ns + int(round(frame.t_s * S))
            while (
                next_chunk * chunk < len(audio)
                and t0_ns + next_chunk * chunk * S // 16000 + chunk * S // 16000 <= stamp
            ):
                block = audio[next_chunk * chunk : (next_chunk + 1) * chunk]
                builder.add_audio(
                    AudioChunk(
                        index=next_chunk,
                        stamp_ns=t0_ns + next_chunk * chunk * S // 16000,
                        sample_rate=16000,
                        data=block.astype("<i2").tobytes(),
                    )
                )
                next_chunk += 1
            frame_labels[stamp] = frame.labels
            ok, buf = cv2.imencode(".jpg", cv2.cvtColor(frame.color, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_JPEG_QUALITY, 90])
            h, w = frame.depth.shape
            scenes += builder.add_depth(
                DepthFrame(
                    index=i,
                    stamp_ns=stamp,
                    width=w,
                    height=h,
                    depth_scale=frame.depth_scale,
                    data=frame.depth.astype("<u2").tobytes(),
                )
            )
            scenes += builder.add_color(
                ColorFrame(index=i, stamp_ns=stamp, width=w, height=h, encoding="jpeg", data=buf.tobytes())
            )
            _keep_final_labels(frame_labels, scenes, labels)
        end = t0_ns + int(round(renderer.duration_s * S))
        while next_chunk * chunk < len(audio):
            block = audio[next_chunk * chunk : (next_chunk + 1) * chunk]
            builder.add_audio(
                AudioChunk(
                    index=next_chunk,
                    stamp_ns=t0_ns + next_chunk * chunk * S // 16000,
                    sample_rate=16000,
                    data=block.astype("<i2").tobytes(),
                )
            )
            next_chunk += 1
        scenes += builder.tick(end + int(settings.grace_s * S) + 1)  # the last window closes
        _keep_final_labels(frame_labels, scenes, labels)
    finally:
        builder.close()
    final = {s.cycle: labels[s.cycle][1] for s in scenes if s.cycle in labels}
    return ScenarioRun(scenario, scenes, final, renderer.label_ids, renderer.speech, time.perf_counter() - started)


def _keep_final_labels(frame_labels: dict[int, np.ndarray], scenes: list[SceneObservation], out: dict) -> None:
    """The label image of each scene's final frame: the last frame stamped inside its window."""
    for s in scenes:
        if s.cycle in out:
            continue
        inside = [t for t in frame_labels if s.window_start_ns <= t < s.window_end_ns]
        if inside:
            out[s.cycle] = (max(inside), frame_labels[max(inside)])
    done = min((s.window_end_ns for s in scenes[-1:]), default=None)
    if done is not None:
        for t in [t for t in frame_labels if t < done - 2 * S]:
            del frame_labels[t]


# --------------------------------------------------------------------------- matching


def _majority(labels: np.ndarray, box: tuple[float, float, float, float], ignore: set[int]) -> int | None:
    h, w = labels.shape
    x0, y0, x1, y1 = (int(round(v)) for v in box)
    patch = labels[max(0, y0) : min(h, max(y1, y0 + 1)), max(0, x0) : min(w, max(x1, x0 + 1))]
    values, counts = np.unique(patch, return_counts=True)
    keep = [(c, v) for v, c in zip(values, counts) if int(v) not in ignore]
    return int(max(keep)[1]) if keep else None


def track_map(run: ScenarioRun) -> tuple[dict[int, dict[str, str]], dict[str, str]]:
    """(per cycle: track id -> scenario id, over all cycles: track id -> its most frequent id)."""
    ids = run.label_ids
    people = {p.id for p in run.scenario.people}
    per_cycle: dict[int, dict[str, str]] = {}
    votes: dict[str, Counter] = defaultdict(Counter)
    for scene in run.scenes:
        labels = run.final_labels.get(scene.cycle)
        if labels is None:
            continue
        mapping = {}
        for c in scene.candidates:
            if c.category == "person" and c.face_box is not None:
                x0, y0, x1, y1 = c.face_box
                mx, my = 0.25 * (x1 - x0), 0.25 * (y1 - y0)
                label = _majority(labels, (x0 + mx, y0 + my, x1 - mx, y1 - my), {0, 1})
            else:
                label = _majority(labels, c.box, {0, 1})
            if label is None:
                continue
            entity = ids[label]
            if (c.category == "person") != (entity in people):
                continue  # a person box over an object or the reverse: no match
            mapping[c.track_id] = entity
            votes[c.track_id][entity] += 1
        per_cycle[scene.cycle] = mapping
    overall = {t: v.most_common(1)[0][0] for t, v in votes.items()}
    return per_cycle, overall


def keywords(text: str, scenario: Scenario) -> list[str]:
    """The words of an utterance that name a scenario object (or person), else its content words."""
    words = _WORD.findall(text.lower())
    names = {w for o in scenario.objects for w in _WORD.findall(o.label.lower())} | {
        p.id.lower() for p in scenario.people
    }
    named = [w for w in words if w in names and w not in STOP_WORDS]
    return named or [w for w in words if w not in STOP_WORDS and len(w) >= 3]


# --------------------------------------------------------------------------- scoring


def score(run: ScenarioRun) -> dict[str, Tally]:
    """Tallies per cue for one scenario run (see the module doc for the rules)."""
    sc = run.scenario
    per_cycle, overall = track_map(run)
    by_cycle = {s.cycle: s for s in run.scenes}
    cs = sc.cycle_s

    def who(cycle: int, track: str | None) -> str | None:
        if track is None:
            return None
        return per_cycle.get(cycle, {}).get(track) or overall.get(track)

    def events(cycle: int, kind: str) -> list[tuple[str | None, str | None]]:
        scene = by_cycle.get(cycle)
        if scene is None:
            return []
        return [(who(cycle, e.actor), who(cycle, e.target_track)) for e in scene.events if e.type == kind]

    tallies = {cue: Tally() for cue in CUES}
    expected: dict[str, set[tuple[int, str]]] = {
        cue: set() for cue in ("entered", "left", "speaking", "pointing", "looking")
    }
    for person in sc.people:
        start, end = sc.presence(person.id)
        if 0 < start < sc.cycles:
            hit = any(a == person.id for c in (start, start + 1) for a, _ in events(c, "entered"))
            tallies["entered"].add(hit)
            expected["entered"] |= {(start, person.id), (start + 1, person.id)}
        if 0 < end < sc.cycles:
            hit = any(a == person.id for c in (end, end + 1) for a, _ in events(c, "left"))
            tallies["left"].add(hit)
            expected["left"] |= {(end - 1, person.id), (end, person.id), (end + 1, person.id)}
    for span in run.speech:
        cycles = [c for c in range(sc.cycles) if min(span.end_s, (c + 1) * cs) - max(span.start_s, c * cs) >= 0.2]
        for c in cycles:
            speakers = [a for a, _ in events(c, "speaking")]
            tallies["speaking"].add(span.actor in speakers, any_speaker=bool(speakers))
            expected["speaking"].add((c, span.actor))
        keys = set(keywords(span.text, sc))
        spoken = [c for c in range(sc.cycles) if span.start_s < (c + 1) * cs and span.end_s > c * cs]
        heard = lambda cyc: {w for c in cyc if c in by_cycle for w in _WORD.findall(by_cycle[c].transcript.lower())}  # noqa: E731
        in_time = bool(keys & heard(spoken))
        late = bool(keys & heard(spoken + [max(spoken, default=-1) + 1]))
        tallies["transcript_keyword"].add(in_time, within_1=late)
    for kind, cue in (("point", "pointing_target"), ("look", "looking_target")):
        event_type = "pointing" if kind == "point" else "looking"
        for ev in (e for e in sc.events if e.action == kind):
            for c in range(ev.cycle, min(ev.cycle + ev.duration, sc.cycles)):
                found = [(a, t) for a, t in events(c, event_type) if a == ev.actor]
                tallies[cue].add(any(t == ev.target for _, t in found), any=bool(found))
                expected[event_type].add((c, ev.actor))
    _score_objects(run, per_cycle, tallies["object"])
    for kind, cue in (
        ("entered", "entered"),
        ("left", "left"),
        ("speaking", "speaking"),
        ("pointing", "pointing_target"),
        ("looking", "looking_target"),
    ):
        for c in by_cycle:
            for actor, _ in events(c, kind):
                if (c, actor) not in expected[kind]:
                    tallies[cue].false_events += 1
    return tallies


def _score_objects(run: ScenarioRun, per_cycle: dict[int, dict[str, str]], tally: Tally) -> None:
    """The ``object`` cue (module doc) of every cycle with a final frame."""
    objects = {o.id for o in run.scenario.objects}
    for scene in run.scenes:
        labels = run.final_labels.get(scene.cycle)
        if labels is None:
            continue
        values, counts = np.unique(labels, return_counts=True)
        drawn = {run.label_ids[v] for v, n in zip(values, counts) if n >= MIN_OBJECT_PX} & objects
        mapped = per_cycle.get(scene.cycle, {})
        found = {mapped.get(c.track_id) for c in scene.candidates if c.category == "object"}
        for entity in sorted(drawn):
            tally.add(entity in found)
        tally.false_events += sum(1 for c in scene.candidates if c.category == "object" and c.track_id not in mapped)


def evaluate(
    scenarios: list[Scenario], fps: float = 10.0, seed: int = 0, perception: Any = None, progress: Any = None
) -> dict[str, Any]:
    """Run and score every scenario; totals per cue and per regularity."""
    totals = {cue: Tally() for cue in CUES}
    by_reg: dict[str, dict[str, Tally]] = defaultdict(lambda: {cue: Tally() for cue in CUES})
    rows = []
    for n, sc in enumerate(scenarios):
        run = run_scenario(sc, fps=fps, seed=seed, perception=perception)
        tallies = score(run)
        for cue, t in tallies.items():
            totals[cue].merge(t)
            by_reg[sc.regularity][cue].merge(t)
        close = [s.timings_ms.get("close", 0.0) for s in run.scenes]
        rows.append(
            {
                "name": sc.name,
                "regularity": sc.regularity,
                "cycles": sc.cycles,
                "scenes": len(run.scenes),
                "seconds": round(run.seconds, 1),
                "close_ms_median": round(float(np.median(close)), 1) if close else None,
                "cues": {cue: t.as_dict() for cue, t in tallies.items() if t.cues or t.false_events},
                "transcripts": [(s.cycle, s.transcript) for s in run.scenes if s.transcript],
            }
        )
        if progress is not None:
            progress(n + 1, len(scenarios), sc.name, tallies)
    return {
        "scenarios": len(scenarios),
        "fps": fps,
        "seed": seed,
        "cues": {cue: t.as_dict() for cue, t in totals.items()},
        "by_regularity": {reg: {cue: t.as_dict() for cue, t in cues.items()} for reg, cues in sorted(by_reg.items())},
        "runs": rows,
    }


def pick(folder: str | Path, limit: int | None) -> list[Scenario]:
    """The scenarios of a suite folder, at most ``limit`` per regularity (first by file name)."""
    from common.scenario import load_suite

    chosen: list[Scenario] = []
    count: Counter[str] = Counter()
    for sc in load_suite(folder):
        if limit is not None and count[sc.regularity] >= limit:
            continue
        count[sc.regularity] += 1
        chosen.append(sc)
    return chosen


def format_report(report: dict[str, Any]) -> str:
    lines = [
        f"perception on {report['scenarios']} rendered scenarios ({report['fps']:g} fps, seed {report['seed']})",
        f"{'cue':<20} {'cues':>5} {'hits':>5} {'rate':>6} {'false':>6}  other",
    ]
    for cue, t in report["cues"].items():
        rate = "-" if t["rate"] is None else f"{t['rate']:.2f}"
        other = ", ".join(f"{k[:-5]} {v:.2f}" for k, v in t.items() if k.endswith("_rate") and v is not None)
        lines.append(f"{cue:<20} {t['cues']:>5} {t['hits']:>5} {rate:>6} {t['false_events']:>6}  {other}")
    return "\n".join(lines)
