"""Sensor-level Table I: a rendered scene through the real perception models and the rules."""

from __future__ import annotations

import pytest

from common.scenario import parse_scenario
from services.reasoner.core import Reasoner
from services.reasoner.settings import Settings as ReasonerSettings
from services.system_eval import run_trial

NEWCOMER = {
    "name": "system-h2",
    "regularity": "H2",
    "cycles": 4,
    "people": [
        {"id": "alice", "head": [1.25, 0.30, 0.12]},
        {"id": "bob", "head": [1.35, -0.36, 0.14], "present_from": 2},
    ],
    "objects": [{"id": "cup", "label": "red cup", "position": [0.65, -0.12, -0.25]}],
    "events": [{"cycle": 0, "actor": "alice", "action": "speak", "text": "hello robot"}],
    "expect": {"t0": 2, "target": "bob"},
}


@pytest.mark.slow
def test_newcomer_is_chosen_from_rendered_pixels():
    trial = run_trial(parse_scenario(NEWCOMER), lambda: Reasoner(ReasonerSettings(backend="rules")), fps=8.0)
    assert len(trial.chosen) == 4 and set(trial.sources) <= {"rules", "hold"}
    assert trial.chosen[0] == "alice"  # the only person at first
    assert trial.correct, trial.chosen
