"""Intel RealSense cameras or .bag files (pyrealsense2, imported on use)."""

from __future__ import annotations

from typing import Any

import numpy as np

from common.errors import DeviceError, DeviceTimeout
from common.optional import require
from services.capture.base import AudioSource, CameraCalibration, RgbdFrame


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
