"""The live view: a Foxglove WebSocket client receives each channel while traffic runs; the video."""

from __future__ import annotations

import subprocess
import sys
import time

import cv2
import pytest

from common.bus import open_node
from services.recorder.record import start_recording
from services.recorder.traffic import Traffic
from services.recorder.video import write_demo_video
from services.recorder.wsclient import FoxgloveClient


def test_a_websocket_client_receives_every_channel(bus_config, view_schemas):
    handle = start_recording(bus_config, None, port=0)
    client = None
    try:
        with open_node(bus_config, "traffic") as node:
            traffic = Traffic(node, frames_per_cycle=5)
            assert traffic.wait_for(10.0)
            traffic.publish(1, rate=3.0)  # the channels exist once something was logged on them
            client = FoxgloveClient("127.0.0.1", handle.port).start()
            assert client.wait_for_channels(set(view_schemas) - {"/head/camera_info"}, 10.0), client.channels
            subscribed = client.subscribe_all()
            time.sleep(0.5)  # the server applies the subscription
            before = traffic.published.per_key["rgs/head/sensor/color"]
            published = traffic.publish(2, rate=3.0)
            end = time.monotonic() + 10
            want = published.per_key["rgs/head/sensor/color"] - before
            while time.monotonic() < end and not (
                set(subscribed) <= set(client.counts) and client.counts.get("/head/color") == want
            ):
                time.sleep(0.05)
    finally:
        if client is not None:
            client.close()
        handle.stop()
    view = {t for t in subscribed if not t.startswith("rgs/")}
    assert view >= set(view_schemas) - {"/head/camera_info"}
    missing = [t for t in subscribed if t not in client.counts]
    assert missing == []
    assert client.counts["rgs/head/sensor/color"] == published.per_key["rgs/head/sensor/color"] - before
    assert client.counts["/head/color"] == client.counts["rgs/head/sensor/color"]


def test_rgs_view_refuses_a_taken_port_in_one_line(router_process):
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        port = s.getsockname()[1]
        result = subprocess.run(
            [sys.executable, "-m", "services", "view", "--port", str(port), "--connect", router_process],
            capture_output=True,
            text=True,
            timeout=60,
        )
    assert result.returncode == 2
    assert result.stderr.strip().splitlines()[-1].startswith("rgs: error: cannot serve the Foxglove view")
    assert "Traceback" not in result.stderr


def test_the_demo_video_plays_back(recorded, tmp_path):
    path = recorded[0]
    info = write_demo_video(path, tmp_path / "demo.mp4", fps=10.0)
    cap = cv2.VideoCapture(str(tmp_path / "demo.mp4"))
    frames = 0
    while True:
        ok, frame = cap.read()
        if not ok:
            break
        frames += 1
        assert frame.shape == (info["height"], info["width"], 3)
    cap.release()
    assert frames == info["frames"] >= 5


@pytest.mark.parametrize(
    "argv, says",
    [
        (["replay", "{missing}"], "no such MCAP file"),
        (["replay", "{notmcap}"], "not a readable MCAP file"),
        (["replay", "{recorded}", "--topics", "colour"], "cannot replay topic 'colour'"),
        (["plot", "video", "{notmcap}"], "not a readable MCAP file"),
    ],
)
def test_bad_input_is_one_line(argv, says, recorded, tmp_path, zenoh_router):
    notmcap = tmp_path / "x.mcap"
    notmcap.write_bytes(b"not an mcap file at all")
    paths = {"missing": tmp_path / "none.mcap", "notmcap": notmcap, "recorded": recorded[0]}
    argv = [a.format(**paths) for a in argv]
    result = subprocess.run(
        [sys.executable, "-m", "services", *argv, "--connect", zenoh_router], capture_output=True, text=True, timeout=60
    )
    assert result.returncode == 2, result.stderr
    lines = [ln for ln in result.stderr.strip().splitlines() if ln.startswith("rgs: error:")]
    assert len(lines) == 1 and says in lines[0], result.stderr
    assert "Traceback" not in result.stderr
