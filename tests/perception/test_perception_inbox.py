"""Perception samples, it never queues: the inbox between the bus and the worker."""

from __future__ import annotations

import threading
import tracemalloc

from common.messages import AudioChunk, CameraInfo, ColorFrame, DepthFrame, SceneObservation
from services.perception.node import PerceptionService, SamplingInbox, SensorClock
from services.perception.settings import Settings
from services.perception.stamps import StampGuard

S = 1_000_000_000
T0 = 100 * S
FRAME_BYTES = 64 * 1024  # a compressed 640x480 frame


def color(i: int) -> ColorFrame:
    return ColorFrame(
        index=i, stamp_ns=T0 + i * S // 15, width=640, height=480, encoding="jpeg", data=bytes(FRAME_BYTES)
    )


def depth(i: int) -> DepthFrame:
    return DepthFrame(index=i, stamp_ns=T0 + i * S // 15, width=64, height=48, depth_scale=0.001, data=bytes(6144))


def audio(i: int) -> AudioChunk:
    return AudioChunk(index=i, stamp_ns=T0 + i * 40_000_000, data=bytes(1280))


def test_a_flood_of_frames_keeps_the_newest_and_never_grows():
    inbox = SamplingInbox()
    tracemalloc.start()
    try:
        for i in range(3000):  # 200 s of 15 fps colour and depth that the worker never takes
            inbox.put(color(i))
            inbox.put(depth(i))
            if i == 100:
                settled, _ = tracemalloc.get_traced_memory()
        grown, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert len(inbox) == 2
    assert grown - settled < 4 * FRAME_BYTES and peak - settled < 8 * FRAME_BYTES  # queued: 190 MB
    pending = inbox.take(timeout_s=0)
    assert [a[0].index for a in pending.color] == [2999] and [a[0].index for a in pending.depth] == [2999]
    counts = inbox.counts()
    assert counts["received"]["color"] == counts["received"]["depth"] == 3000
    assert counts["skipped"]["color"] == counts["skipped"]["depth"] == 2999
    assert len(inbox) == 0 and len(inbox.take(timeout_s=0)) == 0


def test_audio_is_kept_in_order_and_bounded():
    inbox = SamplingInbox(audio_keep=50)
    for i in range(30):
        inbox.put(audio(i))
        inbox.put(color(i))
    pending = inbox.take(timeout_s=0)
    assert [a.index for a, _ in pending.audio] == list(range(30))  # every chunk, in order
    assert [a[0].index for a in pending.color] == [29]
    assert [type(m) for m, _ in pending.items()] == [AudioChunk] * 30 + [ColorFrame]  # audio before the frame
    for i in range(30, 100):  # the worker stalls for 2.8 s of audio
        inbox.put(audio(i))
    pending = inbox.take(timeout_s=0)
    assert [a.index for a, _ in pending.audio] == list(range(50, 100))  # the newest 50, in order
    assert inbox.counts()["skipped"]["audio"] == 20 and inbox.counts()["received"]["audio"] == 100


def test_take_waits_for_input_and_hands_over_everything_pending():
    inbox = SamplingInbox()
    assert len(inbox.take(timeout_s=0.01)) == 0
    got: list = []
    taker = threading.Thread(target=lambda: got.append(inbox.take(timeout_s=30)))
    taker.start()
    info = CameraInfo(
        width=640, height=480, fx=500, fy=500, cx=320, cy=240, T_base_cam=tuple([(1.0, 0.0, 0.0, 0.0)] * 4)
    )
    inbox.put(info)
    taker.join(30)
    assert got and got[0].info[0] is info


def test_sensor_clock_follows_the_least_delayed_frame():
    clock = SensorClock(keep_s=1.0)
    assert clock.now_ns() is None
    clock.observe(stamp_ns=50 * S, arrived_ns=10 * S)  # 40 s ahead of the local clock
    clock.observe(stamp_ns=50 * S + S // 15, arrived_ns=10 * S + S // 15 + S // 5)  # delivered 0.2 s late
    assert clock.offset_ns == 40 * S
    clock.observe(stamp_ns=53 * S, arrived_ns=13 * S + S // 10)  # a second later the old offsets are gone
    assert clock.offset_ns == 40 * S - S // 10


def test_sensor_clock_follows_a_camera_that_runs_late_steadily_but_not_a_backlog():
    """Frames at 10 Hz whose delay grows by 0.5 s per second: once they have come steadily for a
    second, later than the clock by 0.5 s or more, the clock takes their offset. A backlog
    delivered in a burst after a pause is never steady."""
    clock = SensorClock(steady_s=1.0, follow_s=0.5, max_gap_s=1.0)
    for i in range(10):  # on time
        clock.saw(i * S // 10, i * S // 10)
        clock.observe(i * S // 10, i * S // 10)
    followed = []
    for i in range(10, 50):  # from 1 s on, each frame 0.05 s later than the one before
        stamp, arrived = i * S // 10, i * S // 10 + (i - 9) * S // 20
        clock.saw(stamp, arrived)
        steady = clock.steady_offset_ns()
        if steady is not None:
            followed.append(i)
            clock.follow(steady)
        clock.observe(stamp, arrived)
    assert followed and clock.offset_ns is not None and clock.offset_ns <= -S  # it went along
    assert -(40 * S // 20) <= clock.offset_ns  # never past the delay of the frames it saw

    stalled = SensorClock(steady_s=1.0, follow_s=0.5, max_gap_s=1.0)
    for i in range(20):
        stalled.saw(i * S // 10, i * S // 10)
        stalled.observe(i * S // 10, i * S // 10)
    for k in range(60):  # a 6 s pause, then 6 s of old frames within 0.1 s
        stalled.saw(2 * S + k * S // 10, 8 * S + k * S // 600)
        assert stalled.steady_offset_ns() is None
    assert stalled.offset_ns == 0


class GatedBuilder:
    """A CycleBuilder stand-in that records what the worker hands it; the first colour frame
    blocks until the test opens the gate (a worker busy with a slow model)."""

    def __init__(self) -> None:
        self.gate, self.busy = threading.Event(), threading.Event()
        self.colors: list[int] = []
        self.audio: list[int] = []
        self.depths: list[int] = []
        self.order: list[tuple[str, int]] = []
        self.now: list[int | None] = []
        self.done = threading.Event()

    def advance(self, stamp_ns: int) -> list[SceneObservation]:
        return []

    def add_color(self, frame: ColorFrame, now_ns: int | None = None) -> list[SceneObservation]:
        self.colors.append(frame.index)
        self.order.append(("color", frame.index))
        self.now.append(now_ns)
        if len(self.colors) == 1:
            self.busy.set()
            self.gate.wait(30)
            return []
        self.done.set()
        return [SceneObservation(cycle=0, window_start_ns=T0, window_end_ns=frame.stamp_ns)]

    def add_depth(self, frame: DepthFrame) -> list[SceneObservation]:
        self.depths.append(frame.index)
        self.order.append(("depth", frame.index))
        return []

    def add_audio(self, chunk: AudioChunk) -> None:
        self.audio.append(chunk.index)

    def set_camera(self, info: CameraInfo) -> None:
        pass

    def tick(self, sensor_now_ns: int) -> list[SceneObservation]:
        return []

    def deadline_ns(self) -> int | None:
        return None


def _gated_service(make_node, settings: Settings):
    builder = GatedBuilder()
    node = make_node("perception")
    service = PerceptionService(node, builder, settings)
    service.stamps = StampGuard(ahead_s=60.0)  # 20 s of stamps come in an instant here: what is tested is the inbox
    listener = make_node("listener")
    scenes: list[SceneObservation] = []
    got = threading.Event()
    listener.subscribe("scene", SceneObservation, lambda s, k: (scenes.append(s), got.set()))
    service.start()
    assert service.publisher.wait_for_subscribers(10)
    return builder, node, service, scenes, got


def test_a_busy_worker_takes_the_newest_frame_and_the_scene_counts_what_it_skipped(make_node):
    settings = Settings(info_timeout_s=0.05, info_retry_s=5.0)
    builder, node, service, scenes, got = _gated_service(make_node, settings)
    try:
        service._arrived(color(0), "color")  # as the Zenoh callback hands it over
        assert builder.busy.wait(30)
        for i in range(1, 301):  # 20 s of sensor input while the models are busy
            service._arrived(depth(i), "depth")
            service._arrived(color(i), "color")
            for a in range(2 * i, 2 * i + 2):
                service._arrived(audio(a), "audio")
        assert len(service.inbox) == 2 + 600  # two frames and the audio, not 600 frames
        builder.gate.set()
        assert builder.done.wait(30) and got.wait(30)
        assert service.wait_handled(1 + 300 * 4, 30)  # every input processed or skipped
    finally:
        node.stop()
        service.join()
    assert builder.colors == [0, 300] and builder.depths == [300]
    assert builder.audio == list(range(2, 602))
    timings = scenes[0].timings_ms
    assert timings["skipped_color"] == 299 and timings["skipped_depth"] == 299 and timings["dropped_audio"] == 0
    assert "window_to_scene" in timings


def test_with_every_frame_a_busy_worker_gets_every_frame_in_stamp_order(make_node):
    """A replay of the frames a recorded perception sampled: each one is to be analysed, so
    frames wait while the worker is busy, and none is prepared against the live clock."""
    settings = Settings(info_timeout_s=0.05, info_retry_s=5.0, every_frame=True)
    builder, node, service, scenes, got = _gated_service(make_node, settings)
    try:
        service._arrived(color(0), "color")
        assert builder.busy.wait(30)
        for i in range(1, 31):  # 2 s of frames while the models are busy
            service._arrived(color(i), "color")  # the colour frame may come before its depth frame
            service._arrived(depth(i), "depth")
        assert len(service.inbox) == 60
        builder.gate.set()
        assert builder.done.wait(30) and got.wait(30)
        assert service.wait_handled(1 + 30 * 2, 30)
    finally:
        node.stop()
        service.join()
    assert builder.colors == list(range(31)) and builder.depths == list(range(1, 31))
    assert builder.order[1:] == [(kind, i) for i in range(1, 31) for kind in ("depth", "color")]
    assert set(builder.now) == {None}  # no image side prepared early on the live clock
    assert sum(s.timings_ms["skipped_color"] for s in scenes) == 0
