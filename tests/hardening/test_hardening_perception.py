"""Stalls and clock skew against a real perception process (``rgs run perception``) on a real
``rgs router``: frames put on sensor/color from a separate client session, the scenes it
publishes read back. The bus's own stamp check is off in the process, so what is tested is
perception's own handling of stamps and stalls."""

from __future__ import annotations

import os
import signal
import time

import pytest

from common.messages import ColorFrame
from tests.perception.process import LIGHT, FrameFeeder, Perception, S


@pytest.fixture
def perception(router_process, tmp_path):
    p = Perception(router_process, tmp_path / "perception.log", LIGHT)
    yield p
    p.close()


@pytest.fixture(scope="module")
def shared(module_router_process, tmp_path_factory):
    """One perception process for the stamp and frame-size cases, one after the other: what one
    case sent must not disturb the next (each starts with the scenes queued before it dropped)."""
    p = Perception(module_router_process, tmp_path_factory.mktemp("shared") / "perception.log", LIGHT)
    yield p
    p.close()


def _fresh(p: Perception) -> Perception:
    """``p`` with the scenes of earlier cases dropped."""
    while not p.scenes.empty():
        p.scenes.get_nowait()
    return p


def _scenes_until(p: Perception, stamp_ns: int, timeout_s: float = 30.0) -> list:
    """Scenes read until one whose window ends at or after ``stamp_ns``."""
    out = []
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        scene = p.next_scene(timeout_s=max(0.1, deadline - time.monotonic()))
        out.append(scene)
        if scene.window_end_ns >= stamp_ns:
            return out
    raise AssertionError(f"no scene up to {stamp_ns}; got {[(s.cycle, s.window_start_ns) for s in out]}")


def test_cycles_are_normal_again_soon_after_a_stall(perception):
    """SIGSTOP for 6 s while the camera goes on: the backlog is skipped, windows are re-anchored,
    and the windows after the stall hold a cycle's worth of frames again."""
    feeder = FrameFeeder(perception).start()
    try:
        perception.next_scene(timeout_s=60)
        perception.next_scene()
        os.kill(perception.proc.pid, signal.SIGSTOP)
        time.sleep(6.0)
        os.kill(perception.proc.pid, signal.SIGCONT)
        resumed = time.time_ns()
        after = _scenes_until(perception, resumed + 8 * S)
    finally:
        feeder.stop()
    print([(s.cycle, round((s.window_start_ns - resumed) / S, 2), s.timings_ms.get("frames_received")) for s in after])
    late = [s for s in after if s.window_start_ns >= resumed + 2 * S]
    assert len(late) >= 3
    for s in late:
        assert s.window_end_ns - s.window_start_ns == int(1.5 * S)
        assert _frames(s) >= 5, s.timings_ms  # 15 frames sent per window
    # one scene per cycle of sensor time, not one per frame
    span = after[-1].window_end_ns - min(s.window_start_ns for s in late)
    assert len(late) <= span / (1.5 * S) + 1


@pytest.mark.parametrize("skew_s", [86400.0, -86400.0])
def test_one_frame_stamped_a_day_off_does_not_move_the_clock(shared, skew_s):
    perception, logged = _fresh(shared), len(shared.log())
    feeder = FrameFeeder(perception).start()
    try:
        perception.next_scene(timeout_s=60)
        # the camera pauses while the odd frame is in perception's one-frame slot, so that the
        # worker takes it (a frame arriving before the worker is free would replace it unseen)
        feeder.pause()
        perception.put("color", feeder.frame(time.time_ns() + int(skew_s * S)))
        sent = time.time_ns()
        deadline = time.monotonic() + 10
        while "stamped" not in perception.log()[logged:] and time.monotonic() < deadline:
            time.sleep(0.02)
        feeder.resume()
        after = _scenes_until(perception, sent + 6 * S)
    finally:
        feeder.stop()
    assert all(abs(s.window_start_ns - sent) < 60 * S for s in after), [s.window_start_ns - sent for s in after]
    late = [s for s in after if s.window_start_ns >= sent]
    assert len(late) >= 3 and all(_frames(s) >= 5 for s in late[1:]), [_frames(s) for s in late]
    assert "stamped" in perception.log()[logged:]


def _frames(scene) -> float:
    """Colour frames that came in a scene's window: taken by the worker, or replaced in its inbox."""
    return scene.timings_ms["frames_received"] + scene.timings_ms.get("skipped_color", 0.0)


def _log_has(p: Perception, text: str, timeout_s: float = 20.0) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if text in p.log():
            return True
        time.sleep(0.05)
    return False


def test_an_absurdly_large_frame_is_refused_before_it_is_decoded(shared):
    import cv2
    import numpy as np

    perception = _fresh(shared)
    big = np.zeros((8000, 8000, 3), np.uint8)
    big[::7] = 200
    data = cv2.imencode(".png", big)[1].tobytes()
    perception.put("color", FrameFeeder(perception).frame(time.time_ns()))
    perception.next_scene(timeout_s=60)  # the models are loaded
    for n, (w, h) in enumerate(((8000, 8000), (320, 240))):  # declared as it is, and declared as a normal frame
        perception.put(
            "color", ColorFrame(index=10**6 + n, stamp_ns=time.time_ns(), width=w, height=h, encoding="png", data=data)
        )
        assert _log_has(perception, f"skipped a colour frame: colour frame {10**6 + n}"), perception.log()[-3000:]
    feeder = FrameFeeder(perception).start()
    try:
        sent = time.time_ns()
        after = _scenes_until(perception, sent + 6 * S)
    finally:
        feeder.stop()
    late = [s for s in after if s.window_start_ns >= sent]
    assert len(late) >= 3 and all(_frames(s) >= 5 for s in late[1:]), [_frames(s) for s in late]
