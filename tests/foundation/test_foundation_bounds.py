"""Schema bounds: hostile but valid messages (absurd sizes and magnitudes) fail validation with
an error naming the field, so a subscriber drops them with one line; real messages pass."""

from __future__ import annotations

import threading

import msgpack
import pytest

from common.codec import decode, encode
from common.errors import DecodeError
from common.messages import (
    MAX_COORD_M,
    MAX_SHIFT_S,
    MAX_SIDE,
    AudioChunk,
    Candidate,
    ColorFrame,
    DepthFrame,
    EmergencyStop,
    EyePose,
    GazeShift,
    GazeTarget,
    HeadPose,
    HistoryEntry,
    InteractionHistory,
    SceneObservation,
    to_plain,
)
from common.scenario import load_suite
from simulation import SUITE_DIR
from simulation.observations import NoiseConfig, simulate

FAR = 10 * MAX_COORD_M


def _shift(**fields) -> dict:
    zero_e, zero_h = EyePose(), HeadPose()
    data = to_plain(
        GazeShift(
            target_point=(1.0, 0.0, 0.0),
            eye_start=zero_e,
            head_start=zero_h,
            d_eye=zero_e,
            d_head=zero_h,
            eye_final=zero_e,
            head_final=zero_h,
        )
    )
    return {**data, **fields}


def _person(**fields) -> dict:
    cand = Candidate(mark=1, category="person", track_id="t1", box=(0, 0, 10, 10), point_2d=(5, 5))
    return {**cand.model_dump(), **fields}


def _scene(**fields) -> dict:
    return {**to_plain(SceneObservation(cycle=1)), **fields}


HOSTILE = {
    "shift duration": (_shift(duration_s=MAX_SHIFT_S * 100), "duration_s"),
    "shift point": (_shift(target_point=(FAR, 0.0, 0.0)), "target_point"),
    "target point": (to_plain(GazeTarget(cycle=1)) | {"point_3d": (0.0, -FAR, 0.0)}, "point_3d"),
    "target reason": (to_plain(GazeTarget(cycle=1)) | {"reason": "x" * 100_000}, "reason"),
    "candidate point": (_scene(candidates=[_person(point_3d=(0.0, 0.0, FAR))]), "candidates.0.point_3d"),
    "candidate label": (_scene(candidates=[_person(label="x" * 5000)]), "candidates.0.label"),
    "candidates": (_scene(candidates=[_person(mark=i + 1) for i in range(300)]), "candidates"),
    "events": (_scene(events=[{"type": "waving", "actor": "t1"}] * 2000), "events"),
    "event text": (_scene(events=[{"type": "speaking", "actor": "t1", "text": "x" * 10_000}]), "events.0.text"),
    "description": (_scene(description="x" * 100_000), "description"),
    "transcript": (_scene(transcript="x" * 100_000), "transcript"),
    "scene image": (_scene(image=bytes(100_000), image_width=32, image_height=24), "image"),
    "image side": (_scene(image_width=MAX_SIDE * 2), "image_width"),
    "history": (
        to_plain(InteractionHistory()) | {"entries": [HistoryEntry(cycle=i).model_dump() for i in range(2000)]},
        "entries",
    ),
    "colour side": (
        to_plain(ColorFrame(index=0, width=2, height=2, encoding="jpeg", data=b"")) | {"width": 100_000},
        "width",
    ),
    "raw colour size": (
        to_plain(ColorFrame(index=0, width=4, height=4, encoding="rgb8", data=bytes(48))) | {"data": bytes(49)},
        "data",
    ),
    "depth size": (
        to_plain(DepthFrame(index=0, width=4, height=4, depth_scale=0.001, data=bytes(32))) | {"data": bytes(1000)},
        "data",
    ),
    "audio size": (to_plain(AudioChunk(index=0, data=b"")) | {"data": bytes(16000 * 2 * 60)}, "data"),
}


@pytest.mark.parametrize("case", sorted(HOSTILE))
def test_an_out_of_bounds_message_is_rejected_naming_the_field(case):
    data, field = HOSTILE[case]
    with pytest.raises(DecodeError) as err:
        decode(msgpack.packb(data, use_bin_type=True), key="rgs/head/x")
    assert f"field '{field}" in str(err.value), str(err.value)
    assert "rgs/head/x" in str(err.value)


def test_an_emergency_stop_with_a_huge_text_is_kept_with_its_text_cut():
    data = to_plain(EmergencyStop()) | {"reason": "x" * 1_000_000, "origin": "o" * 10_000}
    stop = decode(msgpack.packb(data, use_bin_type=True), EmergencyStop, key="rgs/head/actuator/estop")
    assert stop.engage and len(stop.reason) == 256 and len(stop.origin) == 128


def test_a_subscriber_drops_a_hostile_message_with_one_line_and_keeps_going(make_node, caplog):
    receiver, sender = make_node("receiver"), make_node("sender")
    got: list[GazeTarget] = []
    done = threading.Event()
    receiver.subscribe("target", GazeTarget, lambda m, k: (got.append(m), done.set()))
    pub = sender.publisher("target", GazeTarget)
    assert pub.wait_for_subscribers(5)
    import zenoh

    qos = {"priority": zenoh.Priority.INTERACTIVE_HIGH, "congestion_control": zenoh.CongestionControl.BLOCK}
    hostile = msgpack.packb(HOSTILE["target reason"][0], use_bin_type=True)
    sender.session.put(sender.key("target"), hostile, **qos)
    pub.put(GazeTarget(cycle=2, reason="the speaker"))
    assert done.wait(10)
    assert [m.reason for m in got] == ["the speaker"]
    lines = [r.getMessage() for r in caplog.records if "dropped a bad message" in r.getMessage()]
    assert len(lines) == 1 and "field 'reason'" in lines[0]
    assert receiver.health.beat(1.0).topics["target"].bad == 1


def test_every_simulated_scene_of_the_suite_is_within_bounds():
    count = 0
    for name in ("H1", "H2", "H3", "H4"):
        for scenario in load_suite(SUITE_DIR / name)[:3]:
            for sim in simulate(scenario, NoiseConfig.preset("default"), seed=1):
                assert decode(encode(sim.scene), SceneObservation) == sim.scene
                count += 1
    assert count > 0
