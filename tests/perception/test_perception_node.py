"""The perception service end to end through a real Zenoh router, fed with real frames."""

from __future__ import annotations

import logging
import threading

import numpy as np
import pytest
import zenoh

from common.codec import encode, encoding_of
from common.messages import CameraInfo, ColorFrame, DepthFrame, SceneObservation
from services.perception.cycle import CycleBuilder
from services.perception.node import PerceptionService
from services.perception.settings import Settings

from .frames import color_frame, depth_frame

S = 1_000_000_000


class BlockingSender:
    """The test's capture side: puts that wait instead of dropping (sensor QoS drops under
    load, which would make an end-to-end test flaky; the payloads are the real wire bytes)."""

    def __init__(self, node, topic: str):
        self.session, self.key = node.session, node.key(topic)

    def put(self, message) -> None:
        self.session.put(
            self.key,
            encode(message),
            encoding=zenoh.Encoding(encoding_of(message)),
            congestion_control=zenoh.CongestionControl.BLOCK,
        )


def _camera_info(sample) -> CameraInfo:
    c = sample.camera
    return CameraInfo(
        width=c.width,
        height=c.height,
        fx=c.fx,
        fy=c.fy,
        cx=c.cx,
        cy=c.cy,
        depth_scale=sample.depth_scale,
        T_base_cam=tuple(tuple(float(v) for v in row) for row in c.T_base_cam),
        source="test capture",
    )


@pytest.fixture
def service(make_node):
    settings = Settings(sample_hz=10)  # every frame of the 10 fps stream is decoded
    settings.speech.enabled = False
    builder = CycleBuilder(settings)
    node = make_node("perception")
    svc = PerceptionService(node, builder, settings)
    svc.start()
    yield svc
    node.stop()
    svc.join()
    builder.close()


def test_scenes_end_to_end_with_corrupt_input(service, make_node, sample, caplog):
    caplog.set_level(logging.WARNING)
    capture = make_node("capture")
    info = _camera_info(sample)
    asked = threading.Event()

    def answer(query):
        asked.set()
        return info

    capture.queryable("info", answer)
    color_pub = capture.publisher("color", ColorFrame)
    depth_pub = capture.publisher("depth", DepthFrame)
    color, depth = BlockingSender(capture, "color"), BlockingSender(capture, "depth")
    listener = make_node("listener")
    scenes: list[SceneObservation] = []
    got_two = threading.Event()

    def on_scene(scene: SceneObservation, key: str) -> None:
        scenes.append(scene)
        if len(scenes) >= 2:
            got_two.set()

    listener.subscribe("scene", SceneObservation, on_scene)
    assert color_pub.wait_for_subscribers(10) and depth_pub.wait_for_subscribers(10)
    assert service.publisher.wait_for_subscribers(10)
    assert asked.wait(10)  # the node asked sensor/info
    assert service.wait_handled(1, 10)  # and got its answer

    raw_key = capture.key("color")
    t0 = 50 * S
    sent = service.handled  # the CameraInfo reply
    for i in range(36):  # 3.5 s of sensor time at 10 fps
        stamp = t0 + i * S // 10
        if i in (3, 17):
            capture.session.put(
                raw_key, b"\x00garbage that is not msgpack", congestion_control=zenoh.CongestionControl.BLOCK
            )
        if i in (5, 18):
            color.put(
                ColorFrame(index=i, stamp_ns=stamp, width=640, height=480, encoding="jpeg", data=b"\xff\xd8broken")
            )
            sent += 1
        else:
            if i == 7:
                depth.put(
                    DepthFrame(index=i, stamp_ns=stamp, width=64, height=48, depth_scale=0.001, data=b"\x00" * 10)
                )
            else:
                depth.put(depth_frame(sample.depth_raw, i, stamp))
            color.put(color_frame(sample.rgb, i, stamp))
            sent += 2
        assert service.wait_handled(sent, 10), f"frame {i} was not handled"  # paced like a camera
    assert got_two.wait(60), f"received {len(scenes)} scenes"

    first, second = scenes[:2]
    assert (first.cycle, second.cycle) == (0, 1)
    assert second.window_start_ns == first.window_end_ns
    for scene in (first, second):
        assert sum(c.category == "person" for c in scene.candidates) == 1
        assert sum(c.category == "object" for c in scene.candidates) == 3
        assert all(c.depth_valid for c in scene.candidates)
        assert scene.image and scene.description.startswith(f"Cycle {scene.cycle}:")
        assert scene.source == "perception"
    # bad input was logged and dropped (sensor streams may drop frames, so count over both cycles)
    assert first.timings_ms["frames_bad"] + second.timings_ms["frames_bad"] >= 1
    messages = " ".join(r.getMessage() for r in caplog.records)
    assert "not msgpack" in messages and "does not decode" in messages
    # the anchors were computed with the camera that sensor/info gave
    assert service.builder.camera.fx == pytest.approx(info.fx)
    assert encode(second)  # a real, encodable message came over the wire


def test_window_closes_on_time_when_frames_stop(service, make_node, sample):
    """Frames for 0.8 s only: the node closes the window by its own clock, converted to sensor time."""
    capture = make_node("capture")
    color = capture.publisher("color", ColorFrame)
    listener = make_node("listener")
    got = threading.Event()
    scenes = []
    listener.subscribe("scene", SceneObservation, lambda s, k: (scenes.append(s), got.set()))
    assert color.wait_for_subscribers(10) and service.publisher.wait_for_subscribers(10)
    import time

    now = time.time_ns()
    for i in range(8):
        color.put(color_frame(sample.rgb, i, now + i * S // 10))
    assert got.wait(30)
    scene = scenes[0]
    assert scene.cycle == 0 and scene.timings_ms["frames_received"] >= 1
    person = next(c for c in scene.candidates if c.category == "person")
    assert not person.depth_valid and person.point_3d is None  # no depth was sent
    assert np.isfinite(person.point_2d).all()
