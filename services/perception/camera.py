"""Camera and depth helpers of a cycle: intrinsics from CameraInfo or the robot model, depth in
metres for a colour frame, the depth frame nearest a colour frame, the camera fitted to a
colour frame's size."""

from __future__ import annotations

import logging
from collections.abc import Iterable

import numpy as np

from common.errors import RejectedInput
from common.frames import decode_depth, depth_to_metres
from common.geometry import PinholeCamera
from common.messages import CameraInfo, ColorFrame, DepthFrame

log = logging.getLogger(__name__)


def depth_for_color(frame: DepthFrame, width: int, height: int) -> np.ndarray:
    """Depth in metres (NaN invalid) for a colour frame of ``width``×``height``; RejectedInput if it does not fit."""
    if not frame.aligned_to_color:
        raise RejectedInput(f"depth frame {frame.index} is not aligned to colour")
    if (frame.width, frame.height) != (width, height):
        raise RejectedInput(f"depth frame {frame.index} is {frame.width}x{frame.height}, colour is {width}x{height}")
    return depth_to_metres(decode_depth(frame), frame.depth_scale)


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
