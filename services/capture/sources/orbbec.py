"""Orbbec cameras (pyorbbecsdk2, imported on use)."""

from __future__ import annotations

from typing import Any

import numpy as np

from common.errors import DeviceError
from common.optional import require
from services.capture.base import AudioSource, CameraCalibration, RgbdFrame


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
