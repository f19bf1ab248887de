"""Where a live reaction's time goes: the stages from the onset to the first eye movement, from
the stamps of the tracks, the gaze target, the shift and the joint states."""

from __future__ import annotations

from common.messages import EyePose, GazeShift, GazeTarget, HeadPose, JointState, PeopleTracks, TrackedPerson
from common.robot import load_robot
from services.behaviour_eval import STAGES, Onset, reaction_of, reaction_stages

MS = 1_000_000
ORIGIN = 10**12
BOB = (1.4, -0.42, 0.12)


def tracks(stamp_ms: float, arrival_ms: float, voice: bool, mouth: bool, face=BOB):  # noqa: ANN001, ANN201
    person = TrackedPerson(
        track_id="P2", box=(0, 0, 9, 9), face_2d=(4, 4), face_3d=face, voice=voice, mouth_moving=mouth
    )
    msg = PeopleTracks(stamp_ns=ORIGIN + round(stamp_ms * MS), frame_index=0, people=[person])
    return ORIGIN + round(arrival_ms * MS), msg


def run(kind: str):  # noqa: ANN201
    onset = Onset(kind, "bob", 2.0, (BOB,) * 41)
    t0 = 2000.0
    seen = [
        tracks(t0 - 60, t0 + 40, False, False),  # before the onset
        tracks(t0 + 7, t0 + 90, True, False, face=(1.3, 0.4, 0.1)),  # someone else
        tracks(t0 + 73, t0 + 160, True, False),  # voice, no mouth yet
        tracks(t0 + 140, t0 + 230, True, True),  # voice and mouth
    ]
    target = GazeTarget(
        stamp_ns=ORIGIN + round((t0 + 250) * MS), cycle=1, point_3d=BOB, source="reflex", latency_s=0.01
    )
    zero_e, zero_h = EyePose(), HeadPose()
    shift = GazeShift(
        stamp_ns=ORIGIN + round((t0 + 262) * MS),
        target_point=BOB,
        eye_start=zero_e,
        head_start=zero_h,
        d_eye=zero_e,
        d_head=zero_h,
        eye_final=zero_e,
        head_final=zero_h,
    )
    joints = [
        JointState(stamp_ns=ORIGIN + round((t0 - 5) * MS), eye=zero_e, head=HeadPose(yaw=0.5), mode="fixation"),
        JointState(stamp_ns=ORIGIN + round((t0 + 270) * MS), eye=zero_e, head=HeadPose(yaw=0.5), mode="shift"),
    ]
    r = reaction_of(onset, ORIGIN, [shift], joints, load_robot("head").eye_offset_m)
    return r, reaction_stages(onset, ORIGIN, r, seen, [target])


def test_speaker_stages_start_at_the_frame_with_voice_and_a_moving_mouth():
    r, stages = run("speaker")
    assert r["ms"] == 270.0
    assert stages["sample"] == 140.0 and stages["perception"] == 90.0
    assert stages["reasoner"] == 20.0 and stages["motion"] == 12.0 and stages["actuator"] == 8.0
    assert sum(stages[s] for s in STAGES) == r["ms"]
    assert stages["target_source"] == "reflex" and stages["reflex_pending_ms"] == 10.0


def test_newcomer_stages_start_at_the_first_frame_tracking_the_person():
    r, stages = run("newcomer")
    assert stages["sample"] == 73.0 and stages["perception"] == 87.0  # the first frame after the onset with Bob
    assert sum(stages[s] for s in STAGES) == r["ms"]


def test_no_reaction_no_stages():
    onset = Onset("speaker", "bob", 2.0, (BOB,) * 41)
    assert reaction_stages(onset, ORIGIN, {"ms": None}, [], []) is None
