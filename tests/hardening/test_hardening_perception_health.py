"""Perception's health and a late camera, against a real perception process on a real ``rgs
router``: frames it refuses make it stalled in ``service_health`` (what ``rgs status`` shows)
and good frames make it alive again; a camera whose frames come later and later, steadily, is
followed without a dropped cycle."""

from __future__ import annotations

import time

import pytest

from common.bus import service_health
from tests.perception.process import LIGHT, FrameFeeder, Perception, S

DAY = 86400 * S


def _health(p: Perception):
    return service_health(p.node.session, p.node.keys, timeout_s=0.3, missing_s=1.0).get("perception")


def _wait_state(p: Perception, state: str, within_s: float) -> list[str]:
    """Poll until perception is ``state``; its reasons then (AssertionError with the last seen after ``within_s``)."""
    deadline, seen = time.monotonic() + within_s, None
    while time.monotonic() < deadline:
        seen = _health(p)
        if seen is not None and seen.state == state:
            return seen.reasons
        time.sleep(0.1)
    raise AssertionError(f"perception not {state} in {within_s} s: {seen}\n{p.log()[-2000:]}")


@pytest.fixture
def fast(router_process, tmp_path):
    """Perception with 0.3 s cycles (a scene is owed within 1.6 s) and a heartbeat every 0.2 s."""
    p = Perception(
        router_process, tmp_path / "perception.log", [*LIGHT, "--cycle-s", "0.3"], env={"RGS_HEARTBEAT_S": "0.2"}
    )
    yield p
    p.close()


def test_perception_refusing_every_frame_is_stalled_and_alive_again_on_good_frames(fast):
    feeder = FrameFeeder(fast).start()
    try:
        fast.next_scene(timeout_s=60)
        _wait_state(fast, "alive", 10.0)
        feeder.stamp = lambda t: t - DAY  # refused: a day behind perception's clock
        reasons = _wait_state(fast, "stalled", 2.9)  # before the clock would restart on them (3 s)
        feeder.stamp = None
        _wait_state(fast, "alive", 10.0)
    finally:
        feeder.stop()
    assert any("no scene" in r and "color" in r for r in reasons), reasons
    beat = _health(fast).beat
    assert beat is not None and beat.notes.get("rejected_color_behind", 0) >= 5, beat


@pytest.fixture
def perception(router_process, tmp_path):
    p = Perception(router_process, tmp_path / "perception.log", LIGHT)
    yield p
    p.close()


def test_a_camera_running_later_and_later_steadily_loses_no_cycle(perception):
    """The camera's frames come 0.5 s later each second until they are 4 s behind their stamps
    (a rendered camera short of CPU): sensor time follows them, every cycle has its scene
    with its frames, and the clock never has to restart."""
    feeder = FrameFeeder(perception).start()
    try:
        perception.next_scene(timeout_s=60)
        start = time.time_ns()
        feeder.stamp = lambda t: t - min(4 * S, (t - start) // 2)
        end = start + 11 * S
        scenes = []
        while time.time_ns() < end:
            scenes.append(perception.next_scene(timeout_s=10))
    finally:
        feeder.stop()
    log = perception.log()
    assert "clock restarted" not in log, log[-3000:]
    assert "sensor time follows" in log
    late = [s for s in scenes if s.window_start_ns >= start - S]
    assert len(late) >= 5, [(s.cycle, s.window_start_ns - start) for s in scenes]
    for a, b in zip(late, late[1:], strict=False):
        assert b.cycle == a.cycle + 1 and b.window_start_ns == a.window_end_ns, [
            (s.cycle, s.window_start_ns) for s in late
        ]
    frames = [s.timings_ms["frames_received"] + s.timings_ms.get("skipped_color", 0.0) for s in late]
    assert all(f >= 5 for f in frames), frames  # 10 frames a second sent
    assert sum(s.timings_ms.get("rejected_color_behind", 0.0) for s in late) == 0
