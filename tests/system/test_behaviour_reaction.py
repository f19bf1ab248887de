"""``rgs eval behaviour``'s reaction time: onsets from the scenario, the first eye movement toward the person."""

from __future__ import annotations

from common.messages import EyePose, GazeShift, HeadPose, JointState
from common.robot import load_robot
from common.scenario import load_scenario
from services.behaviour_eval import REACTION_SCENARIOS, Onset, reaction_of, scenario_onsets

MS = 1_000_000


def shift_to(point, stamp_ns: int) -> GazeShift:  # noqa: ANN001
    zero_e, zero_h = EyePose(), HeadPose()
    return GazeShift(
        stamp_ns=stamp_ns,
        target_point=point,
        eye_start=zero_e,
        head_start=zero_h,
        d_eye=zero_e,
        d_head=zero_h,
        eye_final=zero_e,
        head_final=zero_h,
    )


def state(stamp_ns: int, mode: str) -> JointState:
    return JointState(stamp_ns=stamp_ns, eye=EyePose(), head=HeadPose(yaw=0.5), mode=mode)


def test_scenario_onsets_are_entries_into_view_and_speech_starts():
    newcomer = scenario_onsets(load_scenario(REACTION_SCENARIOS["newcomer"]), "newcomer")
    assert [o.person for o in newcomer] == ["bob", "carol"]
    for onset, start in zip(newcomer, (2.0, 7.0)):
        assert start <= onset.t_s < start + 1.0  # walking in, the face comes into view
        assert onset.face[-1] != onset.face[0]  # and goes on to their place
    speaker = scenario_onsets(load_scenario(REACTION_SCENARIOS["speaker"]), "speaker")
    assert [o.person for o in speaker] == ["bob", "alice", "bob", "alice"]


def test_reaction_is_onset_to_the_first_movement_toward_the_person():
    offset = load_robot("head").eye_offset_m
    bob = (1.4, -0.42, 0.12)
    onset = Onset("speaker", "bob", 2.0, (bob,) * 41)
    origin = 10**12
    t_on = origin + 2000 * MS
    shifts = [shift_to((1.3, 0.4, 0.1), t_on + 50 * MS), shift_to(bob, t_on + 180 * MS)]  # elsewhere first
    joints = [state(t_on - 10 * MS, "fixation"), state(t_on + 60 * MS, "shift"), state(t_on + 195 * MS, "shift")]
    r = reaction_of(onset, origin, shifts, joints, offset)
    assert r["ms"] == 195.0 and not r["already"]
    missed = reaction_of(onset, origin, shifts[:1], joints, offset)
    assert missed["ms"] is None and missed["missed"]
