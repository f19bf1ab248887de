"""A recording read back with the ``mcap`` reader: channels, schemas Foxglove knows, counts, images."""

from __future__ import annotations

import json
import subprocess
import sys
import threading
import time

import cv2
import numpy as np
from mcap.reader import make_reader

from common.bus import open_node
from common.codec import decode
from common.messages import ColorFrame
from services.recorder import mcap_file
from services.recorder.replay import Replayer, parse_topics, restamp
from services.recorder.traffic import Traffic

CYCLES = 3
FOXGLOVE_JSON = ("rgs.view.",)


def test_every_sample_is_recorded_with_a_schema_foxglove_knows(recorded, view_schemas):
    path, published, summary = recorded
    channels = {c["topic"]: c for c in mcap_file.channels(path)}
    # raw channels: one per key, the RGS encoding and the message's JSON Schema, every sample
    for key, n in published.per_key.items():
        raw = channels[key]
        assert raw["message_encoding"].startswith("application/msgpack;rgs.")
        assert raw["schema_encoding"] == "jsonschema" and raw["schema"].startswith("rgs.")
        assert raw["messages"] == n, key
    assert summary["dropped"] == 0
    # view channels: a Foxglove schema (protobuf) or JSON with a JSON Schema, at least one per cycle
    for topic, schema in view_schemas.items():
        ch = channels[topic]
        assert ch["schema"] == schema
        if schema.startswith("foxglove."):
            assert (ch["message_encoding"], ch["schema_encoding"]) == ("protobuf", "protobuf")
        else:
            assert (ch["message_encoding"], ch["schema_encoding"]) == ("json", "jsonschema")
        assert ch["messages"] >= CYCLES, topic
    # (liveliness heartbeats under rgs/head/health/ are samples too, recorded raw)
    assert {t for t in channels if "/health/" not in t} == set(view_schemas) | set(published.per_key) | {
        "rgs/head/sensor/info"
    }


def test_images_decode_and_json_matches_its_schema(recorded, pb_class):
    path = recorded[0]
    decoded = {"/head/color": 0, "/head/marked": 0, "/head/depth": 0, "/head/decision": 0}
    with path.open("rb") as f:
        for schema, channel, message in make_reader(f).iter_messages(topics=list(decoded)):
            if channel.message_encoding == "json":
                data = json.loads(message.data)
                assert set(data) <= set(json.loads(schema.data)["properties"])
                assert data["source"] == "rules" and data["mark"] in (1, 2)
            else:
                msg = pb_class(schema).FromString(message.data)
                if schema.name == "foxglove.CompressedImage":
                    assert msg.format == "jpeg" and msg.frame_id == "camera"
                    image = cv2.imdecode(np.frombuffer(msg.data, np.uint8), cv2.IMREAD_COLOR)
                    assert image is not None and image.shape == (480, 640, 3)
                else:
                    assert (msg.encoding, msg.width, msg.height, msg.step) == ("16UC1", 640, 480, 1280)
                    depth = np.frombuffer(msg.data, "<u2").reshape(480, 640)
                    assert depth[200, 220] == 900 and depth[0, 0] == 1500
            decoded[channel.topic] += 1
    assert all(n >= CYCLES for n in decoded.values()), decoded


def test_the_3d_scene_holds_head_eyes_gaze_target_and_candidates(recorded, pb_class):
    path = recorded[0]
    with path.open("rb") as f:
        last = None
        for schema, _channel, message in make_reader(f).iter_messages(topics=["/head/scene_3d"]):
            last = pb_class(schema).FromString(message.data)
    entities = {e.id: e for e in last.entities}
    assert set(entities) == {"head", "eyes", "target", "candidates"}
    assert len(entities["eyes"].arrows) == 1 and len(entities["eyes"].spheres) == 2
    assert len(entities["candidates"].spheres) == 2 and len(entities["candidates"].texts) == 2
    target = entities["target"].spheres[0].pose.position
    assert (round(target.x, 3), round(target.y, 3)) in ((1.2, 0.3), (0.6, -0.1))


def test_replay_restamps_by_one_offset_and_keeps_every_frame(recorded, make_node):
    path, published, _ = recorded
    recorded_stamps = [
        decode(s.payload, ColorFrame).stamp_ns for s in mcap_file.raw_samples(path, {"rgs/head/sensor/color"})
    ]
    got: list[ColorFrame] = []
    done = threading.Event()

    def on_color(msg, _key):
        got.append(msg)
        if len(got) == len(recorded_stamps):
            done.set()

    listener = make_node("listener")
    listener.subscribe("color", ColorFrame, on_color)
    replayer = Replayer(make_node("replay"), path, parse_topics("color"), rate=4.0)
    assert replayer.wait_for_subscribers(["color"], 5.0)
    before = time.time_ns()
    result = replayer.run()
    assert done.wait(10)
    offsets = {m.stamp_ns - s for m, s in zip(got, recorded_stamps, strict=True)}
    assert offsets == {result.offset_ns}  # one constant shift: the spacing is kept exactly
    assert abs(got[0].stamp_ns - before) < 2e9  # stamped as now, not as when recorded
    assert [m.index for m in got] == list(range(len(recorded_stamps)))
    assert result.published == {"color": published.per_key["rgs/head/sensor/color"]}


def test_restamp_moves_nested_window_stamps():
    from common.messages import InteractionHistory, SceneObservation

    scene = SceneObservation(cycle=3, stamp_ns=100, window_start_ns=50, window_end_ns=90)
    history = InteractionHistory(stamp_ns=10, previous_scene=scene)
    moved = restamp(history, 1000)
    assert (moved.stamp_ns, moved.previous_scene.window_start_ns, moved.previous_scene.window_end_ns) == (
        1010,
        1050,
        1090,
    )


def test_rgs_record_writes_an_mcap_file_from_a_real_router(router_process, tmp_path):
    from common.config import BusConfig

    out = tmp_path / "run.mcap"
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "services",
            "record",
            "--out",
            str(out),
            "--duration",
            "60",
            "--connect",
            router_process,
        ],
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        assert '"recording"' in proc.stdout.readline()
        with open_node(BusConfig(connect=[router_process]), "traffic") as node:
            traffic = Traffic(node, frames_per_cycle=5)
            assert traffic.wait_for(10.0)
            published = traffic.publish(2, rate=1.0)
            time.sleep(1.0)
    finally:
        proc.terminate()
        tail = proc.communicate(timeout=30)[0]
    assert proc.returncode == 0, tail
    summary = json.loads(tail.strip().splitlines()[-1])
    assert summary["dropped"] == 0
    counts = {c["topic"]: c["messages"] for c in mcap_file.channels(out)}
    assert {k: counts[k] for k in published.per_key} == published.per_key
    assert counts["rgs/head/sensor/info"] >= 1  # asked of the capture side's queryable


def test_png16_depth_from_a_board_is_shown_as_its_values(tmp_path, pb_class):
    """A board on a narrow link sends depth as lossless 16-bit PNG, decimated: the view's RawImage
    holds the decoded values at the sent size, the raw channel the PNG as it came."""
    import foxglove

    from common.codec import encode
    from common.frames import encode_depth
    from common.messages import DepthFrame
    from services.recorder.channels import FoxgloveChannels
    from services.recorder.record import open_mcap

    depth = np.random.default_rng(0).integers(0, 5000, (240, 320), dtype=np.uint16)
    msg = DepthFrame(
        stamp_ns=1,
        index=0,
        width=320,
        height=240,
        depth_scale=0.001,
        encoding="png16",
        data=encode_depth(depth, "png16"),
    )
    broken = msg.model_copy(update={"index": 1, "data": b"\x89PNG not a png"})
    context = foxglove.Context()
    writer = open_mcap(context, tmp_path / "png16.mcap")
    channels = FoxgloveChannels(context, "head")
    for frame in (msg, broken):  # the broken one is kept raw, left out of the view, never raised
        channels.add("rgs/head/sensor/depth", frame, encode(frame), log_time_ns=1 + frame.index)
    writer.close()
    seen = {}
    with (tmp_path / "png16.mcap").open("rb") as f:
        for schema, channel, message in make_reader(f).iter_messages():
            seen.setdefault(channel.topic, []).append((schema, message))
    assert len(seen["rgs/head/sensor/depth"]) == 2
    [(schema, message)] = seen["/head/depth"]
    image = pb_class(schema).FromString(message.data)
    assert (image.encoding, image.width, image.height, image.step) == ("16UC1", 320, 240, 640)
    assert np.array_equal(np.frombuffer(image.data, "<u2").reshape(240, 320), depth)
