"""The reflex layer: orienting targets on onsets between cycles, never against the cycle, and
pursuit targets while the person looked at moves."""

from __future__ import annotations

import logging

import pytest

from common.messages import GazeTarget, PeopleTracks, TrackedPerson
from services.reasoner.reflex import Reflex, ReflexSettings


class Clock:
    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        return self.t


@pytest.fixture
def clock() -> Clock:
    return Clock()


def make(clock: Clock, **kw) -> Reflex:
    return Reflex(ReflexSettings(**kw), clock=clock, wall_ns=lambda: int(clock.t * 1e9))


def person(tid: str, y: float = 0.0, **kw) -> TrackedPerson:
    values = {"box": (0, 0, 10, 10), "face_2d": (5, 5), "face_3d": (1.4, y, 0.1)} | kw
    return TrackedPerson(track_id=tid, **values)


def tracks(clock: Clock, *people: TrackedPerson, voice: int | None = None, cycle: int = 3) -> PeopleTracks:
    return PeopleTracks(
        stamp_ns=int((clock.t - 0.1) * 1e9), frame_index=1, cycle=cycle, voice_since_ns=voice, people=list(people)
    )


def decision(track: str | None, y: float = 0.0, regularity: str = "none", cycle: int = 2) -> GazeTarget:
    return GazeTarget(
        cycle=cycle,
        mark=1,
        track_id=track,
        category="person" if track else "object",
        point_3d=(1.4, y, 0.1),
        regularity=regularity,
        source="rules",
    )


def settle(reflex: Reflex, clock: Clock, *people: TrackedPerson) -> None:
    """The people already there, seen and reported; the cycle looks at the first."""
    reflex.on_tracks(tracks(clock, *people))
    reflex.on_decision(decision(people[0].track_id, people[0].face_3d[1]))
    clock.t += 2.0


def test_entry_fires_a_reflex_to_the_newcomer(clock):
    reflex = make(clock)
    settle(reflex, clock, person("P1", 0.3))
    out = reflex.on_tracks(tracks(clock, person("P1", 0.3), person("P2", -0.4, new=True)))
    assert [t.source for t in out] == ["reflex"]
    assert out[0].track_id == "P2" and out[0].point_3d == (1.4, -0.4, 0.1) and out[0].cycle == 3
    assert "entered" in out[0].reason
    clock.t += 0.1
    assert reflex.on_tracks(tracks(clock, person("P1", 0.3), person("P2", -0.4, new=True))) == []  # once


def test_voice_onset_with_a_moving_mouth_fires_on_the_speaker(clock):
    reflex = make(clock)
    settle(reflex, clock, person("P1", 0.3), person("P2", -0.4))
    voice = int(clock.t * 1e9)
    # the voice opens before the mouth is seen moving: the onset waits for it
    assert reflex.on_tracks(tracks(clock, person("P1", 0.3, voice=True), person("P2", -0.4), voice=voice)) == []
    clock.t += 0.1
    speaking = person("P2", -0.4, voice=True, mouth=0.3, mouth_moving=True)
    out = reflex.on_tracks(tracks(clock, person("P1", 0.3, voice=True), speaking, voice=voice))
    assert len(out) == 1 and out[0].track_id == "P2" and "speaking" in out[0].reason


def test_voice_of_the_person_looked_at_is_no_reflex(clock):
    reflex = make(clock)
    settle(reflex, clock, person("P1", 0.3), person("P2", -0.4))
    speaking = person("P1", 0.3, voice=True, mouth=0.3, mouth_moving=True)
    assert reflex.on_tracks(tracks(clock, speaking, person("P2", -0.4), voice=1)) == []
    assert reflex.stats["already_there"] == 1


def test_a_wave_fires(clock):
    reflex = make(clock)
    settle(reflex, clock, person("P1", 0.3), person("P2", -0.4, waving=False))
    out = reflex.on_tracks(tracks(clock, person("P1", 0.3), person("P2", -0.4, waving=True)))
    assert len(out) == 1 and "waving" in out[0].reason


def test_no_reflex_during_an_h1_shift(clock):
    reflex = make(clock)
    settle(reflex, clock, person("P1", 0.3))
    reflex.on_decision(decision(None, regularity="H1"))  # the cycle looks where someone points
    clock.t += 0.5
    assert reflex.on_tracks(tracks(clock, person("P1", 0.3), person("P2", -0.4, new=True))) == []
    assert reflex.stats["held_h1"] == 1


def test_no_reflex_right_after_a_cycle_decision_then_it_fires(clock):
    reflex = make(clock, inhibit_after_cycle_s=0.3)
    settle(reflex, clock, person("P1", 0.3))
    reflex.on_decision(decision("P1", 0.3))
    clock.t += 0.05
    assert reflex.on_tracks(tracks(clock, person("P1", 0.3), person("P2", -0.4, new=True))) == []
    assert reflex.stats["held_cycle"] == 1
    clock.t += 0.3  # the inhibition is over and the onset still pending
    out = reflex.on_tracks(tracks(clock, person("P1", 0.3), person("P2", -0.4, new=True)))
    assert len(out) == 1 and out[0].track_id == "P2"


def test_a_cycle_decision_cancels_a_pending_onset_of_its_person(clock):
    reflex = make(clock, inhibit_after_cycle_s=0.3)
    settle(reflex, clock, person("P1", 0.3))
    reflex.on_decision(decision("P1", 0.3))
    clock.t += 0.05
    reflex.on_tracks(tracks(clock, person("P1", 0.3), person("P2", -0.4, new=True)))  # held back
    reflex.on_decision(decision("P2", -0.4))  # the cycle chose the newcomer itself
    clock.t += 0.5
    assert reflex.on_tracks(tracks(clock, person("P1", 0.3), person("P2", -0.4, new=True))) == []


def test_a_cycle_decision_overrides_a_reflex(clock):
    reflex = make(clock)
    settle(reflex, clock, person("P1", 0.3))
    out = reflex.on_tracks(tracks(clock, person("P1", 0.3), person("P2", -0.4, new=True)))
    assert out and reflex.followed.track_id == "P2"
    reflex.on_decision(decision(None))  # the cycle looks at an object instead
    assert reflex.followed is None
    reflex.on_decision(decision("P1", 0.3))
    assert reflex.followed.track_id == "P1"


def test_disabled_and_unlisted_onsets_fire_nothing(clock):
    off = make(clock, enabled=False)
    settle(off, clock, person("P1", 0.3))
    assert off.on_tracks(tracks(clock, person("P1", 0.3), person("P2", -0.4, new=True))) == []
    only_voice = make(clock, onsets=["speaking"])
    settle(only_voice, clock, person("P1", 0.3))
    assert only_voice.on_tracks(tracks(clock, person("P1", 0.3), person("P2", -0.4, new=True))) == []


def test_min_interval_between_reflexes(clock):
    reflex = make(clock, min_interval_s=1.0, pending_s=0.5)
    settle(reflex, clock, person("P1", 0.3))
    assert reflex.on_tracks(tracks(clock, person("P1", 0.3), person("P2", -0.4, new=True)))
    clock.t += 0.2
    assert reflex.on_tracks(tracks(clock, person("P1", 0.3), person("P2", -0.4), person("P3", 0.0, new=True))) == []
    assert reflex.stats["held_interval"] == 1


def test_pursuit_follows_a_moving_person(clock):
    reflex = make(clock, enabled=False)
    reflex.on_decision(decision("P1", 0.0))
    out: list[GazeTarget] = []
    for k in range(8):  # 0.5 m/s sideways at 10 Hz
        clock.t += 0.1
        out += reflex.on_tracks(tracks(clock, person("P1", 0.05 * k)))
    assert out and all(t.source == "pursuit" and t.track_id == "P1" for t in out)
    vy = out[-1].velocity_3d[1]
    assert vy == pytest.approx(0.5, rel=0.05)
    # the point is predicted to now: the tracks are 0.1 s old, the person 0.05 m further on
    assert out[-1].point_3d[1] == pytest.approx(0.35 + 0.05, abs=0.01)


def test_no_pursuit_of_a_still_person_or_when_off(clock):
    reflex = make(clock)
    reflex.on_decision(decision("P1", 0.0))
    off = make(clock, pursuit=False)
    off.on_decision(decision("P1", 0.0))
    for k in range(8):
        clock.t += 0.1
        assert reflex.on_tracks(tracks(clock, person("P1", 0.0))) == []
        assert off.on_tracks(tracks(clock, person("P1", 0.05 * k))) == []


def test_stale_tracks_and_out_of_reach_points_are_logged_and_dropped(clock, caplog):
    reflex = make(clock)
    settle(reflex, clock, person("P1", 0.3))
    old = tracks(clock, person("P2", -0.4, new=True))
    old.stamp_ns -= int(5e9)
    with caplog.at_level(logging.WARNING, logger="services.reasoner.reflex"):
        assert reflex.on_tracks(old) == []
        far = person("P3", 0.0, new=True, face_3d=(900.0, 0.0, 0.0))
        assert reflex.on_tracks(tracks(clock, person("P1", 0.3), far)) == []
    assert reflex.stats["dropped_tracks"] == 1 and reflex.stats["dropped_people"] == 1
    assert "dropped" in caplog.text and "ignored" in caplog.text


def test_bad_track_messages_fail_validation():
    from pydantic import ValidationError

    with pytest.raises(ValidationError):
        TrackedPerson(track_id="P1", box=(0, 0, 1, 1), face_2d=(0, 0), face_3d=(float("nan"), 0, 0))
    with pytest.raises(ValidationError):
        GazeTarget(cycle=1, point_3d=(1, 0, 0), velocity_3d=(1e6, 0, 0), source="pursuit")


def test_an_unsure_first_sight_waits_for_the_track_to_be_confirmed(clock):
    reflex = make(clock, entry_min_score=0.75)
    settle(reflex, clock, person("P1", 0.3))
    unsure = person("P2", -0.4, new=True, confirmed=False, score=0.5)
    assert reflex.on_tracks(tracks(clock, person("P1", 0.3), unsure)) == []
    clock.t += 0.1
    out = reflex.on_tracks(tracks(clock, person("P1", 0.3), person("P2", -0.4, new=True, score=0.5)))
    assert len(out) == 1 and out[0].track_id == "P2"
    sure = person("P3", 0.0, new=True, confirmed=False, score=0.9)  # seen surely: at first sight
    clock.t += 1.5
    assert [t.track_id for t in reflex.on_tracks(tracks(clock, person("P1", 0.3), sure))] == ["P3"]
