"""The sensor-level evaluation: scoring rules on a hand-made run, and one rendered scenario
through the real pipeline."""

from __future__ import annotations

import shutil

import numpy as np
import pytest

from common.messages import Candidate, SceneEvent, SceneObservation
from common.scenario import parse_scenario
from services.perception.evaluate import ScenarioRun, keywords, run_scenario, score
from simulation.render.renderer import SpeechSpan

S = 1_000_000_000
SCENE = {
    "name": "eval-test",
    "cycles": 4,
    "cycle_s": 1.5,
    "people": [{"id": "ann", "head": [1.2, 0.25, 0.12]}, {"id": "ben", "head": [1.3, -0.3, 0.14], "present_from": 2}],
    "objects": [{"id": "cup", "label": "red cup", "position": [0.65, -0.1, -0.25], "size_m": 0.1}],
    "events": [
        {"cycle": 0, "actor": "ann", "action": "speak", "text": "look at the red cup"},
        {"cycle": 1, "actor": "ann", "action": "point", "target": "cup"},
        {"cycle": 3, "actor": "ben", "action": "look", "target": "cup"},
    ],
}


def _labels() -> np.ndarray:
    """Label image: ann's face at (100..140, 60..100), ben's at (500..540, 60..100), the cup below."""
    lab = np.zeros((480, 640), np.int16)
    lab[60:100, 100:140], lab[60:100, 500:540], lab[300:340, 300:340] = 2, 3, 4
    return lab


def _scene(cycle: int, events: list[SceneEvent], transcript: str = "", ben: bool = True) -> SceneObservation:
    cands = [
        Candidate(
            mark=1,
            category="person",
            track_id="P1",
            box=(90, 50, 150, 200),
            face_box=(100, 60, 140, 100),
            point_2d=(120, 80),
        ),
        Candidate(mark=2, category="object", track_id="O1", box=(300, 300, 340, 340), point_2d=(320, 320)),
    ]
    if ben:
        cands.append(
            Candidate(
                mark=3,
                category="person",
                track_id="P2",
                box=(490, 50, 550, 200),
                face_box=(500, 60, 540, 100),
                point_2d=(520, 80),
            )
        )
    return SceneObservation(
        cycle=cycle,
        window_start_ns=int(cycle * 1.5 * S),
        window_end_ns=int((cycle + 1) * 1.5 * S),
        candidates=cands,
        events=events,
        transcript=transcript,
    )


def test_scoring_rules_on_a_hand_made_run():
    sc = parse_scenario(SCENE)
    ev = SceneEvent
    scenes = [
        _scene(0, [ev(type="speaking", actor="P1", text="look at the red")], "look at the red", ben=False),
        _scene(
            1,
            [ev(type="speaking", actor="P1", text="cup"), ev(type="pointing", actor="P1", target_track="O1")],
            "cup",
            ben=False,
        ),
        _scene(
            2, [ev(type="entered", actor="P2"), ev(type="looking", actor="P1", target_track="O1")]
        ),  # a look nobody made
        _scene(3, [ev(type="looking", actor="P2", target_track="P1")]),  # ben looks, at the wrong target
    ]
    scenes[2].candidates = [c for c in scenes[2].candidates if c.track_id != "O1"]  # the cup missed once
    phantom = Candidate(mark=4, category="object", track_id="O2", box=(10, 400, 50, 440), point_2d=(30, 420))
    scenes[3].candidates.append(phantom)  # over the background: no scenario object
    run = ScenarioRun(
        sc,
        scenes,
        {c: _labels() for c in range(4)},
        ["background", "table", "ann", "ben", "cup"],
        [SpeechSpan("ann", "look at the red cup", 0.2, 1.8, np.zeros(1))],
        1.0,
    )
    t = score(run)
    assert (t["entered"].cues, t["entered"].hits) == (1, 1)
    assert (t["speaking"].cues, t["speaking"].hits) == (2, 2)  # the utterance overlaps cycles 0 and 1 by >= 0.2 s
    assert (t["transcript_keyword"].cues, t["transcript_keyword"].hits) == (1, 1)  # "red" and "cup" heard in time
    assert (t["pointing_target"].cues, t["pointing_target"].hits) == (1, 1)
    assert (t["looking_target"].cues, t["looking_target"].hits, t["looking_target"].extra["any"]) == (1, 0, 1)
    assert t["looking_target"].false_events == 1 and t["pointing_target"].false_events == 0
    assert (t["object"].cues, t["object"].hits, t["object"].false_events) == (4, 3, 1)  # the cup in each cycle


def test_keywords_name_objects_else_content_words():
    sc = parse_scenario(SCENE)
    assert keywords("look at the red cup", sc) == ["red", "cup"]
    assert keywords("the weather is lovely today", sc) == ["weather", "lovely", "today"]


@pytest.mark.slow
@pytest.mark.skipif(shutil.which("espeak-ng") is None, reason="espeak-ng is not installed")
def test_a_rendered_scenario_through_the_real_pipeline():
    """Rendered offline, perceived by the real models: one scene per cycle, the tracks matched
    to the scenario's people and objects, and the pointing at the cup found with its target."""
    sc = parse_scenario(SCENE)
    run = run_scenario(sc, fps=10.0)
    assert [s.cycle for s in run.scenes] == [0, 1, 2, 3]
    assert set(run.final_labels) == {0, 1, 2, 3}
    t = score(run)
    assert t["pointing_target"].hits == 1 and t["entered"].hits == 1
    assert t["speaking"].cues == 2 and t["speaking"].hits >= 1
