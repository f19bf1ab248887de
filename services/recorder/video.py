"""The annotated video of a recorded session (``demo.mp4``), from what an MCAP recording holds.

Each video frame shows the marked frame of the cycle in progress with the chosen target circled
and named, and below it the head's and the eyes' yaw and pitch over time up to that moment.
Written with OpenCV's ``VideoWriter`` (``mp4v``), read back to check it plays.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from common.codec import decode
from common.errors import ConfigError, DecodeError
from common.messages import GazeTarget, JointState, SceneObservation
from services.recorder import mcap_file
from services.recorder.replay import topic_of_key

PLOT_H = 160
SERIES = (  # name, colour (BGR), value of a JointState, in degrees
    ("head yaw", (255, 160, 40), lambda j: j.head.yaw),
    ("eye yaw", (40, 200, 255), lambda j: j.eye.yaw),
    ("head pitch", (200, 80, 200), lambda j: j.head.pitch),
    ("eye pitch", (80, 220, 80), lambda j: j.eye.pitch),
)


def _load(
    path: str | Path,
) -> tuple[list[tuple[int, SceneObservation]], dict[int, GazeTarget], list[tuple[int, JointState]]]:
    wanted = ("scene", "target", "joint_state")
    keys = {c["topic"] for c in mcap_file.channels(path) if topic_of_key(c["topic"]) in wanted}
    scenes, targets, joints = [], {}, []
    for sample in mcap_file.raw_samples(path, keys):
        try:
            message = decode(sample.payload, None, sample.key)
        except DecodeError:
            continue
        if isinstance(message, SceneObservation) and message.image:
            scenes.append((sample.log_time_ns, message))
        elif isinstance(message, GazeTarget):
            targets[message.cycle] = message
        elif isinstance(message, JointState):
            joints.append((sample.log_time_ns, message))
    return scenes, targets, joints


def _annotate(image: np.ndarray, scene: SceneObservation, target: GazeTarget | None) -> np.ndarray:
    import cv2

    out = image.copy()
    text = f"cycle {scene.cycle}"
    if target is not None:
        if target.point_2d is not None and scene.image_width:
            sx, sy = out.shape[1] / scene.image_width, out.shape[0] / max(1, scene.image_height)
            u, v = int(round(target.point_2d[0] * sx)), int(round(target.point_2d[1] * sy))
            cv2.circle(out, (u, v), 28, (0, 0, 255), 3)
        text += f"  gaze: [{target.mark}] {target.label or target.track_id or 'hold'} ({target.source})"
    cv2.rectangle(out, (0, out.shape[0] - 30), (out.shape[1], out.shape[0]), (0, 0, 0), -1)
    cv2.putText(out, text, (10, out.shape[0] - 9), cv2.FONT_HERSHEY_SIMPLEX, 0.55, (255, 255, 255), 1, cv2.LINE_AA)
    return out


def _plot(width: int, joints: list[tuple[int, JointState]], t0: int, t1: int, now: int) -> np.ndarray:
    import cv2

    panel = np.full((PLOT_H, width, 3), 24, np.uint8)
    span = max(1, t1 - t0)
    lim = 45.0  # degrees shown, ±
    mid = PLOT_H // 2
    cv2.line(panel, (0, mid), (width, mid), (70, 70, 70), 1)
    shown = [(t, j) for t, j in joints if t <= now]
    for row, (name, colour, value) in enumerate(SERIES):
        pts = [
            (
                int((t - t0) / span * (width - 1)),
                int(mid - max(-lim, min(lim, math.degrees(value(j)))) / lim * (mid - 4)),
            )
            for t, j in shown
        ]
        if len(pts) > 1:
            cv2.polylines(panel, [np.asarray(pts, np.int32)], False, colour, 1, cv2.LINE_AA)
        cv2.putText(panel, name, (8 + 110 * row, 14), cv2.FONT_HERSHEY_SIMPLEX, 0.42, colour, 1, cv2.LINE_AA)
    cv2.putText(
        panel, f"+/-{lim:.0f} deg", (width - 80, PLOT_H - 6), cv2.FONT_HERSHEY_SIMPLEX, 0.38, (160, 160, 160), 1
    )
    x = int((now - t0) / span * (width - 1))
    cv2.line(panel, (x, 0), (x, PLOT_H), (110, 110, 110), 1)
    return panel


def write_demo_video(path: str | Path, out: str | Path, fps: float = 10.0) -> dict[str, Any]:
    """Write the annotated video of recording ``path`` to ``out`` (mp4v); its frame count and size.

    ConfigError when the recording has no marked image or the video cannot be written or read back.
    """
    import cv2

    scenes, targets, joints = _load(path)
    if not scenes:
        raise ConfigError(f"{path} holds no scene with a marked image: nothing to draw")
    images = []
    for t, scene in scenes:
        img = cv2.imdecode(np.frombuffer(scene.image or b"", np.uint8), cv2.IMREAD_COLOR)
        if img is not None:
            images.append((t, _annotate(img, scene, targets.get(scene.cycle))))
    if not images:
        raise ConfigError(f"{path}: no marked image decodes")
    height, width = images[0][1].shape[:2]
    t0 = min([images[0][0], *(t for t, _ in joints[:1])])
    t1 = max([images[-1][0], *(t for t, _ in joints[-1:])]) + int(1e9 / fps)
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    writer = cv2.VideoWriter(str(out), cv2.VideoWriter_fourcc(*"mp4v"), fps, (width, height + PLOT_H))
    if not writer.isOpened():
        raise ConfigError(f"cannot write the video {out}")
    frames, i = 0, 0
    step = int(1e9 / fps)
    try:
        for now in range(t0, t1, step):
            while i + 1 < len(images) and images[i + 1][0] <= now:
                i += 1
            frame = images[i][1]
            if frame.shape[:2] != (height, width):
                frame = cv2.resize(frame, (width, height))
            writer.write(np.vstack([frame, _plot(width, joints, t0, t1, now)]))
            frames += 1
    finally:
        writer.release()
    check = cv2.VideoCapture(str(out))
    try:
        readable = 0
        while check.read()[0]:
            readable += 1
    finally:
        check.release()
    if readable != frames:
        raise ConfigError(f"{out}: wrote {frames} frames but {readable} read back")
    return {"out": str(out), "frames": frames, "fps": fps, "width": width, "height": height + PLOT_H}
