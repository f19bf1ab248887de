"""Capture sources and the capture logic without Zenoh: replay round trip, WAV, OpenCV files,
registries, interleaving and chunking, bad frames."""

from __future__ import annotations

import numpy as np
import pytest

from common.audio import write_wav
from common.errors import ConfigError
from common.frames import decode_color, decode_depth
from services.capture import Settings as CaptureSettings
from services.capture import make_audio, make_source
from services.capture.base import RgbdFrame
from services.capture.core import Capture
from services.capture.recording import RecordingWriter
from services.capture.sources import OpenCVSource, ReplaySource, ScenarioSource, wav_source
from simulation.render import RenderSettings
from tests.capture.conftest import noise


class ListSink:
    def __init__(self) -> None:
        self.items: list[tuple[str, object]] = []

    def put(self, topic: str, message: object) -> None:
        self.items.append((topic, message))

    def of(self, topic: str) -> list:
        return [m for t, m in self.items if t == topic]


@pytest.fixture(scope="module")
def small_source(scene):
    return ScenarioSource(scene, RenderSettings(width=320, height=240, fps=5.0, seed=3))


def test_replay_round_trip_is_exact(small_source, tmp_path) -> None:
    k = small_source.open()
    frames = [small_source.read() for _ in range(6)]
    audio = small_source.audio()
    audio.open()
    blocks = [audio.read() for _ in range(10)]
    with RecordingWriter(tmp_path / "rec", k, fps=5.0) as w:
        for f in frames:
            w.add_frame(f)
        for b in blocks:
            w.add_audio(b)
    replay = ReplaySource(tmp_path / "rec")
    k2 = replay.open()
    assert (k2.width, k2.height, k2.fx, k2.cy, k2.has_depth) == (k.width, k.height, k.fx, k.cy, True)
    assert np.allclose(k2.T_base_cam, k.T_base_cam)
    for f in frames:
        g = replay.read()
        assert g.index == f.index and g.t_s == pytest.approx(f.t_s, abs=1e-6)
        assert np.array_equal(g.color, f.color) and np.array_equal(g.depth, f.depth)
    assert replay.read() is None and replay.finished
    back = replay.audio()
    back.open()
    assert np.array_equal(
        np.concatenate([b.pcm for b in iter(back.read, None)]), np.concatenate([b.pcm for b in blocks])
    )


def test_replay_of_a_folder_that_is_not_a_recording(tmp_path) -> None:
    with pytest.raises(ConfigError, match="not an RGS recording"):
        ReplaySource(tmp_path)
    (tmp_path / "recording.json").write_text('{"format": "other", "version": 1}')
    with pytest.raises(ConfigError, match="is not rgs-recording"):
        ReplaySource(tmp_path)


def test_wav_source_gives_timed_blocks_and_clear_errors(tmp_path) -> None:
    write_wav(tmp_path / "a.wav", noise("pink", 16000, -30.0), 16000)
    src = wav_source(tmp_path / "a.wav", chunk_ms=40)
    src.open()
    blocks = list(iter(src.read, None))
    assert [len(b.pcm) for b in blocks] == [640] * 25
    assert [b.t_s for b in blocks[:3]] == pytest.approx([0.0, 0.04, 0.08])
    with pytest.raises(ConfigError, match="does not exist"):
        wav_source(tmp_path / "missing.wav")
    (tmp_path / "bad.wav").write_bytes(b"RIFF....WAVEjunk")
    with pytest.raises(ConfigError, match="not a readable PCM WAV"):
        make_audio(CaptureSettings(audio="wav", wav=str(tmp_path / "bad.wav")), None)  # type: ignore[arg-type]


def test_opencv_source_reads_a_video_file_colour_only(tmp_path) -> None:
    import cv2

    path = str(tmp_path / "clip.avi")
    out = cv2.VideoWriter(path, cv2.VideoWriter_fourcc(*"MJPG"), 10.0, (320, 240))
    for i in range(5):
        out.write(np.full((240, 320, 3), 40 * i, np.uint8))
    out.release()
    src = OpenCVSource(path)
    k = src.open()
    assert (k.width, k.height, k.has_depth) == (320, 240, False)
    assert k.fx == pytest.approx(520.0 / 2)  # the robot camera spec, scaled to the frame size
    frames = list(iter(src.read, None))
    assert len(frames) == 5 and all(f.depth is None for f in frames)
    assert frames[2].t_s == pytest.approx(0.2) and src.finished


def test_registries_name_what_is_missing() -> None:
    with pytest.raises(ConfigError, match="unknown capture source"):
        make_source(CaptureSettings(source="kinect"))
    with pytest.raises(ConfigError, match="--recording"):
        make_source(CaptureSettings(source="replay"))


def test_offline_capture_interleaves_streams_in_time_order(small_source) -> None:
    settings = CaptureSettings(realtime=False, max_frames=8, color_encoding="png", chunk_ms=20)
    sink = ListSink()
    cap = Capture(settings, small_source, small_source.audio(), sink)
    info = cap.open()
    cap.run(__import__("threading").Event())
    colors, depths, chunks = sink.of("color"), sink.of("depth"), sink.of("audio")
    assert len(colors) == 8 and len(depths) == 8 and info.has_depth
    assert all(len(c.data) == 320 * 2 for c in chunks)  # exactly 20 ms each
    stamps = [m.stamp_ns for _, m in sink.items]
    assert all(b >= a - 20_000_000 for a, b in zip(stamps, stamps[1:]))  # media-time order (within a chunk)
    assert chunks[-1].stamp_ns >= colors[-1].stamp_ns - 20_000_000
    first = small_source.renderer.frame(3)
    assert np.array_equal(decode_color(colors[3]), first.color)  # PNG is lossless
    assert np.array_equal(decode_depth(depths[3]), first.depth)
    assert [c.index for c in colors] == list(range(8))


def test_bad_frames_are_dropped_and_capture_goes_on(small_source) -> None:
    class Broken:
        live, name, finished = False, "broken", False

        def __init__(self) -> None:
            self.i = 0

        def open(self):
            return small_source.open()

        def read(self):
            self.i += 1
            if self.i > 4:
                self.finished = True
                return None
            good = np.zeros((240, 320, 3), np.uint8)
            if self.i == 2:
                return RgbdFrame(1, 0.2, good.astype(np.float32))  # wrong dtype
            if self.i == 3:
                return RgbdFrame(2, 0.4, good, np.zeros((10, 10), np.uint16))  # depth not aligned
            return RgbdFrame(self.i - 1, self.i * 0.2, good, np.zeros((240, 320), np.uint16))

        def audio(self):
            return None

        def close(self) -> None:
            pass

    sink = ListSink()
    cap = Capture(CaptureSettings(realtime=False), Broken(), None, sink)  # type: ignore[arg-type]
    cap.open()
    cap.run(__import__("threading").Event())
    assert cap.counts["dropped"] == 2 and [m.index for m in sink.of("color")] == [0, 3]


def test_a_prerendered_scenario_plays_the_frames_it_would_render(scene) -> None:
    settings = RenderSettings(width=320, height=240, fps=5.0, seed=3)
    ahead, live = ScenarioSource(scene, settings, prerender=True), ScenarioSource(scene, settings)
    ahead.open()
    assert ahead.prerender_s is not None  # rendered when it opened, before any frame is read
    calls = []
    render = ahead.renderer.frame
    ahead.renderer.frame = lambda k: calls.append(k) or render(k)  # type: ignore[method-assign]
    live.open()
    played = list(iter(ahead.read, None))
    assert calls == []  # playing back renders nothing
    assert ahead.finished and len(played) == ahead.renderer.n_frames
    for a, b in zip(played, iter(live.read, None), strict=True):
        assert a.index == b.index and a.t_s == pytest.approx(b.t_s)
        assert np.array_equal(a.color, b.color) and np.array_equal(a.depth, b.depth)
    ahead.open()  # opened again (a loop, a restart): the same frames, not rendered twice
    assert ahead.read().index == 0 and calls == []


def test_the_prerender_setting_reaches_the_scenario_source(tmp_path, scene) -> None:
    import yaml

    path = tmp_path / "scene.yaml"
    path.write_text(yaml.safe_dump(scene.model_dump(mode="json")))
    assert make_source(CaptureSettings(source="scenario", scenario=str(path), prerender=True)).prerender
    assert not make_source(CaptureSettings(source="scenario", scenario=str(path))).prerender
