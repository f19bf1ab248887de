"""Referring expressions over perception's labels ("small red object", "person in orange"), speech
that arrives late or without a speaker, and the simulator's perception-style option."""

from __future__ import annotations

import re

import pytest

from common.messages import Candidate, SceneEvent, SceneObservation
from common.scenario import load_suite, parse_scenario
from services.reasoner.core import Reasoner
from services.reasoner.evaluate import SUITE, run_trial
from services.reasoner.rules import RuleReasoner
from services.reasoner.settings import Settings as ReasonerSettings
from services.reasoner.text import match_label, names_person, similar, tokens
from simulation.observations import NoiseConfig, simulate


def person(mark, track, label, y=0.3, conf=0.9) -> Candidate:
    return Candidate(
        mark=mark,
        category="person",
        track_id=track,
        label=label,
        box=(0, 0, 10, 10),
        face_box=(2, 0, 8, 4),
        point_2d=(5, 2),
        point_3d=(1.3, y, 0.1),
        confidence=conf,
    )


def obj(mark, track, label, y=0.2) -> Candidate:
    return Candidate(
        mark=mark,
        category="object",
        track_id=track,
        label=label,
        box=(20, 20, 30, 30),
        point_2d=(25, 25),
        point_3d=(0.7, y, -0.2),
        confidence=0.8,
    )


def scene(cycle, cands, events=(), transcript=None) -> SceneObservation:
    events = list(events)
    if transcript is None:
        transcript = " ".join(e.text for e in events if e.type == "speaking" and e.text)
    return SceneObservation(cycle=cycle, candidates=list(cands), events=events, transcript=transcript)


def speak(track, text=None, onset=0.2) -> SceneEvent:
    return SceneEvent(type="speaking", actor=track, text=text, onset_s=onset)


def look(track, target) -> SceneEvent:
    return SceneEvent(type="looking", actor=track, target_track=target)


# --------------------------------------------------------------------------- matching


def test_descriptive_object_labels_match_colour_and_size_not_the_noun():
    red = "small red object"
    assert match_label(red, tokens("look at the red pill")).score >= 0.6  # the segmenter cannot name a pill
    assert match_label(red, tokens("the little red ball")).score > match_label(red, tokens("the red ball")).score
    assert match_label(red, tokens("the big red ball")).score < match_label(red, tokens("the red ball")).score
    assert match_label(red, tokens("the little robot")).score == 0  # a size word alone names nothing
    assert match_label("medium blue object", tokens("look at the red pill")).score == 0
    assert match_label(red, tokens("look at the read cup")).score >= 0.6  # a colour homophone from ASR
    assert match_label("object", tokens("look at that object")).score == 0


def test_named_labels_still_need_their_noun_and_tolerate_vowel_errors():
    assert match_label("red cup", tokens("look at the red pill")).score < 0.6
    assert match_label("white bowl", tokens("of the white bawl")).score >= 0.6  # one vowel misheard
    assert match_label("white hat", tokens("of the white bawl")).score < 0.6
    assert similar("bowl", "bawl") and not similar("book", "back") and similar("big", "large")


def test_clothing_colour_names_a_person_only_in_a_clothing_phrase():
    assert names_person("person in orange", tokens("ask the one in orange")) == 4
    assert names_person("person in orange", tokens("the guy wearing the orange shirt")) == 4
    assert names_person("person in orange", tokens("look at the orange")) is None  # the fruit, or an orange object
    assert names_person("person", tokens("the person in orange")) is None


# --------------------------------------------------------------------------- the demo's observation


def demo_cands(marks=(1, 2, 3)) -> list[Candidate]:
    return [
        person(marks[0], "P1", "person in orange", y=0.4),
        obj(marks[1], "O1", "medium blue object", y=0.3),
        obj(marks[2], "O2", "small red object", y=-0.2),
    ]


def test_a_deictic_reference_to_a_present_object_beats_the_speaker():
    r = RuleReasoner()
    first = r.reason(scene(0, demo_cands(), [speak("P1", "the little robot")]))
    assert first.track == "P1"
    d = r.reason(scene(1, demo_cands((2, 1, 3)), [speak("P1", "look at the red pill")]))
    assert (d.track, d.mark, d.regularity) == ("O2", 3, "H1") and "small red object" in d.reason


def test_a_reference_heard_without_a_speaking_event_still_counts():
    r = RuleReasoner()
    r.reason(scene(0, demo_cands(), [speak("P1", "the little robot")]))
    d = r.reason(scene(1, demo_cands(), [], transcript="look at the red pill"))  # speaker unknown
    assert (d.track, d.regularity) == ("O2", "H1") and "someone" in d.reason


def test_words_a_cycle_late_go_to_the_voice_heard_without_words():
    r = RuleReasoner()
    cands = demo_cands() + [person(4, "P2", "person in blue", y=-0.4)]
    r.reason(scene(0, cands, [speak("P2", "nice weather")]))
    r.reason(scene(1, cands, [speak("P1")]))  # voice and mouth, words still being recognised
    d = r.reason(scene(2, cands, [], transcript="look at the red pill"))
    assert d.track == "O2" and "person 'person in orange'" in d.reason


def test_a_flickering_colour_name_is_still_matched():
    r = RuleReasoner()
    labels = ["small red object", "small red object", "small orange object"]  # misnamed in the last frame
    for cycle, label in enumerate(labels):
        d = r.reason(
            scene(
                cycle,
                [person(1, "P1", "person in blue"), obj(2, "O2", label), obj(3, "O3", "medium green object")],
                [speak("P1", "look at the red one")] if cycle == 2 else [],
            )
        )
    assert d.track == "O2"


# --------------------------------------------------------------------------- turns and looks


def test_a_previous_speaker_heard_once_right_after_losing_the_turn_does_not_take_it_back():
    r = RuleReasoner()
    cands = [person(1, "A", "alice", y=0.4), person(2, "B", "bob", y=-0.4)]
    for cycle in range(3):
        r.reason(scene(cycle, cands, [speak("A", "we went to the lake")]))
    assert r.reason(scene(3, cands, [speak("B", "that reminds me")])).track == "B"
    assert r.reason(scene(4, cands, [speak("A", "of last summer")])).track == "B"  # likely misattributed
    assert r.reason(scene(5, cands, [speak("A", "anyway as I said")])).track == "A"  # heard twice: a real turn


def test_a_new_voice_takes_the_turn_when_both_are_heard():
    r = RuleReasoner()
    cands = [person(1, "A", "alice", y=0.4), person(2, "B", "bob", y=-0.4)]
    r.reason(scene(0, cands, [speak("A", "we went to the lake")]))
    d = r.reason(scene(3, cands, [speak("B", "I disagree", onset=0.1), speak("A", "and then", onset=0.9)]))
    assert (d.track, d.regularity) == ("B", "H3")


def test_a_backchannel_takes_no_turn_from_joint_attention():
    r = RuleReasoner()
    a, b, c = person(1, "A", "alice", y=0.4), person(2, "B", "bob", y=0.0), person(3, "C", "carol", y=-0.4)
    cup = obj(4, "O", "red cup")
    r.reason(scene(0, [a, b, c, cup], [speak("A", "how was your weekend")]))
    r.reason(scene(1, [a, b, c, cup], [look("B", "O"), look("C", "O")]))
    d = r.reason(scene(2, [a, b, c, cup], [speak("B", "wow")]))  # the looks missed this cycle
    assert (d.track, d.regularity) == ("O", "H4")


def test_lookers_reported_in_different_cycles_make_joint_attention():
    r = RuleReasoner()
    a, b, c = person(1, "A", "alice", y=0.4), person(2, "B", "bob", y=0.0), person(3, "C", "carol", y=-0.4)
    cup, book = obj(4, "O", "red cup"), obj(5, "K", "blue book", y=-0.1)
    r.reason(scene(0, [a, b, c, cup, book], [speak("A", "how was your weekend")]))
    r.reason(scene(1, [a, b, c, cup, book], [look("B", "O")]))
    r.reason(scene(2, [a, b, c, cup, book], []))  # both looks missed
    d = r.reason(scene(3, [a, b, c, cup, book], [look("C", "O")]))
    assert (d.track, d.regularity) == ("O", "H4") and "joint attention" in d.reason


def test_an_ambiguous_reference_prefers_a_detected_candidate_then_the_other_reading():
    r = RuleReasoner()
    p = person(1, "P1", "person in blue")
    r1, r2 = obj(2, "R1", "medium red object", y=0.3), obj(3, "R2", "medium red object", y=-0.3)
    r.reason(scene(0, [p, r1, r2], [speak("P1", "how are you")]))
    d = r.reason(scene(1, [p, r2], [speak("P1", "look at the red one")]))  # R1 missed this cycle
    assert d.track == "R2" and not d.hold
    d = r.reason(scene(2, [p, r1, r2]))
    assert d.track == "R1" and "another reading" in d.reason  # then the other one that fits


def test_a_low_confidence_newcomer_loses_to_a_confident_one():
    r = RuleReasoner()
    r.reason(scene(0, [person(1, "A", "alice")]))
    cands = [
        person(1, "A", "alice"),
        person(2, "S", "person", y=-0.5, conf=0.62),
        person(3, "N", "nina", y=0.0, conf=0.9),
    ]
    assert r.reason(scene(1, cands)).track == "N"


# --------------------------------------------------------------------------- simulator


SCENARIO = parse_scenario(
    {
        "name": "perception-style",
        "regularity": "H1",
        "cycles": 6,
        "people": [
            {"id": "alice", "head": [1.2, 0.3, 0.1]},
            {"id": "bob", "head": [1.4, -0.3, 0.1], "appearance": "green"},
        ],
        "objects": [
            {"id": "cup", "label": "red cup", "position": [0.6, -0.1, -0.2], "size_m": 0.06},
            {"id": "book", "label": "book", "position": [0.7, 0.15, -0.2], "size_m": 0.25},
        ],
        "events": [
            {"cycle": 1, "actor": "bob", "action": "speak", "text": "how was your weekend"},
            {"cycle": 3, "actor": "alice", "action": "speak", "text": "look at the red cup", "duration": 2},
        ],
        "expect": {"t0": 3, "target": "cup"},
    }
)
LABEL = re.compile(
    r"^(small|medium|large) (red|orange|yellow|green|cyan|blue|purple|pink|white|grey|black|brown) object$"
)


def test_perception_style_labels_come_from_the_scenario_colours_and_sizes():
    noise = NoiseConfig.preset("none").model_copy(update={"label_style": "perception"})
    for sim in simulate(SCENARIO, noise, seed=0):
        labels = {sim.truth[c.track_id]: c.label for c in sim.scene.candidates}
        assert labels == {
            "alice": "person in orange",
            "bob": "person in green",
            "cup": "small red object",
            "book": "large blue object",
        }  # a book without a colour word: the renderer's blue


def test_perception_preset_keeps_the_base_noise_and_adds_label_and_speech_noise():
    plain = simulate(SCENARIO, NoiseConfig(), seed=5)
    styled = simulate(SCENARIO, NoiseConfig(label_style="perception"), seed=5)
    for a, b in zip(plain, styled):  # the same detections, boxes and tracks: only the labels differ
        assert [(c.track_id, c.box) for c in a.scene.candidates] == [(c.track_id, c.box) for c in b.scene.candidates]
    labels = [
        c.label
        for sc in load_suite(SUITE / "H1")[:6]
        for sim in simulate(sc, NoiseConfig.preset("perception"), 1)
        for c in sim.scene.candidates
        if c.category == "object"
    ]
    assert labels and all(LABEL.match(x) for x in labels)


def test_speech_timing_late_words_and_unknown_speakers():
    late = simulate(SCENARIO, NoiseConfig.preset("none").model_copy(update={"transcript_late": 1.0}), seed=0)
    speaking = {
        sim.scene.cycle: [(sim.truth[e.actor], e.text) for e in sim.scene.events if e.type == "speaking"]
        for sim in late
    }
    assert speaking[1] == [("bob", None)] and speaking[2] == [("bob", "how was your weekend")]
    # an utterance over two cycles: each part's words come a cycle late, on the speaker's own event
    assert speaking[3] == [("alice", None)] and speaking[4] == [("alice", "look at the")]
    assert speaking[5] == [("alice", "red cup")]
    unknown = simulate(SCENARIO, NoiseConfig.preset("none").model_copy(update={"speaker_unknown": 1.0}), seed=0)
    assert all(e.type != "speaking" for sim in unknown for e in sim.scene.events)
    assert unknown[1].scene.transcript == "how was your weekend"
    assert " ".join(sim.scene.transcript for sim in unknown[3:5]) == "look at the red cup"


def test_perception_style_is_deterministic_by_seed():
    from common.codec import encode

    a = [encode(s.scene) for s in simulate(SCENARIO, NoiseConfig.preset("perception"), seed=3)]
    assert a == [encode(s.scene) for s in simulate(SCENARIO, NoiseConfig.preset("perception"), seed=3)]


@pytest.mark.parametrize("regularity", ["H1", "H2", "H3", "H4"])
def test_rules_solve_a_scenario_per_regularity_with_perception_labels(regularity):
    scenario = load_suite(SUITE / regularity)[0]
    noise = NoiseConfig.preset("none").model_copy(update={"label_style": "perception", "colour_confusion": 0.0})
    trial = run_trial(scenario, Reasoner(ReasonerSettings(backend="rules")), noise, seed=0)
    assert trial.correct, (scenario.name, trial.chosen)
