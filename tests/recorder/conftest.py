"""Helpers of the recorder tests: traffic on a test router, and Foxglove messages decoded from a file."""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import pytest

from common.bus import open_node
from services.recorder.record import start_recording
from services.recorder.traffic import Traffic

# the view channels a full robot's traffic gives, and their schemas
VIEW_SCHEMAS = {
    "/head/color": "foxglove.CompressedImage",
    "/head/depth": "foxglove.RawImage",
    "/head/audio": "foxglove.RawAudio",
    "/head/camera_info": "foxglove.CameraCalibration",
    "/head/marked": "foxglove.CompressedImage",
    "/tf": "foxglove.FrameTransforms",
    "/head/scene_3d": "foxglove.SceneUpdate",
    "/head/scene": "rgs.view.Scene",
    "/head/decision": "rgs.view.Decision",
    "/head/shift": "rgs.view.Shift",
    "/head/joints": "rgs.view.Joints",
    "/head/latency": "rgs.view.Latency",
    "/head/depth_info": "rgs.view.DepthInfo",
}


def record_traffic(bus_config: Any, path: Path, cycles: int = 3, frames_per_cycle: int = 5, rate: float = 1.0):
    """Record ``cycles`` cycles of traffic into ``path``: (what was published, the recorder's summary)."""
    handle = start_recording(bus_config, path)
    try:
        with open_node(bus_config, "traffic") as node:
            traffic = Traffic(node, frames_per_cycle=frames_per_cycle)
            assert traffic.wait_for(10.0)
            end = time.monotonic() + 10  # the recorder has asked for the calibration (a real capture is up first)
            while node.key("info") not in handle.session.recorder.counts.recorded and time.monotonic() < end:
                time.sleep(0.05)
            published = traffic.publish(cycles, rate)
            # until the recorder has every sample and the calibration it asks for
            wanted = {**published.per_key, node.key("info"): 1}
            end = time.monotonic() + 10
            while time.monotonic() < end:
                got = handle.session.recorder.counts.recorded
                if all(got.get(k, 0) >= n for k, n in wanted.items()):
                    break
                time.sleep(0.05)
    finally:
        summary = handle.stop()
    return published, summary


def protobuf_class(schema: Any) -> Any:
    """The Python class of a protobuf schema record of an MCAP file (a FileDescriptorSet)."""
    from google.protobuf import descriptor_pb2, descriptor_pool, message_factory

    fds = descriptor_pb2.FileDescriptorSet.FromString(schema.data)
    pool = descriptor_pool.DescriptorPool()
    for fd in fds.file:
        pool.Add(fd)
    return message_factory.GetMessageClass(pool.FindMessageTypeByName(schema.name))


@pytest.fixture
def recorded(bus_config, tmp_path):
    path = tmp_path / "traffic.mcap"
    published, summary = record_traffic(bus_config, path)
    return path, published, summary


@pytest.fixture
def view_schemas() -> dict[str, str]:
    return VIEW_SCHEMAS


@pytest.fixture
def pb_class():
    return protobuf_class
