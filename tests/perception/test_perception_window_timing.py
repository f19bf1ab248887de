"""When a window's scene is ready: its final frame analysed as it arrives, and with sensor time
given (the live service) the image side prepared before the window's end."""

from __future__ import annotations

import numpy as np
import pytest

from common.messages import SceneObservation
from services.perception.cycle import CycleBuilder
from services.perception.settings import Settings as PerceptionSettings

from .frames import color_frame, depth_frame
from .process import audio_chunks

S = 1_000_000_000
T0 = 5 * S
FPS = 15


class Cost:
    """A step cost fixed by the test (the builder measures real ones as it goes)."""

    def __init__(self, s: float):
        self.s = self.high = s
        self.measured = True

    def add(self, seconds: float) -> None:
        pass


def _builder(sample, sample_hz: float = 10) -> CycleBuilder:
    settings = PerceptionSettings(sample_hz=sample_hz)
    settings.speech.enabled = False
    return CycleBuilder(settings, camera=sample.camera)


def _stamp(i: int) -> int:
    return T0 + i * S // FPS


def test_the_last_frame_of_a_window_is_sampled_as_it_arrives(sample):
    builder = _builder(sample, sample_hz=6)
    scenes = []
    for i in range(24):  # 15 fps, people models at 6 Hz: frames 0, 3, 6, ... 21 are due
        builder.add_depth(depth_frame(sample.depth_raw, i, _stamp(i)))
        scenes += builder.add_color(color_frame(sample.rgb, i, _stamp(i)))
    builder.close()
    (scene,) = scenes
    last = max(i for i in range(24) if _stamp(i) < T0 + int(1.5 * S))
    assert last == 22 and scene.frame_index == last
    assert builder.closing is None and scene.timings_ms["final_age"] < 1e3 / FPS
    assert scene.timings_ms["prepared_early"] == 0.0  # offline: built when the window ends
    assert scene.timings_ms["frames_received"] == 23 and scene.timings_ms["frames_sampled"] < 23


def test_with_sensor_time_the_scene_is_prepared_before_the_window_ends(sample):
    builder = _builder(sample)
    end = T0 + int(1.5 * S)
    # as on a busy machine: 200 ms a frame, 300 ms for masks, objects, anchors and marks
    builder.sample_cost, builder.prepare_cost = Cost(0.2), Cost(0.3)
    scenes = []
    for i in range(23):  # the worker takes each frame 10 ms after its stamp
        builder.add_depth(depth_frame(sample.depth_raw, i, _stamp(i)))
        scenes += builder.add_color(color_frame(sample.rgb, i, _stamp(i)), now_ns=_stamp(i) + S // 100)
    assert scenes == []
    w = builder.window
    assert w.prepared is not None and w.prepared_early
    final = w.prepared.final.frame
    # frame 14 (933 ms) and the image side fit before the end; frame 15 (1000 ms) would not
    assert final.index == 14 and _stamp(15) + S // 100 + int(0.5 * S) > end
    assert w.samples[-1].frame is final and w.frames == 23  # later frames only counted
    scenes = builder.advance(_stamp(23))  # the first frame past the end closes the window
    builder.close()
    (scene,) = scenes
    assert scene.frame_index == final.index and scene.timings_ms["prepared_early"] == 1.0
    assert sum(c.category == "person" for c in scene.candidates) == 1 and scene.image
    assert scene.timings_ms["final_age"] == pytest.approx((end - _stamp(final.index)) / 1e6, abs=1e-3)


def test_a_busy_worker_leaves_the_image_side_room_before_the_window_ends(sample):
    """The worker is busy for each step's cost and then takes the newest frame (as the live
    inbox does): the window's last sample must not begin so late that the image side after it
    ends past the window's end (sampling on into the window's last third did, by 60 ms)."""
    builder = _builder(sample)
    sample_s, prepare_s = 0.21, 0.5
    builder.sample_cost, builder.prepare_cost = Cost(sample_s), Cost(prepare_s)
    end = T0 + int(1.5 * S)
    now, taken, ready = T0 + S // 100, -1, None
    while ready is None and taken < 30:
        taken = max(i for i in range(30) if _stamp(i) <= now)
        w = builder.window or builder.clock.open(_stamp(taken))
        samples = len(w.samples)
        builder.add_depth(depth_frame(sample.depth_raw, taken, _stamp(taken)))
        builder.add_color(color_frame(sample.rgb, taken, _stamp(taken)), now_ns=now)
        if w.prepared is not None:
            ready = now + int(prepare_s * S)
        now += int(sample_s * S) if len(w.samples) > samples else S // 100
    builder.close()
    assert ready is not None and ready <= end
    assert len(w.samples) >= 4  # it still samples the first half of the window


def test_a_frame_that_skips_a_window_keeps_the_clock_in_phase(sample):
    builder = _builder(sample)
    scenes = []
    for i in list(range(23)) + list(range(48, 70)):  # no frame reaches the models in 1.5-3.0 s
        builder.add_depth(depth_frame(sample.depth_raw, i, _stamp(i)))
        scenes += builder.add_color(color_frame(sample.rgb, i, _stamp(i)))
    builder.close()
    assert [s.cycle for s in scenes] == [0, 1]  # numbers continue: the empty window published nothing
    assert scenes[1].window_start_ns == T0 + 3 * S  # the grid of windows is kept, not restarted at 3.2 s


def test_a_window_without_frames_waits_a_cycle_for_late_ones(sample):
    builder = _builder(sample)
    scenes = []
    for i in range(23):
        scenes += builder.add_color(color_frame(sample.rgb, i, _stamp(i)))
    scenes += builder.tick(T0 + int(1.56 * S))  # window 0 closes on time
    assert builder.deadline_ns() == T0 + 3 * S + int(1.5 * S)  # window 1 has no frame yet
    assert builder.tick(T0 + int(3.2 * S)) == [] and builder.window is not None  # past its end and grace
    for i in range(25, 45):  # the sensor stalled; its frames of 1.67-2.93 s come late
        scenes += builder.add_color(color_frame(sample.rgb, i, _stamp(i)))
    scenes += builder.tick(T0 + int(3.3 * S))
    builder.close()
    assert [(s.cycle, s.window_start_ns) for s in scenes] == [(0, T0), (1, T0 + int(1.5 * S))]


def test_a_starved_machine_still_samples_the_window_until_its_last_third(sample):
    builder = _builder(sample)
    builder.sample_cost, builder.prepare_cost = Cost(1.0), Cost(0.8)  # nothing fits in a window
    for i in range(23):
        builder.add_depth(depth_frame(sample.depth_raw, i, _stamp(i)))
        builder.add_color(color_frame(sample.rgb, i, _stamp(i)), now_ns=_stamp(i) + S // 100)
    w = builder.window
    builder.close()
    assert w.prepared_early and w.prepared.final.frame.index == 14  # the last sample before 1.0 s
    assert [s.frame.index for s in w.samples] == list(range(0, 15, 2))


def test_given_only_the_frames_a_scene_names_a_fresh_builder_samples_the_same(sample):
    """A replay that sends perception only a recorded scene's ``sampled_frames`` (``rgs replay
    --frames sampled``) has it analyse the same frames, the final one included."""

    def run(indices) -> SceneObservation:
        builder = _builder(sample)
        scenes = []
        for i in indices:
            builder.add_depth(depth_frame(sample.depth_raw, i, _stamp(i)))
            scenes += builder.add_color(color_frame(sample.rgb, i, _stamp(i)))
        builder.close()
        return scenes[0]

    recorded = run(range(24))
    assert 1 < len(recorded.sampled_frames) < 23
    assert recorded.sampled_frames == sorted(recorded.sampled_frames)
    assert recorded.sampled_frames[-1] == recorded.frame_index == 22
    assert len(recorded.sampled_frames) == recorded.timings_ms["frames_sampled"]
    replayed = run([*recorded.sampled_frames, 23])  # frame 23, the next window's first, closes it
    assert replayed.sampled_frames == recorded.sampled_frames
    assert [c.box for c in replayed.candidates] == [c.box for c in recorded.candidates]


def test_a_frame_that_comes_after_its_window_closed_opens_no_window(sample):
    """A late camera: window 0 is closed on sensor time (``tick``) before its last frame comes;
    that frame is dropped, not counted into window 1, which gets no scene of its own."""
    builder = _builder(sample)
    scenes = []
    for i in range(20):  # frames of the first 1.33 s
        builder.add_depth(depth_frame(sample.depth_raw, i, _stamp(i)))
        scenes += builder.add_color(color_frame(sample.rgb, i, _stamp(i)))
    scenes += builder.tick(T0 + int(1.6 * S))  # past the end and its grace: window 0 closes
    assert [s.cycle for s in scenes] == [0]
    scenes += builder.add_color(color_frame(sample.rgb, 21, _stamp(21)))  # stamped inside window 0
    scenes += builder.tick(T0 + int(4.0 * S))  # window 1 ends with no frame of its own
    builder.close()
    assert [s.cycle for s in scenes] == [0] and builder.late_frames == 1


@pytest.mark.parametrize("audio", [False, True])
def test_a_window_with_its_last_frame_and_audio_in_closes_at_its_end(sample, audio: bool):
    """Nothing is left to wait for once the camera's next frame falls past the window's end and
    the audio is in up to it: the window closes at its end, not after the grace. Until the
    audio is in, it waits (the grace at most)."""
    builder = _builder(sample)
    end = T0 + int(1.5 * S)
    for i in range(23):  # frame 22 (1467 ms) is the last before the end: the next is at 1533 ms
        builder.add_depth(depth_frame(sample.depth_raw, i, _stamp(i)))
        assert builder.add_color(color_frame(sample.rgb, i, _stamp(i))) == []
    if audio:
        pcm = np.random.default_rng(0).normal(0, 30, 38 * 640)  # faint noise, 38 chunks of 40 ms
        chunks = audio_chunks(pcm, T0)
        for chunk in chunks[:37]:  # to 1480 ms
            builder.add_audio(chunk)
        assert builder.tick(end) == []  # the window's last 20 ms of audio are on their way
        builder.add_audio(chunks[37])
    assert builder.tick(end - 1) == []
    (scene,) = builder.tick(end)
    builder.close()
    assert scene.window_end_ns == end and scene.frame_index == 22


def test_a_window_whose_last_frame_may_still_come_waits_the_grace(sample):
    builder = _builder(sample)
    end = T0 + int(1.5 * S)
    grace = int(builder.settings.grace_s * S)
    for i in range(21):  # frame 20 (1333 ms): the camera's next (1400 ms) is still inside the window
        builder.add_depth(depth_frame(sample.depth_raw, i, _stamp(i)))
        builder.add_color(color_frame(sample.rgb, i, _stamp(i)))
    assert builder.tick(end) == [] and builder.tick(end + grace - 1) == []
    (scene,) = builder.tick(end + grace)
    builder.close()
    assert scene.frame_index == 20


def test_a_window_closed_at_its_end_waits_for_its_final_frames_depth(sample):
    """Depth travels apart from colour: a window closed at its end builds its scene when its
    final frame's depth comes (within the grace), with that depth."""
    builder = _builder(sample)
    end = T0 + int(1.5 * S)
    for i in range(23):
        if i < 22:
            builder.add_depth(depth_frame(sample.depth_raw, i, _stamp(i)))
        builder.add_color(color_frame(sample.rgb, i, _stamp(i)))
    assert builder.tick(end) == [] and builder.closing is not None  # ended, waiting for frame 22's depth
    (scene,) = builder.add_depth(depth_frame(sample.depth_raw, 22, _stamp(22)))
    builder.close()
    assert scene.frame_index == 22
    assert any(c.category == "person" and c.point_3d is not None for c in scene.candidates), scene.candidates
