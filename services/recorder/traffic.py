"""A robot's bus traffic at its real rates, for the recorder's benchmark and tests.

Colour (JPEG) and depth at ``fps``, 40 ms audio chunks, joint states at ``joint_hz``, and per
cycle a scene with its marked image and candidates, a gaze target and a gaze shift; sensor/info
answered as a queryable. ``publish`` counts what it put per key, so a recording can be checked
against it sample for sample.
"""

from __future__ import annotations

import math
import threading
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from common.messages import (
    AudioChunk,
    CameraInfo,
    Candidate,
    ColorFrame,
    DepthFrame,
    EyePose,
    GazeShift,
    GazeTarget,
    HeadPose,
    JointState,
    SceneObservation,
)


@dataclass
class Published:
    """Samples put per key, and the wall time the traffic took."""

    per_key: dict[str, int] = field(default_factory=dict)
    seconds: float = 0.0

    def add(self, key: str) -> None:
        self.per_key[key] = self.per_key.get(key, 0) + 1

    @property
    def total(self) -> int:
        return sum(self.per_key.values())


def camera_info(width: int = 640, height: int = 480) -> CameraInfo:
    T = ((0.0, 0.0, 1.0, 0.05), (-1.0, 0.0, 0.0, 0.0), (0.0, -1.0, 0.0, 0.08), (0.0, 0.0, 0.0, 1.0))
    return CameraInfo(
        width=width, height=height, fx=600.0, fy=600.0, cx=width / 2, cy=height / 2, T_base_cam=T, source="traffic"
    )


def _image(i: int, width: int, height: int) -> np.ndarray:
    """A picture that changes every frame (a moving square on a gradient), BGR."""
    img = np.empty((height, width, 3), np.uint8)
    img[:, :, 0] = np.linspace(40, 200, width, dtype=np.uint8)[None, :]
    img[:, :, 1] = np.linspace(60, 160, height, dtype=np.uint8)[:, None]
    img[:, :, 2] = 90
    x = int((i * 7) % max(1, width - 80))
    img[180:260, x : x + 80] = (20, 20, 230)
    return img


class Traffic:
    """Publishes one robot's traffic on an open Node (``publish`` blocks until done)."""

    def __init__(
        self,
        node: Any,
        fps: float = 15.0,
        frames_per_cycle: int = 15,
        joint_hz: float = 50.0,
        width: int = 640,
        height: int = 480,
    ):
        import cv2

        self.node = node
        self.fps, self.frames_per_cycle, self.joint_hz = fps, frames_per_cycle, joint_hz
        self.width, self.height = width, height
        self.info = camera_info(width, height)
        self.published = Published()
        self._pubs = {
            "color": node.publisher("color", ColorFrame),
            "depth": node.publisher("depth", DepthFrame),
            "audio": node.publisher("audio", AudioChunk),
            "scene": node.publisher("scene", SceneObservation),
            "target": node.publisher("target", GazeTarget),
            "shift": node.publisher("shift", GazeShift),
            "joint_state": node.publisher("joint_state", JointState),
        }
        node.queryable("info", lambda _query: self.info)
        self._jpegs = [cv2.imencode(".jpg", _image(i, width, height))[1].tobytes() for i in range(8)]
        depth = np.full((height, width), 1500, np.uint16)
        depth[180:260, 200:280] = 900
        self._depth = depth.astype("<u2").tobytes()

    def _put(self, topic: str, message: Any) -> None:
        self._pubs[topic].put(message)
        self.published.add(self.node.key(topic))

    def wait_for(self, subscribers_s: float = 10.0) -> bool:
        """Until every stream has a subscriber (the recorder has joined)."""
        return all(p.wait_for_subscribers(subscribers_s) for p in self._pubs.values())

    def publish(self, cycles: int, rate: float = 1.0, stop: threading.Event | None = None) -> Published:
        """``cycles`` cycles of traffic, paced at ``rate`` × real time."""
        period = 1.0 / self.fps
        frames = cycles * self.frames_per_cycle
        audio_per_frame = 1.0 / (0.04 * self.fps)
        joints_per_frame = self.joint_hz / self.fps
        audio_due = joints_due = 0.0
        audio_index = 0
        t0 = time.monotonic()
        for i in range(frames):
            if stop is not None and stop.is_set():
                break
            wait = t0 + i * period / rate - time.monotonic()
            if wait > 0:
                time.sleep(wait)
            stamp = time.time_ns()
            self._put(
                "color",
                ColorFrame(
                    stamp_ns=stamp,
                    index=i,
                    width=self.width,
                    height=self.height,
                    encoding="jpeg",
                    data=self._jpegs[i % len(self._jpegs)],
                ),
            )
            self._put(
                "depth",
                DepthFrame(
                    stamp_ns=stamp, index=i, width=self.width, height=self.height, depth_scale=0.001, data=self._depth
                ),
            )
            audio_due += audio_per_frame
            while audio_due >= 1.0:
                audio_due -= 1.0
                self._put("audio", AudioChunk(stamp_ns=stamp, index=audio_index, data=bytes(1280)))
                audio_index += 1
            joints_due += joints_per_frame
            while joints_due >= 1.0:
                joints_due -= 1.0
                phase = math.sin(i / 20.0)
                self._put(
                    "joint_state",
                    JointState(
                        eye=EyePose(yaw=0.2 * phase, pitch=0.05), head=HeadPose(yaw=0.3 * phase), backend="traffic"
                    ),
                )
            if (i + 1) % self.frames_per_cycle == 0:
                self._cycle((i + 1) // self.frames_per_cycle - 1, i)
        self.published.seconds = time.monotonic() - t0
        return self.published

    def _cycle(self, cycle: int, frame: int) -> None:
        candidates = [
            Candidate(
                mark=1,
                category="person",
                track_id="p1",
                label="person",
                box=(200.0, 100.0, 300.0, 400.0),
                point_2d=(250.0, 150.0),
                point_3d=(1.2, 0.3, 0.1),
            ),
            Candidate(
                mark=2,
                category="object",
                track_id="o1",
                label="red cup",
                box=(400.0, 300.0, 460.0, 360.0),
                point_2d=(430.0, 330.0),
                point_3d=(0.6, -0.1, -0.25),
            ),
        ]
        chosen = candidates[cycle % 2]
        self._put(
            "scene",
            SceneObservation(
                cycle=cycle,
                description=f"cycle {cycle}: a person and a red cup",
                candidates=candidates,
                image=self._jpegs[cycle % len(self._jpegs)],
                image_width=self.width,
                image_height=self.height,
                source="traffic",
                frame_index=frame,
                timings_ms={"window_to_scene": 12.0},
            ),
        )
        self._put(
            "target",
            GazeTarget(
                cycle=cycle,
                mark=chosen.mark,
                track_id=chosen.track_id,
                category=chosen.category,
                label=chosen.label,
                regularity="H1",
                point_2d=chosen.point_2d,
                point_3d=chosen.point_3d,
                source="rules",
                reason="the traffic alternates",
                latency_s=0.01,
            ),
        )
        self._put(
            "shift",
            GazeShift(
                cycle=cycle,
                target_point=chosen.point_3d,  # type: ignore[arg-type]
                eye_start=EyePose(),
                head_start=HeadPose(),
                d_eye=EyePose(yaw=0.1),
                d_head=HeadPose(yaw=0.2),
                eye_final=EyePose(yaw=0.1),
                head_final=HeadPose(yaw=0.2),
                code=1,
                latency_s=0.02,
            ),
        )
