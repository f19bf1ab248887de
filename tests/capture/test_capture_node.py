"""The capture node through a real Zenoh router: all three streams and sensor/info."""

from __future__ import annotations

import threading

import numpy as np
import pytest
import yaml

from common.bus import wait_for_service
from common.config import BusConfig
from common.frames import decode_color, decode_depth
from common.keys import Keys
from common.messages import AudioChunk, CameraInfo, ColorFrame, DepthFrame
from common.robot import load_robot
from services.capture import run_capture
from services.capture.settings import Settings as CaptureSettings
from tests.capture.conftest import SCENE


class Collector:
    def __init__(self, need: dict[str, int]) -> None:
        self.need, self.got = need, {k: [] for k in need}
        self.lock, self.done = threading.Lock(), threading.Event()

    def handler(self, topic: str):
        def on(msg, key) -> None:
            with self.lock:
                self.got[topic].append(msg)
                if all(len(self.got[k]) >= n for k, n in self.need.items()):
                    self.done.set()

        return on


@pytest.fixture
def scenario_file(tmp_path):
    path = tmp_path / "scene.yaml"
    path.write_text(yaml.safe_dump(SCENE))
    return str(path)


def _start(bus: BusConfig, settings: CaptureSettings):
    stop = threading.Event()
    result: dict = {}
    thread = threading.Thread(target=lambda: result.update(run_capture(bus, settings, stop)), daemon=True)
    thread.start()
    return stop, thread, result


@pytest.mark.parametrize("shared_memory", [False, True])
def test_capture_publishes_three_streams_and_answers_info(bus_config, make_node, scenario_file, shared_memory) -> None:
    probe_bus = bus_config.model_copy(update={"shared_memory": shared_memory})
    from common.bus import open_node

    with open_node(probe_bus, "probe") as probe:
        col = Collector({"color": 5, "depth": 5, "audio": 10})
        probe.subscribe("color", ColorFrame, col.handler("color"))
        probe.subscribe("depth", DepthFrame, col.handler("depth"))
        probe.subscribe("audio", AudioChunk, col.handler("audio"))
        settings = CaptureSettings(source="scenario", scenario=scenario_file, realtime=True, wait_subscribers_s=5.0)
        stop, thread, _ = _start(probe_bus, settings)
        try:
            assert wait_for_service(probe.session, Keys("head"), "capture", 10.0)
            assert probe.wait_for_queryable("info", 10.0)
            info = probe.get("info", CameraInfo, timeout_s=2.0)
            assert col.done.wait(20.0), {k: len(v) for k, v in col.got.items()}
        finally:
            stop.set()
            thread.join(10.0)
    assert not thread.is_alive()
    cam = load_robot("head").camera
    assert info is not None and (info.width, info.height, info.fx, info.has_depth) == (640, 480, cam.fx, True)
    assert np.allclose(np.asarray(info.T_base_cam), cam.T_base_cam())
    color, depth = col.got["color"][0], col.got["depth"][0]
    assert color.encoding == "jpeg" and decode_color(color).shape == (480, 640, 3)
    assert depth.index == color.index and depth.stamp_ns == color.stamp_ns
    d = decode_depth(depth)
    assert d.shape == (480, 640) and 0.3 < float(np.median(d[d > 0])) * depth.depth_scale < 3.5
    for chunk in col.got["audio"]:
        assert chunk.sample_rate == 16000 and len(chunk.data) == 2 * 640  # 40 ms
    stamps = [c.stamp_ns for c in col.got["audio"]]
    assert stamps == sorted(stamps) and (stamps[1] - stamps[0]) == 40_000_000


def test_capture_with_opencv_file_says_depth_is_missing(bus_config, make_node, tmp_path) -> None:
    import cv2

    path = str(tmp_path / "clip.avi")
    out = cv2.VideoWriter(path, cv2.VideoWriter_fourcc(*"MJPG"), 10.0, (320, 240))
    for i in range(30):
        out.write(np.full((240, 320, 3), 8 * i, np.uint8))
    out.release()
    probe = make_node("probe")
    col = Collector({"color": 3})
    probe.subscribe("color", ColorFrame, col.handler("color"))
    depth_seen = []
    probe.subscribe("depth", DepthFrame, lambda m, k: depth_seen.append(m))
    settings = CaptureSettings(source="opencv", device=path, audio="none", realtime=True, wait_subscribers_s=5.0)
    stop, thread, _ = _start(bus_config, settings)
    try:
        assert probe.wait_for_queryable("info", 10.0)
        info = probe.get("info", CameraInfo, timeout_s=2.0)
        assert col.done.wait(10.0)
    finally:
        stop.set()
        thread.join(10.0)
    assert info is not None and info.has_depth is False and info.width == 320
    assert depth_seen == []
