"""A person who walks (the scenario's ``move`` event): the format names a bad field, the face
centre is interpolated over time, the renderer draws the person where they are, the observation
simulator sees them there, and the live pursuit error is measured against that position."""

from __future__ import annotations

import numpy as np
import pytest

from common.errors import ConfigError
from common.messages import EyePose, HeadPose, JointState
from common.robot import load_robot
from common.scenario import load_scenario, parse_scenario
from services.behaviour_eval import PURSUIT_SETTLE_S, WALK_SCENARIO, gaze_of, live_pursuit_errors
from simulation.observations import NoiseConfig, simulate
from simulation.render import RenderSettings, ScenarioRenderer

FPS = 10.0


def walker(events: list[dict], **person) -> dict:  # noqa: ANN003
    return {
        "name": "walk-check",
        "cycles": 8,
        "cycle_s": 1.0,
        "people": [{"id": "alice", "head": [1.5, 0.45, 0.1], **person}],
        "objects": [{"id": "cup", "label": "red cup", "position": [0.6, -0.1, -0.25]}],
        "events": events,
    }


WALK = parse_scenario(
    walker([{"cycle": 2, "actor": "alice", "action": "move", "to": [1.5, -0.45, 0.1], "speed_mps": 0.5}])
)


@pytest.mark.parametrize(
    ("event", "field"),
    [
        ({"cycle": 2, "actor": "alice", "action": "move"}, "events[0].to"),
        ({"cycle": 2, "actor": "alice", "action": "speak", "text": "hi", "to": [1, 0, 0]}, "events[0].to"),
        ({"cycle": 2, "actor": "alice", "action": "wave", "speed_mps": 0.5}, "events[0].speed_mps"),
        ({"cycle": 2, "actor": "alice", "action": "move", "to": [1, 0, 0], "speed_mps": 0}, "speed_mps"),
        ({"cycle": 2, "actor": "alice", "action": "move", "to": [1, 0], "speed_mps": 0.5}, "to"),
        ({"cycle": 2, "actor": "alice", "action": "move", "to": [1, 0, 0], "pace": 1}, "pace"),
    ],
)
def test_a_bad_move_names_its_field(event: dict, field: str) -> None:
    with pytest.raises(ConfigError, match=field.replace("[", r"\[").replace("]", r"\]")):
        parse_scenario(walker([event]), "walk.yaml")


def test_overlapping_moves_of_one_person_are_refused() -> None:
    slow = {"cycle": 1, "actor": "alice", "action": "move", "to": [1.5, -0.45, 0.1], "speed_mps": 0.2}  # 4.5 s
    back = {"cycle": 3, "actor": "alice", "action": "move", "to": [1.5, 0.45, 0.1], "duration": 1}
    with pytest.raises(ConfigError, match=r"events\[1\].cycle: alice is still moving"):
        parse_scenario(walker([slow, back]))


def test_the_face_moves_at_constant_speed_then_stays() -> None:
    assert WALK.head_at("alice", 1.9) == (1.5, 0.45, 0.1)
    np.testing.assert_allclose(WALK.head_at("alice", 2.5), (1.5, 0.2, 0.1))
    np.testing.assert_allclose(WALK.head_at("alice", 3.0), (1.5, -0.05, 0.1))
    assert WALK.head_at("alice", 3.8) == (1.5, -0.45, 0.1)  # 0.9 m at 0.5 m/s: 1.8 s
    assert WALK.head_at("alice", 7.0) == (1.5, -0.45, 0.1)
    over = parse_scenario(
        walker([{"cycle": 2, "actor": "alice", "action": "move", "to": [1.5, 0.05, 0.1], "duration": 2}])
    )
    np.testing.assert_allclose(over.head_at("alice", 3.0), (1.5, 0.25, 0.1))  # 0.4 m over 2 cycles


def test_a_second_move_starts_where_the_first_ended() -> None:
    s = load_scenario(WALK_SCENARIO)
    first, second = s.moves()
    assert second[3] == first[4]
    assert s.head_positions("alice") == [s.people[0].head, first[4], second[4]]


def centroid(frame, pid: str) -> np.ndarray:
    v, u = np.nonzero(frame.labels == frame.label_ids.index(pid))
    assert len(u) > 500
    return np.array([u.mean(), v.mean()])


def test_the_walking_persons_pixels_move_with_the_face() -> None:
    r = ScenarioRenderer(WALK, settings=RenderSettings(fps=FPS, seed=1, color_noise=0, depth_noise_m=0, depth_holes=0))
    before, middle, after = (r.frame(int(round(t * FPS))) for t in (1.0, 2.9, 5.0))
    c0, c1, c2 = centroid(before, "alice"), centroid(middle, "alice"), centroid(after, "alice")
    assert c0[0] < c1[0] < c2[0]  # walking to her right: to the image right
    for frame, t in ((before, 1.0), (middle, 2.9), (after, 5.0)):
        u, v, _ = r.camera.project(np.asarray(WALK.head_at("alice", t)))
        assert frame.labels[int(v), int(u)] == frame.label_ids.index("alice")  # the face centre is hers
    assert not np.array_equal(before.color, after.color)
    still = ScenarioRenderer(parse_scenario(walker([])), settings=r.settings)
    assert np.array_equal(still.frame(int(1.0 * FPS)).color, before.color)  # before the walk, as if standing


def test_the_observation_simulator_sees_her_where_she_is() -> None:
    cycles = simulate(WALK, NoiseConfig.preset("none"), seed=0)
    ys = []
    for sim in cycles:
        alice = next(c for c in sim.scene.candidates if sim.truth[c.track_id] == "alice")
        ys.append(alice.point_3d[1])
    assert ys[0] == pytest.approx(0.45, abs=0.03) and ys[1] == pytest.approx(0.45, abs=0.03)
    assert ys[2] == pytest.approx(-0.05, abs=0.03)  # the end of cycle 2: 1 s into the walk
    assert ys[-1] == pytest.approx(-0.45, abs=0.03)


def test_live_pursuit_error_is_against_the_face_at_each_states_time() -> None:
    robot = load_robot("head")
    origin = 10**12
    start, end, ev, _, _ = WALK.moves()[0]

    def looking_at(t: float, point) -> JointState:  # noqa: ANN001
        o = np.asarray(gaze_of(JointState(stamp_ns=0, eye=EyePose(), head=HeadPose()), robot.eye_offset_m)[0])
        d = np.asarray(point) - o
        yaw, pitch = float(np.arctan2(d[1], d[0])), float(-np.arctan2(d[2], np.hypot(d[0], d[1])))
        return JointState(stamp_ns=origin + round(t * 1e9), eye=EyePose(), head=HeadPose(yaw=yaw, pitch=pitch))

    times = np.arange(0.0, 7.0, 0.05) + 0.0125  # off the walk's boundaries
    fixed = [looking_at(t, WALK.people[0].head) for t in times]  # never follows
    errors = live_pursuit_errors(WALK, origin, fixed, robot.eye_offset_m)
    assert len(errors) == sum(start + PURSUIT_SETTLE_S <= t <= end for t in times)
    assert max(errors) > 25 and min(errors) > 5
    assert errors == sorted(errors)  # she walks away from where the gaze stays
    following = [looking_at(t, WALK.head_at("alice", t)) for t in times]
    assert (
        max(live_pursuit_errors(WALK, origin, following, robot.eye_offset_m)) < 1.5
    )  # the eyes ride on the turning head
