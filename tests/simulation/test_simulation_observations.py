from __future__ import annotations

import numpy as np

from common.codec import encode
from common.geometry import invert_transform, project, transform_points
from common.robot import load_robot
from common.scenario import load_suite, parse_scenario
from services.reasoner.evaluate import SUITE
from simulation.observations import NoiseConfig, simulate

SCENARIO = parse_scenario(
    {
        "name": "sim-check",
        "regularity": "H1",
        "cycles": 6,
        "people": [
            {"id": "alice", "head": [1.2, 0.3, 0.1]},
            {"id": "bob", "head": [1.4, -0.3, 0.1], "present_from": 2},
            {"id": "ghost", "head": [-1.0, 0.0, 0.1]},
        ],  # behind the robot: never in view
        "objects": [{"id": "cup", "label": "red cup", "position": [0.6, -0.1, -0.2]}],
        "events": [
            {"cycle": 3, "actor": "alice", "action": "point", "target": "cup"},
            {"cycle": 3, "actor": "alice", "action": "speak", "text": "look at the red cup", "duration": 2},
        ],
        "expect": {"t0": 3, "target": "cup"},
    }
)


def wire(cycles) -> list[bytes]:
    return [encode(c.scene) for c in cycles]


def test_same_seed_same_bytes_other_seed_differs():
    a, b = simulate(SCENARIO, NoiseConfig(), seed=7), simulate(SCENARIO, NoiseConfig(), seed=7)
    assert wire(a) == wire(b)
    assert wire(simulate(SCENARIO, NoiseConfig(), seed=8)) != wire(a)


def test_noise_free_observation_matches_the_scenario():
    cycles = simulate(SCENARIO, NoiseConfig.preset("none"), seed=0)
    for sim in cycles:
        seen = sorted(sim.truth[c.track_id] for c in sim.scene.candidates)
        expected = sorted(["alice", "cup"] + (["bob"] if sim.scene.cycle >= 2 else []))
        assert seen == expected  # the ghost behind the robot is never a candidate
        assert sorted(c.mark for c in sim.scene.candidates) == list(range(1, len(seen) + 1))
        assert sim.scene.description.startswith(f"Cycle {sim.scene.cycle}:")
    entered = [sim.truth[e.actor] for sim in cycles for e in sim.scene.events if e.type == "entered"]
    assert entered == ["bob"]
    at_t0 = cycles[3].scene
    pointing = next(e for e in at_t0.events if e.type == "pointing")
    assert cycles[3].truth[pointing.target_track] == "cup"
    assert at_t0.candidate(pointing.target_mark).track_id == pointing.target_track
    heard = " ".join(e.text for sim in cycles[3:5] for e in sim.scene.events if e.type == "speaking")
    assert heard == "look at the red cup"  # split across the utterance's two cycles


def test_candidates_project_with_the_robot_camera():
    cam = load_robot("head").camera
    T = invert_transform(cam.T_base_cam())
    sim = simulate(SCENARIO, NoiseConfig.preset("none"), seed=0)[0]
    for c in sim.scene.candidates:
        entity = sim.truth[c.track_id]
        u, v = project(transform_points(T, np.asarray(SCENARIO.position_of(entity))), cam.fx, cam.fy, cam.cx, cam.cy)
        assert np.allclose(c.point_2d, (u, v), atol=1e-6)
        assert np.allclose(c.point_3d, SCENARIO.position_of(entity))
        x0, y0, x1, y1 = c.face_box or c.box
        assert x0 <= u <= x1 and y0 <= v <= y1 and 0 <= c.box[0] < c.box[2] <= cam.width


def test_marks_change_but_tracks_stay():
    cycles = simulate(SCENARIO, NoiseConfig.preset("none"), seed=3)
    marks = {
        tuple(
            (sim.truth[c.track_id], c.mark) for c in sorted(sim.scene.candidates, key=lambda c: sim.truth[c.track_id])
        )
        for sim in cycles[2:]
    }
    tracks = {c.track_id for sim in cycles for c in sim.scene.candidates if sim.truth[c.track_id] == "alice"}
    assert len(marks) > 1 and len(tracks) == 1


def test_default_noise_perturbs_what_perception_reports():
    scenarios = load_suite(SUITE / "H1")[:8]
    clean = [c.scene for s in scenarios for c in simulate(s, NoiseConfig.preset("none"), 0)]
    noisy = [c.scene for s in scenarios for c in simulate(s, NoiseConfig(), 0)]
    assert sum(len(s.candidates) for s in noisy) != sum(len(s.candidates) for s in clean)
    assert any(c.point_3d is None for s in noisy for c in s.candidates)  # missing depth happens
    assert all(c.point_3d is not None for s in clean for c in s.candidates)
    clean_words = " ".join(s.transcript for s in clean).split()
    noisy_words = " ".join(s.transcript for s in noisy).split()
    assert clean_words != noisy_words  # ASR word errors


def test_render_makes_a_jpeg_of_the_marked_scene():
    sim = simulate(SCENARIO, NoiseConfig.preset("none"), seed=0, render=True)[0]
    assert sim.scene.image[:2] == b"\xff\xd8"
