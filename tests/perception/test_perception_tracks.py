"""perception/tracks: one PeopleTracks per sampled frame, from the builder's latest sample."""

from __future__ import annotations

from collections import deque
from types import SimpleNamespace

import numpy as np

from common.codec import decode, encode
from common.messages import PeopleTracks
from services.perception.camera import fit_camera, robot_camera
from services.perception.models.base import FaceDetection
from services.perception.models.pipeline import FrameAnalysis, PersonObs
from services.perception.tracker import Tracker
from services.perception.tracks import TrackPublisher
from services.perception.window import Sampled, Window

from .frames import color_frame, depth_frame

W, H = 640, 480


def builder_with(face_box, depth_m: float | None, stamp_ns: int = 10**9, reported: bool = False):  # noqa: ANN001
    tracker = Tracker("P", min_hits=2)
    tracker.update([face_box], stamp_ns - 10**8)
    (tid,) = tracker.update([face_box], stamp_ns)
    tracker.tracks[tid].reported = reported
    rgb = np.zeros((H, W, 3), np.uint8)
    frame = color_frame(rgb, 7, stamp_ns)
    analysis = FrameAnalysis(stamp_ns, 7, W, H, people=[PersonObs(tid, FaceDetection(face_box, 0.9))])
    window = Window(cycle=4, start_ns=0, end_ns=2 * 10**9, samples=[Sampled(frame, rgb, analysis)])
    depth = deque(maxlen=8)
    if depth_m is not None:
        depth.append(depth_frame(np.full((H, W), int(depth_m * 1000), np.uint16), 7, stamp_ns))
    voice = SimpleNamespace(open_start_ns=stamp_ns - 2 * 10**8)
    mouths = {tid: deque([(stamp_ns - 3 * 10**8, 0.05), (stamp_ns, 0.3)])}
    return SimpleNamespace(
        window=window,
        pipeline=SimpleNamespace(people_tracker=tracker, pose=None),
        depth=depth,
        camera_for=lambda w, h: fit_camera(robot_camera(), w, h),
        mouths=mouths,
        speech=SimpleNamespace(_voice=voice),
    ), tid


def test_one_message_per_new_sample_with_the_face_point_from_depth():
    builder, tid = builder_with((300.0, 200.0, 340.0, 250.0), depth_m=1.5)
    publisher = TrackPublisher(builder)
    msg = publisher.message()
    assert isinstance(msg, PeopleTracks) and msg.frame_index == 7 and msg.cycle == 4 and msg.stamp_ns == 10**9
    (p,) = msg.people
    assert p.track_id == tid and p.new and p.confirmed and p.face_3d is not None
    assert abs(np.linalg.norm(p.face_3d) - 1.5) < 0.3  # about the depth away from the head
    assert p.mouth_moving and p.voice and msg.voice_since_ns == 10**9 - 2 * 10**8
    assert p.waving is None  # no pose model: not known
    assert publisher.message() is None  # the same sample is published once
    assert decode(encode(msg), PeopleTracks) == msg


def test_no_depth_gives_no_point_and_a_reported_track_is_not_new():
    builder, _ = builder_with((300.0, 200.0, 340.0, 250.0), depth_m=None, reported=True)
    (p,) = TrackPublisher(builder).message().people
    assert p.face_3d is None and not p.new


def test_nothing_without_a_sample():
    builder, _ = builder_with((300.0, 200.0, 340.0, 250.0), depth_m=1.5)
    builder.window.samples.clear()
    assert TrackPublisher(builder).message() is None
    builder.window = None
    assert TrackPublisher(builder).message() is None


def test_the_service_publishes_tracks_of_each_sampled_frame(make_node, sample):
    import threading

    from common.messages import ColorFrame, DepthFrame
    from services.perception.cycle import CycleBuilder
    from services.perception.node import PerceptionService
    from services.perception.settings import Settings

    settings = Settings(sample_hz=10)
    settings.speech.enabled = False
    builder = CycleBuilder(settings)
    builder.pipeline.warm_up()  # as the service's main does: a cold first sample would outlast the window
    node = make_node("perception")
    service = PerceptionService(node, builder, settings)
    service.start()
    try:
        capture, listener = make_node("capture"), make_node("listener")
        got: list[PeopleTracks] = []
        three = threading.Event()

        def on_tracks(msg: PeopleTracks, key: str) -> None:
            got.append(msg)
            if len(got) >= 3:
                three.set()

        listener.subscribe("tracks", PeopleTracks, on_tracks)
        color, depth = capture.publisher("color", ColorFrame), capture.publisher("depth", DepthFrame)
        assert color.wait_for_subscribers(10) and service.track_publisher.wait_for_subscribers(10)
        sent = 0
        for i in range(5):
            stamp = 50 * 10**9 + i * 10**8
            depth.put(depth_frame(sample.depth_raw, i, stamp))  # the depth first: the face point needs it
            assert service.wait_handled(sent + 1, 10)
            color.put(color_frame(sample.rgb, i, stamp))
            sent += 2
            assert service.wait_handled(sent, 10)
        assert three.wait(30), f"{len(got)} tracks messages"
        last = got[-1]
        assert len(last.people) == 1 and last.people[0].face_3d is not None
        assert [m.frame_index for m in got] == sorted({m.frame_index for m in got})  # one per sampled frame
    finally:
        node.stop()
        service.join()
        builder.close()
