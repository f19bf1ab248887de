from __future__ import annotations

import base64

import pytest

from common.errors import ConfigError
from common.messages import GazeTarget, HistoryEntry, InteractionHistory, SceneEvent
from common.scenario import parse_scenario
from services.reasoner.prompt import build_prompt, load_templates
from simulation.observations import NoiseConfig, simulate

SCENARIO = parse_scenario(
    {
        "name": "prompt-check",
        "cycles": 4,
        "people": [{"id": "alice", "head": [1.2, 0.3, 0.1]}, {"id": "bob", "head": [1.4, -0.3, 0.1]}],
        "objects": [{"id": "cup", "label": "red cup", "position": [0.6, -0.1, -0.2]}],
        "events": [{"cycle": 2, "actor": "bob", "action": "speak", "text": "look at the red cup"}],
    }
)


def scenes():
    return [c for c in simulate(SCENARIO, NoiseConfig.preset("none"), seed=1, render=True)]


def test_text_prompt_has_regularities_description_previous_target_and_history():
    cycles = scenes()
    scene, prev = cycles[2].scene, cycles[1].scene
    alice = next(c for c in scene.candidates if c.label == "alice")
    history = InteractionHistory(
        k=10,
        last_cycle=1,
        previous_scene=prev,
        previous_target=GazeTarget(cycle=1, mark=9, track_id=alice.track_id, label="alice", category="person"),
        entries=[
            HistoryEntry(
                cycle=0,
                transcript="how was your weekend",
                events=[SceneEvent(type="speaking", actor=alice.track_id, text="how was your weekend")],
                target_track=alice.track_id,
                target_label="alice",
            )
        ],
    )
    prompt = build_prompt(scene, history)
    for rule in ("Deictic", "Social orienting", "Turn-taking", "Joint attention"):
        assert rule in prompt.system
    assert scene.description in prompt.text
    assert f"[{alice.mark}] person 'alice' (track {alice.track_id}), chosen in cycle 1" in prompt.text
    assert f"[{alice.mark}] person 'alice' said \"how was your weekend\"" in prompt.text
    assert "- cycle 0:" in prompt.text
    assert prompt.marks == sorted(c.mark for c in scene.candidates)
    assert ", ".join(map(str, prompt.marks)) in prompt.text
    assert prompt.template == "gaze-v1"


def test_visual_prompt_is_the_marked_image_as_a_data_url():
    cycles = scenes()
    history = InteractionHistory(k=10, last_cycle=1, previous_scene=cycles[1].scene)
    one = build_prompt(cycles[2].scene, history)
    two = build_prompt(cycles[2].scene, history, previous_image=True)
    assert len(one.images) == 1 and len(two.images) == 2
    parts = two.messages()[1]["content"]
    urls = [p["image_url"]["url"] for p in parts if p["type"] == "image_url"]
    assert base64.b64decode(urls[0].split(",", 1)[1]) == cycles[2].scene.image
    assert urls[1].startswith("data:image/jpeg;base64,")


def test_without_history_the_prompt_says_so():
    prompt = build_prompt(scenes()[0].scene, None)
    assert "(no history available)" in prompt.text and "nothing yet" in prompt.text


def test_templates_are_versioned_files():
    tpl = load_templates("gaze-v1")
    assert "$description" in tpl.user.template
    with pytest.raises(ConfigError, match="unknown prompt template"):
        load_templates("no-such-version")
