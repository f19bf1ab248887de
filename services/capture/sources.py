"""Capture sources behind one interface (``base.FrameSource`` / ``base.AudioSource``).

Frame sources: ``realsense`` (pyrealsense2), ``orbbec`` (pyorbbecsdk2), ``opencv`` (any
OpenCV camera, video file or URL: colour only, depth missing and said so), ``replay`` (an
RGS recording folder, see ``recording.py``) and ``scenario`` (the scenario renderer).
Audio sources: ``microphone`` (sounddevice), ``wav`` (a WAV file), ``source`` (the audio of
the frame source: a recording's or a scenario's), ``none``.
"""

from __future__ import annotations

import logging
import queue
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from common.audio import BUS_RATE, load_bus_audio, resample
from common.errors import ConfigError, DeviceError, DeviceTimeout
from common.optional import require
from services.capture.base import AudioBlock, AudioSource, CameraCalibration, FrameSource, RgbdFrame

log = logging.getLogger(__name__)


# --------------------------------------------------------------------------- audio


class ArrayAudioSource:
    """Blocks of ``chunk_ms`` from an in-memory 16 kHz track (offline: paced by the node)."""

    live = False
    sample_rate = BUS_RATE

    def __init__(self, pcm: np.ndarray, chunk_ms: int = 40, name: str = "array", loop: bool = False):
        self.pcm = np.asarray(pcm, dtype=np.int16)
        self.chunk = max(1, BUS_RATE * chunk_ms // 1000)
        self.name, self.loop = name, loop
        self._pos = 0
        self._offset_s = 0.0
        self.finished = False

    def open(self) -> None:
        self._pos, self._offset_s, self.finished = 0, 0.0, False

    def read(self) -> AudioBlock | None:
        if self._pos >= len(self.pcm):
            if not self.loop or len(self.pcm) == 0:
                self.finished = True
                return None
            self._offset_s += len(self.pcm) / BUS_RATE
            self._pos = 0
        block = self.pcm[self._pos : self._pos + self.chunk]
        t = self._offset_s + self._pos / BUS_RATE
        self._pos += len(block)
        return AudioBlock(t, block, BUS_RATE)

    def close(self) -> None:
        pass


def wav_source(path: str | Path, chunk_ms: int = 40, loop: bool = False) -> ArrayAudioSource:
    """A WAV file played as the microphone (ConfigError names a missing or corrupt file)."""
    return ArrayAudioSource(load_bus_audio(path), chunk_ms, f"wav:{Path(path).name}", loop)


class MicrophoneSource:
    """A microphone through sounddevice (PortAudio): 16 kHz mono int16 blocks.

    When the device refuses 16 kHz it is opened at its default rate and resampled.
    Overflows reported by PortAudio are logged (samples were lost).
    """

    live = True
    sample_rate = BUS_RATE

    def __init__(self, device: str | int | None = None, chunk_ms: int = 40):
        self._sd = require("sounddevice", "pip install 'rgs[audio]' (and the PortAudio library)")
        self.device, self.chunk_ms = device, chunk_ms
        self.name = f"microphone:{device if device is not None else 'default'}"
        self._queue: queue.Queue[tuple[float, np.ndarray]] = queue.Queue(maxsize=200)
        self._stream: Any = None
        self._rate = BUS_RATE
        self._t0 = 0.0

    def _callback(self, data: np.ndarray, frames: int, time_info: Any, status: Any) -> None:
        if status:
            log.warning("microphone: %s", status)
        try:
            self._queue.put_nowait((time.monotonic() - self._t0 - frames / self._rate, data[:, 0].copy()))
        except queue.Full:
            log.warning("microphone: consumer too slow, a block was dropped")

    def open(self) -> None:
        try:
            self._sd.check_input_settings(device=self.device, channels=1, dtype="int16", samplerate=BUS_RATE)
        except Exception:  # PortAudio raises its own error types
            info = self._sd.query_devices(self.device, "input")
            self._rate = int(info["default_samplerate"])
            log.info("microphone does not take 16 kHz; opening at %d Hz and resampling", self._rate)
        self._t0 = time.monotonic()
        try:
            self._stream = self._sd.InputStream(
                device=self.device,
                channels=1,
                dtype="int16",
                samplerate=self._rate,
                blocksize=self._rate * self.chunk_ms // 1000,
                callback=self._callback,
            )
            self._stream.start()
        except Exception as exc:
            raise DeviceError(f"cannot open microphone {self.device!r}: {exc}") from None

    def read(self) -> AudioBlock | None:
        try:
            t, pcm = self._queue.get(timeout=1.0)
        except queue.Empty:
            return None
        return AudioBlock(max(t, 0.0), resample(pcm, self._rate, BUS_RATE), BUS_RATE)

    def close(self) -> None:
        if self._stream is not None:
            self._stream.stop()
            self._stream.close()
            self._stream = None


# --------------------------------------------------------------------------- offline frame sources


class ScenarioSource:
    """The scenario renderer as a camera + microphone (offline; the node paces it)."""

    live = False

    def __init__(self, scenario: str | Path | Any, settings: Any = None, loop: bool = False, chunk_ms: int = 40):
        from common.scenario import Scenario, load_scenario
        from simulation.render import RenderSettings, ScenarioRenderer

        sc = scenario if isinstance(scenario, Scenario) else load_scenario(scenario)
        self.renderer = ScenarioRenderer(sc, settings=settings or RenderSettings())
        self.name = f"scenario:{sc.name}"
        self.loop, self.chunk_ms = loop, chunk_ms
        self._i = 0
        self.finished = False

    def open(self) -> CameraCalibration:
        cam = self.renderer.camera
        self._i, self.finished = 0, False
        return CameraCalibration(
            cam.width,
            cam.height,
            cam.fx,
            cam.fy,
            cam.cx,
            cam.cy,
            cam.depth_scale,
            True,
            [],
            cam.T_base_cam.copy(),
            self.name,
        )

    def read(self) -> RgbdFrame | None:
        n = self.renderer.n_frames
        if self._i >= n and not self.loop:
            self.finished = True
            return None
        lap, k = divmod(self._i, n)
        f = self.renderer.frame(k)
        self._i += 1
        return RgbdFrame(self._i - 1, f.t_s + lap * self.renderer.duration_s, f.color, f.depth)

    def audio(self) -> AudioSource:
        return ArrayAudioSource(self.renderer.audio, self.chunk_ms, self.name, self.loop)

    def close(self) -> None:
        pass


class ReplaySource:
    """An RGS recording folder played back (offline; the node paces it by ``t_s``)."""

    live = False

    def __init__(self, folder: str | Path, loop: bool = False, chunk_ms: int = 40):
        from services.capture.recording import Recording

        self.recording = Recording(folder)
        self.name = self.recording.intrinsics.source
        self.loop, self.chunk_ms = loop, chunk_ms
        self._i = 0
        self.finished = False

    def open(self) -> CameraCalibration:
        self._i, self.finished = 0, False
        return self.recording.intrinsics

    def read(self) -> RgbdFrame | None:
        rows = self.recording.rows
        if not rows or (self._i >= len(rows) and not self.loop):
            self.finished = True
            return None
        lap, k = divmod(self._i, len(rows))
        f = self.recording.frame(k)
        span = float(rows[-1]["t_s"]) + 1.0 / max(self.recording.fps, 1e-6)
        self._i += 1
        return RgbdFrame(self._i - 1, f.t_s + lap * span, f.color, f.depth)

    def audio(self) -> AudioSource | None:
        pcm = self.recording.audio()
        return None if pcm is None else ArrayAudioSource(pcm, self.chunk_ms, self.name, self.loop)

    def close(self) -> None:
        pass


# --------------------------------------------------------------------------- live cameras


def _camera_spec(robot: str) -> Any:
    from common.robot import load_robot

    return load_robot(robot).camera


def spec_intrinsics(spec: Any, width: int, height: int, has_depth: bool, source: str) -> CameraCalibration:
    """CameraCalibration of the robot model's camera, scaled to the actual frame size."""
    sx, sy = width / spec.width, height / spec.height
    return CameraCalibration(
        width,
        height,
        spec.fx * sx,
        spec.fy * sy,
        spec.cx * sx,
        spec.cy * sy,
        spec.depth_scale,
        has_depth,
        [],
        None,
        source,
    )


class OpenCVSource:
    """Any OpenCV capture (camera index, video file, URL): colour only, no depth.

    CameraCalibration come from the robot model's camera spec, scaled to the frame size. Files and
    streams that end make ``read`` return None and set ``finished``.
    """

    def __init__(
        self, device: str | int = 0, width: int = 640, height: int = 480, fps: float = 15.0, robot: str = "head"
    ):
        self.device = int(device) if isinstance(device, str) and device.isdigit() else device
        self.width, self.height, self.fps, self.robot = width, height, fps, robot
        self.live = isinstance(self.device, int)
        self.name = f"opencv:{self.device}"
        self._cap: Any = None
        self._i = 0
        self._t0 = 0.0
        self.finished = False

    def open(self) -> CameraCalibration:
        import cv2

        self._cap = cv2.VideoCapture(self.device)
        if not self._cap.isOpened():
            raise DeviceError(f"OpenCV cannot open {self.device!r}")
        if self.live:
            self._cap.set(cv2.CAP_PROP_FRAME_WIDTH, self.width)
            self._cap.set(cv2.CAP_PROP_FRAME_HEIGHT, self.height)
            self._cap.set(cv2.CAP_PROP_FPS, self.fps)
        w, h = int(self._cap.get(cv2.CAP_PROP_FRAME_WIDTH)), int(self._cap.get(cv2.CAP_PROP_FRAME_HEIGHT))
        file_fps = self._cap.get(cv2.CAP_PROP_FPS)
        if not self.live and file_fps and file_fps > 0:
            self.fps = float(file_fps)
        log.warning(
            "%s gives colour only: depth is missing (DepthFrame not published, CameraInfo.has_depth false)", self.name
        )
        self._t0 = time.monotonic()
        return spec_intrinsics(_camera_spec(self.robot), w or self.width, h or self.height, False, self.name)

    def read(self) -> RgbdFrame | None:
        ok, bgr = self._cap.read()
        if not ok:
            if not self.live:
                self.finished = True
            return None
        t = time.monotonic() - self._t0 if self.live else self._i / self.fps
        self._i += 1
        return RgbdFrame(self._i - 1, t, bgr[:, :, ::-1].copy(), None)

    def audio(self) -> AudioSource | None:
        return None

    def close(self) -> None:
        if self._cap is not None:
            self._cap.release()


class RealSenseSource:
    """Intel RealSense through pyrealsense2: depth aligned to colour, device intrinsics.

    ``bag`` plays a .bag file instead of a device (deterministic, not real time).
    """

    def __init__(
        self, serial: str | None = None, width: int = 640, height: int = 480, fps: float = 15.0, bag: str | None = None
    ):
        self.rs = require("pyrealsense2", "pip install 'rgs[realsense]' (and Debian libusb-1.0-0)")
        self.serial, self.width, self.height, self.fps, self.bag = serial, width, height, int(fps), bag
        self.live = bag is None
        self.name = f"realsense:{serial or bag or 'default'}"
        self._pipe: Any = None
        self._i = 0
        self._t0: float | None = None
        self.finished = False

    def open(self) -> CameraCalibration:
        rs = self.rs
        cfg = rs.config()
        if self.bag:
            cfg.enable_device_from_file(self.bag, repeat_playback=False)
        elif self.serial:
            cfg.enable_device(self.serial)
        cfg.enable_stream(rs.stream.color, self.width, self.height, rs.format.rgb8, self.fps)
        cfg.enable_stream(rs.stream.depth, self.width, self.height, rs.format.z16, self.fps)
        self._pipe = rs.pipeline()
        try:
            profile = self._pipe.start(cfg)
        except RuntimeError as exc:
            raise DeviceError(f"RealSense: cannot start ({exc})") from None
        if self.bag:
            profile.get_device().as_playback().set_real_time(False)
        self._align = rs.align(rs.stream.color)
        scale = profile.get_device().first_depth_sensor().get_depth_scale()
        intr = profile.get_stream(rs.stream.color).as_video_stream_profile().get_intrinsics()
        return CameraCalibration(
            intr.width,
            intr.height,
            intr.fx,
            intr.fy,
            intr.ppx,
            intr.ppy,
            float(scale),
            True,
            list(intr.coeffs),
            None,
            self.name,
        )

    def read(self) -> RgbdFrame | None:
        try:
            frames = self._pipe.wait_for_frames(1000)
        except RuntimeError as exc:
            if self.bag:
                self.finished = True
                return None
            raise DeviceTimeout(f"RealSense: no frames ({exc})") from None
        frames = self._align.process(frames)
        color, depth = frames.get_color_frame(), frames.get_depth_frame()
        if not color or not depth:
            return None
        t_ms = color.get_timestamp()
        self._t0 = t_ms if self._t0 is None else self._t0
        self._i += 1
        return RgbdFrame(
            self._i - 1,
            (t_ms - self._t0) / 1000.0,
            np.asanyarray(color.get_data()).copy(),
            np.asanyarray(depth.get_data()).astype(np.uint16, copy=True),
        )

    def audio(self) -> AudioSource | None:
        return None

    def close(self) -> None:
        if self._pipe is not None:
            self._pipe.stop()


class OrbbecSource:
    """Orbbec cameras through pyorbbecsdk2: depth aligned to colour (AlignFilter), SDK intrinsics."""

    live = True

    def __init__(self, width: int = 640, height: int = 480, fps: float = 15.0):
        self.ob = require("pyorbbecsdk", "pip install --no-deps pyorbbecsdk2 (see docs/perception-capture.md)")
        self.width, self.height, self.fps = width, height, int(fps)
        self.name = "orbbec"
        self._pipe: Any = None
        self._i = 0
        self._t0: float | None = None

    def open(self) -> CameraCalibration:
        ob = self.ob
        self._pipe = ob.Pipeline()
        cfg = ob.Config()
        try:
            colors = self._pipe.get_stream_profile_list(ob.OBSensorType.COLOR_SENSOR)
            cfg.enable_stream(colors.get_video_stream_profile(self.width, self.height, ob.OBFormat.RGB, self.fps))
            depths = self._pipe.get_stream_profile_list(ob.OBSensorType.DEPTH_SENSOR)
            cfg.enable_stream(depths.get_default_video_stream_profile())
            self._pipe.start(cfg)
        except Exception as exc:  # the SDK raises its own OBError
            raise DeviceError(f"Orbbec: cannot start ({exc})") from None
        self._align = ob.AlignFilter(align_to_stream=ob.OBStreamType.COLOR_STREAM)
        k = self._pipe.get_camera_param().rgb_intrinsic
        return CameraCalibration(
            int(k.width),
            int(k.height),
            float(k.fx),
            float(k.fy),
            float(k.cx),
            float(k.cy),
            0.001,
            True,
            [],
            None,
            self.name,
        )

    def read(self) -> RgbdFrame | None:
        frames = self._pipe.wait_for_frames(1000)
        if frames is None:
            return None
        frames = self._align.process(frames)
        frames = frames.as_frame_set() if hasattr(frames, "as_frame_set") else frames
        color, depth = frames.get_color_frame(), frames.get_depth_frame()
        if color is None or depth is None:
            return None
        h, w = color.get_height(), color.get_width()
        rgb = np.frombuffer(color.get_data(), np.uint8).reshape(h, w, 3).copy()
        raw = np.frombuffer(depth.get_data(), np.uint16).reshape(depth.get_height(), depth.get_width())
        # report depth in millimetres whatever the SDK's scale (CameraCalibration.depth_scale is 0.001)
        depth_mm = np.clip(np.round(raw.astype(np.float32) * depth.get_depth_scale()), 0, 65535).astype(np.uint16)
        stamp = color.get_timestamp()
        self._t0 = stamp if self._t0 is None else self._t0
        self._i += 1
        return RgbdFrame(self._i - 1, (stamp - self._t0) / 1000.0, rgb, depth_mm)

    def audio(self) -> AudioSource | None:
        return None

    def close(self) -> None:
        if self._pipe is not None:
            self._pipe.stop()


# --------------------------------------------------------------------------- registries

FrameBuilder = Callable[[Any], FrameSource]
AudioBuilder = Callable[[Any, FrameSource], AudioSource | None]


def _need(value: Any, flag: str, source: str) -> Any:
    if not value:
        raise ConfigError(f"capture source {source!r} needs --{flag}")
    return value


def _scenario_path(s: Any) -> Path:
    if s.scenario:
        return Path(s.scenario)
    from simulation import DEMO_SCENARIO

    return DEMO_SCENARIO


def _scenario(s: Any) -> FrameSource:
    from simulation.render import RenderSettings

    render = RenderSettings(width=s.width, height=s.height, fps=s.fps, seed=s.seed)
    return ScenarioSource(_scenario_path(s), render, s.loop, s.chunk_ms)  # type: ignore[return-value]


SOURCES: dict[str, FrameBuilder] = {
    "realsense": lambda s: RealSenseSource(s.device or None, s.width, s.height, s.fps, s.bag),  # type: ignore[return-value]
    "orbbec": lambda s: OrbbecSource(s.width, s.height, s.fps),  # type: ignore[return-value]
    "opencv": lambda s: OpenCVSource(s.device or 0, s.width, s.height, s.fps, s.robot_model),  # type: ignore[return-value]
    "replay": lambda s: ReplaySource(_need(s.recording, "recording", "replay"), s.loop, s.chunk_ms),  # type: ignore[return-value]
    "scenario": _scenario,
}


def _auto_audio(s: Any, frames: FrameSource) -> AudioSource | None:
    own = frames.audio()
    if own is not None:
        return own
    try:
        return MicrophoneSource(s.audio_device, s.chunk_ms)  # type: ignore[return-value]
    except Exception as exc:  # MissingDependency or PortAudio missing
        log.warning("no audio: %s", exc)
        return None


AUDIO_SOURCES: dict[str, AudioBuilder] = {
    "auto": _auto_audio,
    "source": lambda s, frames: frames.audio(),
    "microphone": lambda s, frames: MicrophoneSource(s.audio_device, s.chunk_ms),  # type: ignore[return-value]
    "wav": lambda s, frames: wav_source(_need(s.wav, "wav", "wav"), s.chunk_ms, s.loop),  # type: ignore[return-value]
    "none": lambda s, frames: None,
}


def make_source(settings: Any) -> FrameSource:
    """The frame source named by ``settings.source``."""
    try:
        return SOURCES[settings.source](settings)
    except KeyError:
        raise ConfigError(f"unknown capture source {settings.source!r}; known: {sorted(SOURCES)}") from None


def make_audio(settings: Any, frames: FrameSource) -> AudioSource | None:
    """The audio source named by ``settings.audio`` (``auto``: the frame source's, else the microphone)."""
    try:
        builder = AUDIO_SOURCES[settings.audio]
    except KeyError:
        raise ConfigError(f"unknown audio source {settings.audio!r}; known: {sorted(AUDIO_SOURCES)}") from None
    return builder(settings, frames)
