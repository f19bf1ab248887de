"""Camera and depth helpers of a cycle: intrinsics from CameraInfo or the robot model, depth in
metres for a colour frame, the depth frame nearest a colour frame, the camera fitted to a
colour frame's size."""

from __future__ import annotations

import logging
from collections.abc import Iterable

import numpy as np

from common.errors import RejectedInput
from common.frames import decode_depth, depth_at_color_size, depth_to_metres
from common.geometry import PinholeCamera
from common.messages import CameraInfo, ColorFrame, DepthFrame

log = logging.getLogger(__name__)


def depth_for_color(frame: DepthFrame, width: int, height: int) -> np.ndarray:
    """Depth in metres (NaN invalid) for a colour frame of ``width``×``height`` (depth decimated by
    an integer factor is brought back to that size); RejectedInput if it does not fit."""
    if not frame.aligned_to_color:
        raise RejectedInput(f"depth frame {frame.index} is not aligned to colour")
    try:
        raw = depth_at_color_size(decode_depth(frame), width, height)
    except RejectedInput as exc:
        raise RejectedInput(f"depth frame {frame.index}: {exc}") from None
    return depth_to_metres(raw, frame.depth_scale)


def intrinsics_from_info(info: CameraInfo) -> PinholeCamera:
    return PinholeCamera(
        info.width,
        info.height,
        info.fx,
        info.fy,
        info.cx,
        info.cy,
        np.asarray(info.T_base_cam, dtype=np.float64),
        info.depth_scale,
    )


def robot_camera() -> PinholeCamera:
    """The robot model's camera, used until sensor/info answers."""
    from common.robot import load_robot

    return load_robot("head").camera.pinhole()


def fit_camera(camera: PinholeCamera | None, width: int, height: int) -> PinholeCamera:
    """``camera`` for a colour frame of ``width``×``height``: the robot model's camera while
    there is none (CameraInfo not in yet), intrinsics scaled when the sizes differ."""
    if camera is None:
        log.warning("no CameraInfo yet: using the robot model's camera for 3-D anchors")
        camera = robot_camera()
    if (camera.width, camera.height) != (width, height):
        log.warning(
            "colour is %dx%d, CameraInfo %dx%d: intrinsics scaled",
            width,
            height,
            camera.width,
            camera.height,
        )
        camera = camera.scaled(width, height)
    return camera


def depth_near(
    frames: Iterable[DepthFrame], frame: ColorFrame, width: int, height: int, match_s: float
) -> np.ndarray | None:
    """Depth in metres for colour ``frame``: the depth frame of the same index, else the nearest
    in time within ``match_s``; None (logged) when there is none or it does not fit."""
    frames = list(frames)
    if not frames:
        return None
    best = min(frames, key=lambda d: (d.index != frame.index, abs(d.stamp_ns - frame.stamp_ns)))
    if best.index != frame.index and abs(best.stamp_ns - frame.stamp_ns) > match_s * 1e9:
        log.warning(
            "no depth within %.0f ms of colour frame %d: anchors missing this cycle",
            match_s * 1e3,
            frame.index,
        )
        return None
    try:
        return depth_for_color(best, width, height)
    except RejectedInput as exc:
        log.warning("depth ignored: %s", exc)
        return None


MAX_PIXELS = 4096 * 4096  # a colour frame's largest size while no CameraInfo says the camera's
SIZE_SLACK = 4  # a frame may have up to this many times the pixels CameraInfo gives (a camera switched mode)


def encoded_size(data: bytes, encoding: str) -> tuple[int, int] | None:
    """(width, height) from a PNG's or JPEG's header, without decoding the image (None: not found)."""
    if encoding == "png":
        if len(data) >= 24 and data[:8] == b"\x89PNG\r\n\x1a\n" and data[12:16] == b"IHDR":
            return int.from_bytes(data[16:20], "big"), int.from_bytes(data[20:24], "big")
        return None
    if encoding == "jpeg":
        i = 2
        while i + 9 < len(data) and data[i] == 0xFF:
            marker, length = data[i + 1], int.from_bytes(data[i + 2 : i + 4], "big")
            if 0xC0 <= marker <= 0xCF and marker not in (0xC4, 0xC8, 0xCC):  # start of frame
                return int.from_bytes(data[i + 7 : i + 9], "big"), int.from_bytes(data[i + 5 : i + 7], "big")
            i += 2 + length
        return None
    return None


def check_frame_size(frame: ColorFrame, camera: PinholeCamera | None) -> None:
    """RejectedInput, before anything is decoded, for a colour frame whose declared or encoded
    size is absurd: the image in the bytes is not the size the frame declares, or it has more
    than ``SIZE_SLACK`` times the pixels of the camera (``MAX_PIXELS`` without CameraInfo)."""
    limit = SIZE_SLACK * camera.width * camera.height if camera is not None else MAX_PIXELS
    if frame.width * frame.height > limit:
        raise RejectedInput(
            f"colour frame {frame.index} is {frame.width}x{frame.height}, over {limit} pixels for this camera"
        )
    size = encoded_size(frame.data, frame.encoding)
    if size is not None and size != (frame.width, frame.height):
        raise RejectedInput(
            f"colour frame {frame.index} declares {frame.width}x{frame.height} but holds a {size[0]}x{size[1]} image"
        )
