"""Any OpenCV capture as a colour-only frame source (cv2, imported on open)."""

from __future__ import annotations

import logging
import time
from typing import Any

from common.errors import DeviceError
from services.capture.base import AudioSource, CameraCalibration, RgbdFrame

log = logging.getLogger(__name__)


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
