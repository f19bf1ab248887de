from __future__ import annotations

import pytest

from common.messages import Candidate, SceneEvent, SceneObservation
from common.scenario import load_suite
from services.reasoner.core import Reasoner
from services.reasoner.evaluate import SUITE, run_trial
from services.reasoner.rules import RuleReasoner
from services.reasoner.settings import Settings as ReasonerSettings
from services.reasoner.text import match_label, names_person, tokens
from simulation.observations import NoiseConfig


def person(mark, track, name, x=1.2, y=0.0, conf=0.9) -> Candidate:
    return Candidate(
        mark=mark,
        category="person",
        track_id=track,
        label=name,
        box=(0, 0, 10, 10),
        face_box=(2, 0, 8, 4),
        point_2d=(5, 2),
        point_3d=(x, y, 0.1),
        confidence=conf,
    )


def obj(mark, track, label, y=0.0) -> Candidate:
    return Candidate(
        mark=mark,
        category="object",
        track_id=track,
        label=label,
        box=(20, 20, 30, 30),
        point_2d=(25, 25),
        point_3d=(0.6, y, -0.2),
    )


def scene(cycle, cands, events=()) -> SceneObservation:
    return SceneObservation(cycle=cycle, candidates=list(cands), events=list(events))


def speak(track, text, onset=0.1) -> SceneEvent:
    return SceneEvent(type="speaking", actor=track, text=text, onset_s=onset)


@pytest.mark.parametrize("regularity", ["H1", "H2", "H3", "H4"])
def test_one_scenario_per_regularity_is_solved_without_noise(regularity):
    scenario = load_suite(SUITE / regularity)[0]
    trial = run_trial(scenario, Reasoner(ReasonerSettings(backend="rules")), NoiseConfig.preset("none"), seed=0)
    assert trial.correct, (scenario.name, trial.chosen)


@pytest.mark.parametrize("regularity", ["H1", "H2", "H3", "H4"])
def test_one_scenario_per_regularity_under_default_noise_picks_a_cue_target(regularity):
    scenario = load_suite(SUITE / regularity)[1]
    trial = run_trial(scenario, Reasoner(ReasonerSettings(backend="rules")), NoiseConfig(), seed=0)
    assert trial.correct, (scenario.name, trial.chosen)


def test_reference_matching_tolerates_asr_errors_but_not_near_misses_alone():
    assert match_label("red cup", tokens("look at the red cap")).score > 0.6  # noun misheard, colour heard
    assert match_label("red cup", tokens("look at the cup")).score >= 0.6
    assert match_label("red cup", tokens("look at the cap")).score < 0.6  # a near miss alone does not name it
    assert match_label("green plant", tokens("that sounds like a good plan")).score < 0.6
    assert names_person("carol", tokens("this is my friend carol")) == 4
    assert names_person("carol", tokens("carol what do you think")) is None  # a vocative, not a reference


def test_speech_reference_beats_the_speaker_and_persists():
    r = RuleReasoner()
    cands = [person(1, "t1", "alice"), obj(2, "t2", "red cup"), obj(3, "t3", "blue book", y=0.3)]
    assert r.reason(scene(0, cands, [speak("t1", "how was your weekend")])).track == "t1"
    d = r.reason(scene(1, cands, [speak("t1", "please look at the blue book")]))
    assert (d.track, d.regularity) == ("t3", "H1") and "mentioned" in d.reason
    assert r.reason(scene(2, cands, [speak("t1", "it is new")])).track == "t3"


def test_pointing_and_naming_corefer():
    r = RuleReasoner()
    cands = [person(1, "t1", "alice"), obj(2, "t2", "red cup"), obj(3, "t3", "blue book", y=0.3)]
    events = [
        speak("t1", "look at the red cup"),
        SceneEvent(type="pointing", actor="t1", target_track="t3", target_mark=3),
    ]
    assert r.reason(scene(0, cands, events)).track == "t2"


def test_newcomer_wins_but_a_track_switch_is_not_a_newcomer():
    r = RuleReasoner()
    alice, bob = person(1, "t1", "alice", y=0.3), person(2, "t2", "bob", y=-0.3)
    r.reason(scene(0, [alice, bob], [speak("t1", "hello there")]))
    again = person(1, "t9", "alice", y=0.31)  # the tracker gave alice a new id
    d = r.reason(scene(1, [again, bob], [SceneEvent(type="entered", actor="t9")]))
    assert d.regularity != "H2" and r.canonical("t9") == "t1"
    carol = person(3, "t5", "carol", x=1.6, y=0.0)
    d = r.reason(scene(2, [again, bob, carol], [SceneEvent(type="entered", actor="t5"), speak("t9", "so anyway")]))
    assert (d.track, d.regularity) == ("t5", "H2")


def test_low_confidence_person_is_not_a_newcomer():
    r = RuleReasoner()
    r.reason(scene(0, [person(1, "t1", "alice")]))
    d = r.reason(scene(1, [person(1, "t1", "alice"), person(2, "t7", "person", x=2.0, y=0.5, conf=0.3)]))
    assert d.regularity != "H2"


def test_turn_taking_follows_the_new_speaker():
    r = RuleReasoner()
    cands = [person(1, "t1", "alice", y=0.3), person(2, "t2", "bob", y=-0.3), obj(3, "t3", "red cup")]
    for c in range(3):
        r.reason(scene(c, cands, [speak("t1", "we went to the lake")]))
    d = r.reason(scene(3, cands, [speak("t1", "and then", onset=0.0), speak("t2", "I disagree", onset=0.9)]))
    assert (d.track, d.regularity) == ("t2", "H3")


def test_joint_attention_needs_two_lookers():
    r = RuleReasoner()
    a, b, c = person(1, "t1", "alice", y=0.4), person(2, "t2", "bob"), person(3, "t3", "carol", y=-0.4)
    book, cup = obj(4, "t4", "blue book"), obj(5, "t5", "red cup", y=0.2)
    looks = [
        SceneEvent(type="looking", actor="t1", target_track="t4"),
        SceneEvent(type="looking", actor="t3", target_track="t4"),
    ]
    r.reason(scene(0, [a, b, c, book, cup], [speak("t2", "nice day")]))
    d = r.reason(scene(1, [a, b, c, book, cup], looks))
    assert (d.track, d.regularity) == ("t4", "H4")


def test_idle_persists_then_glances_then_returns():
    r = RuleReasoner()
    cands = [person(1, "t1", "alice"), person(2, "t2", "bob", x=2.0)]
    picks = [r.reason(scene(0, cands, [speak("t1", "hi")])).track]
    picks += [r.reason(scene(c, cands)).track for c in range(1, 12)]
    assert picks[0] == "t1" and "t2" in picks  # a glance at bob: no staring
    glance = picks.index("t2")
    assert picks[glance + 1] == "t1"  # and back to the engaged person
    runs = "".join("a" if p == "t1" else "b" for p in picks)
    assert "b" * 2 not in runs and "a" * (r.settings.stare_limit + r.settings.hold_cycles + 2) not in runs


def test_missing_detection_holds_the_target():
    r = RuleReasoner()
    alice, bob = person(1, "t1", "alice"), person(2, "t2", "bob", x=2.0)
    r.reason(scene(0, [alice, bob], [speak("t1", "let me tell you")]))
    d = r.reason(scene(1, [bob], [speak("t1", "what happened")]))
    assert d.hold and d.track == "t1" and d.mark is None
    assert r.reason(scene(2, [alice, bob], [speak("t1", "yesterday")])).track == "t1"


def test_nothing_to_look_at():
    d = RuleReasoner().reason(scene(0, []))
    assert d.track is None and d.mark is None
