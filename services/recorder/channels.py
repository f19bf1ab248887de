"""RGS messages as Foxglove channels: one table, used by the MCAP recorder and the live view.

Every sample under ``rgs/<robot>/**`` goes to two places:

* its **raw channel**, topic = the Zenoh key (``rgs/head/sensor/color``), message encoding the
  RGS wire encoding (``application/msgpack;rgs.ColorFrame/1``), schema the message's JSON Schema
  (``rgs.ColorFrame``, ``jsonschema``): the bytes as they were on the bus, so a replay is lossless;
* its **view channels**, in encodings Foxglove decodes (topics under ``/<robot>/``):

| RGS key | Foxglove topic | schema |
|---|---|---|
| sensor/color | ``/<robot>/color`` | ``foxglove.CompressedImage`` (raw rows are JPEG-encoded) |
| sensor/depth | ``/<robot>/depth`` | ``foxglove.RawImage`` (``16UC1``, png16 frames decoded; the depth scale in the JSON below) |
| sensor/audio | ``/<robot>/audio`` | ``foxglove.RawAudio`` (``pcm-s16``) |
| sensor/info | ``/<robot>/camera_info`` | ``foxglove.CameraCalibration`` |
| perception/scene | ``/<robot>/marked`` | ``foxglove.CompressedImage`` (the Set-of-Mark image) |
| perception/scene | ``/<robot>/scene`` | JSON: cycle, description, transcript, source, candidates, events |
| gaze/target | ``/<robot>/decision`` | JSON: cycle, mark, label, regularity, source, reason, point |
| gaze/shift | ``/<robot>/shift`` | JSON: cycle, code, start and final poses, clamped joints |
| joint/state | ``/<robot>/joints`` | JSON: the five joint angles (rad), mode, torque, moving |
| scene, target, shift | ``/<robot>/latency`` | JSON: stage, cycle, latency (s) and the stage's timings (ms) |
| memory/history | ``/<robot>/history`` | JSON: k, last cycle, entries |
| actuator/estop | ``/<robot>/estop`` | JSON: engage, reason, origin |
| joint/state, sensor/info | ``/tf`` | ``foxglove.FrameTransforms``: base→head, head→eyes, base→camera |
| joint/state, scene, target | ``/<robot>/scene_3d`` | ``foxglove.SceneUpdate``: head, eyes, gaze ray, target, candidates |

Frames: ``base`` (REP-103, origin at the head's rotation centre), ``head`` (rotated by the head
pose), ``eyes`` (at the eye offset in ``head``, rotated by the eye pose: the gaze ray is its +x
axis), ``camera`` (the optical frame, placed by T_base_cam). Every JSON channel carries a JSON
Schema, so Foxglove's plots and raw-message panels can read its fields.
"""

from __future__ import annotations

import json
import logging
import math
import threading
from collections.abc import Callable
from typing import Any

import numpy as np

from common.codec import encoding_of
from common.errors import RejectedInput
from common.frames import decode_depth
from common.geometry import eye_rotation, head_rotation
from common.keys import TOPICS, Keys
from common.messages import (
    AudioChunk,
    CameraInfo,
    ColorFrame,
    DepthFrame,
    EmergencyStop,
    GazeShift,
    GazeTarget,
    InteractionHistory,
    JointState,
    Message,
    SceneObservation,
    kind_of,
)

log = logging.getLogger(__name__)
RAW_ENCODING_PREFIX = "application/msgpack;rgs."
BASE, HEAD, EYES, CAMERA = "base", "head", "eyes", "camera"
TOPIC_OF_PATH = {path: name for name, path in TOPICS.items()}


def raw_topic_name(key: str, keys: Keys) -> str | None:
    """The RGS topic name (``color``, ``scene``...) of a key of ``keys``' robot, None if unknown."""
    prefix = keys.prefix + "/"
    return TOPIC_OF_PATH.get(key[len(prefix) :]) if key.startswith(prefix) else None


def is_raw_channel(message_encoding: str) -> bool:
    return message_encoding.startswith(RAW_ENCODING_PREFIX)


# --------------------------------------------------------------------------- JSON Schemas

_NUM = {"type": "number"}
_INT = {"type": "integer"}
_STR = {"type": "string"}
_NULLABLE_NUM = {"type": ["number", "null"]}
_POINT = {"type": ["array", "null"], "items": _NUM}


def _object(title: str, properties: dict[str, Any]) -> dict[str, Any]:
    return {
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": title,
        "type": "object",
        "properties": properties,
    }


SCHEMAS: dict[str, dict[str, Any]] = {
    "scene": _object(
        "rgs.view.Scene",
        {
            "cycle": _INT,
            "stamp_ns": _INT,
            "description": _STR,
            "transcript": _STR,
            "source": _STR,
            "frame_index": {"type": ["integer", "null"]},
            "candidates": {"type": "array", "items": {"type": "object"}},
            "events": {"type": "array", "items": {"type": "object"}},
        },
    ),
    "decision": _object(
        "rgs.view.Decision",
        {
            "cycle": _INT,
            "mark": {"type": ["integer", "null"]},
            "track_id": {"type": ["string", "null"]},
            "category": {"type": ["string", "null"]},
            "label": _STR,
            "regularity": _STR,
            "source": _STR,
            "reason": _STR,
            "point_2d": _POINT,
            "point_3d": _POINT,
            "latency_s": _NUM,
        },
    ),
    "shift": _object(
        "rgs.view.Shift",
        {
            "cycle": _INT,
            "code": {"type": ["integer", "null"]},
            "target_point": _POINT,
            "eye_start": {"type": "object"},
            "head_start": {"type": "object"},
            "eye_final": {"type": "object"},
            "head_final": {"type": "object"},
            "clamped": {"type": "array", "items": _STR},
            "refined": {"type": "boolean"},
            "duration_s": _NULLABLE_NUM,
            "latency_s": _NUM,
        },
    ),
    "joints": _object(
        "rgs.view.Joints",
        {
            "eye_yaw": _NUM,
            "eye_pitch": _NUM,
            "head_yaw": _NUM,
            "head_pitch": _NUM,
            "head_roll": _NUM,
            "gaze_yaw": _NUM,
            "mode": _STR,
            "torque_on": {"type": "boolean"},
            "moving": {"type": "boolean"},
            "backend": _STR,
        },
    ),
    "latency": _object(
        "rgs.view.Latency",
        {
            "stage": {"type": "string", "enum": ["perception", "reasoner", "motion"]},
            "cycle": _INT,
            "latency_s": _NULLABLE_NUM,
            "timings_ms": {"type": "object", "additionalProperties": _NUM},
        },
    ),
    "history": _object("rgs.view.History", {"k": _INT, "last_cycle": {"type": ["integer", "null"]}, "entries": _INT}),
    "estop": _object("rgs.view.EmergencyStop", {"engage": {"type": "boolean"}, "reason": _STR, "origin": _STR}),
    "depth_info": _object("rgs.view.DepthInfo", {"index": _INT, "depth_scale": _NUM}),
}


# --------------------------------------------------------------------------- geometry helpers


def quaternion(R: np.ndarray) -> tuple[float, float, float, float]:
    """(x, y, z, w) of a rotation matrix."""
    m = np.asarray(R, dtype=np.float64)
    tr = m[0, 0] + m[1, 1] + m[2, 2]
    if tr > 0:
        s = math.sqrt(tr + 1.0) * 2
        return ((m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s, 0.25 * s)
    i = int(np.argmax([m[0, 0], m[1, 1], m[2, 2]]))
    j, k = (i + 1) % 3, (i + 2) % 3
    s = math.sqrt(1.0 + m[i, i] - m[j, j] - m[k, k]) * 2
    q = [0.0, 0.0, 0.0, 0.0]
    q[i] = 0.25 * s
    q[j] = (m[j, i] + m[i, j]) / s
    q[k] = (m[k, i] + m[i, k]) / s
    q[3] = (m[k, j] - m[j, k]) / s
    return (q[0], q[1], q[2], q[3])


def _timestamp(stamp_ns: int) -> Any:
    from foxglove.messages import Timestamp

    return Timestamp(sec=stamp_ns // 1_000_000_000, nsec=stamp_ns % 1_000_000_000)


def _pose(position: Any = (0.0, 0.0, 0.0), R: np.ndarray | None = None) -> Any:
    from foxglove.messages import Pose, Quaternion, Vector3

    x, y, z, w = quaternion(np.eye(3) if R is None else R)
    return Pose(
        position=Vector3(x=float(position[0]), y=float(position[1]), z=float(position[2])),
        orientation=Quaternion(x=x, y=y, z=z, w=w),
    )


def _color(r: float, g: float, b: float, a: float = 1.0) -> Any:
    from foxglove.messages import Color

    return Color(r=r, g=g, b=b, a=a)


def _transform(stamp_ns: int, parent: str, child: str, t: Any, R: np.ndarray) -> Any:
    from foxglove.messages import FrameTransform, Quaternion, Vector3

    x, y, z, w = quaternion(R)
    return FrameTransform(
        timestamp=_timestamp(stamp_ns),
        parent_frame_id=parent,
        child_frame_id=child,
        translation=Vector3(x=float(t[0]), y=float(t[1]), z=float(t[2])),
        rotation=Quaternion(x=x, y=y, z=z, w=w),
    )


# --------------------------------------------------------------------------- the channel set


class FoxgloveChannels:
    """The raw and view channels of one robot in one ``foxglove.Context``.

    ``add(key, message, payload, log_time_ns)`` logs a sample to its raw channel and to its
    view channels; whatever sinks the context has (an MCAP writer, a WebSocket server) get
    them. Channels are created on first use (raw ones per key, view ones per topic). Thread-safe.
    ``counts`` holds how many samples were logged per key.
    """

    def __init__(self, context: Any, robot: str, eye_offset_m: Any = (0.0, 0.0, 0.0), scene_hz: float = 15.0):
        self.context = context
        self.keys = Keys(robot)
        self.robot = robot
        self.eye_offset = np.asarray(eye_offset_m, dtype=np.float64)
        self.scene_period_ns = int(1e9 / scene_hz) if scene_hz > 0 else 0
        self._lock = threading.Lock()
        self._raw: dict[str, Any] = {}
        self._view: dict[str, Any] = {}
        self._last_scene_3d_ns = 0
        self._info: CameraInfo | None = None
        self._scene: SceneObservation | None = None
        self._target: GazeTarget | None = None
        self._joints: JointState | None = None
        self.counts: dict[str, int] = {}
        self._handlers: dict[type[Message], Callable[[Any, int], None]] = {
            ColorFrame: self._color,
            DepthFrame: self._depth,
            AudioChunk: self._audio,
            CameraInfo: self._camera_info,
            SceneObservation: self._scene_msg,
            GazeTarget: self._decision,
            GazeShift: self._shift,
            JointState: self._joint_state,
            InteractionHistory: self._history,
            EmergencyStop: self._estop,
        }

    # ----------------------------------------------------------------- channels
    def topic(self, name: str) -> str:
        return f"/{self.robot}/{name}"

    def _raw_channel(self, key: str, message: Message) -> Any:
        channel = self._raw.get(key)
        if channel is None:
            from foxglove import Channel, Schema

            schema = type(message).model_json_schema(by_alias=True)
            schema["$id"] = f"rgs.{kind_of(message)}/{type(message).SCHEMA}"
            channel = Channel(
                key,
                message_encoding=encoding_of(message),
                schema=Schema(name=f"rgs.{kind_of(message)}", encoding="jsonschema", data=json.dumps(schema).encode()),
                context=self.context,
                metadata={"rgs_key": key, "rgs_kind": kind_of(message)},
            )
            self._raw[key] = channel
        return channel

    def _typed(self, name: str, cls_name: str) -> Any:
        channel = self._view.get(name)
        if channel is None:
            import foxglove.channels as fc

            topic = "/tf" if name == "tf" else self.topic(name)
            channel = getattr(fc, cls_name)(topic, context=self.context)
            self._view[name] = channel
        return channel

    def _json(self, name: str, schema: str | None = None) -> Any:
        channel = self._view.get(name)
        if channel is None:
            from foxglove import Channel

            channel = Channel(self.topic(name), schema=SCHEMAS[schema or name], context=self.context)
            self._view[name] = channel
        return channel

    # ----------------------------------------------------------------- entry
    def add(self, key: str, message: Message, payload: bytes, log_time_ns: int) -> None:
        with self._lock:
            self._raw_channel(key, message).log(payload, log_time=log_time_ns)
            self.counts[key] = self.counts.get(key, 0) + 1
            handler = self._handlers.get(type(message))
            if handler is not None:
                handler(message, log_time_ns)

    # ----------------------------------------------------------------- sensors
    def _color(self, msg: ColorFrame, t: int) -> None:
        from foxglove.messages import CompressedImage

        data, fmt = msg.data, msg.encoding
        if fmt in ("rgb8", "bgr8"):
            import cv2

            pixels = np.frombuffer(msg.data, np.uint8).reshape(msg.height, msg.width, 3)
            ok, jpeg = cv2.imencode(".jpg", pixels[:, :, ::-1] if fmt == "rgb8" else pixels)
            if not ok:
                log.warning("colour frame %d could not be JPEG-encoded for the view", msg.index)
                return
            data, fmt = jpeg.tobytes(), "jpeg"
        self._typed("color", "CompressedImageChannel").log(
            CompressedImage(timestamp=_timestamp(msg.stamp_ns), frame_id=CAMERA, data=data, format=fmt), log_time=t
        )

    def _depth(self, msg: DepthFrame, t: int) -> None:
        from foxglove.messages import RawImage

        data = msg.data
        if msg.encoding != "raw16":  # png16 from a board on a narrow link: the view shows the values
            try:
                data = decode_depth(msg).astype("<u2", copy=False).tobytes()
            except RejectedInput as exc:
                log.warning("depth frame not shown in the view: %s", exc)
                return
        self._typed("depth", "RawImageChannel").log(
            RawImage(
                timestamp=_timestamp(msg.stamp_ns),
                frame_id=CAMERA,
                width=msg.width,
                height=msg.height,
                encoding="16UC1",
                step=msg.width * 2,
                data=data,
            ),
            log_time=t,
        )
        self._json("depth_info").log({"index": msg.index, "depth_scale": msg.depth_scale}, log_time=t)

    def _audio(self, msg: AudioChunk, t: int) -> None:
        from foxglove.messages import RawAudio

        self._typed("audio", "RawAudioChannel").log(
            RawAudio(
                timestamp=_timestamp(msg.stamp_ns),
                data=msg.data,
                format="pcm-s16",
                sample_rate=msg.sample_rate,
                number_of_channels=msg.channels,
            ),
            log_time=t,
        )

    def _camera_info(self, msg: CameraInfo, t: int) -> None:
        from foxglove.messages import CameraCalibration, FrameTransforms

        self._info = msg
        d = list(msg.distortion)
        self._typed("camera_info", "CameraCalibrationChannel").log(
            CameraCalibration(
                timestamp=_timestamp(msg.stamp_ns),
                frame_id=CAMERA,
                width=msg.width,
                height=msg.height,
                distortion_model="plumb_bob" if len(d) in (0, 5) else "rational_polynomial",
                D=d or [0.0] * 5,
                K=[msg.fx, 0.0, msg.cx, 0.0, msg.fy, msg.cy, 0.0, 0.0, 1.0],
                R=[1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
                P=[msg.fx, 0.0, msg.cx, 0.0, 0.0, msg.fy, msg.cy, 0.0, 0.0, 0.0, 1.0, 0.0],
            ),
            log_time=t,
        )
        T = np.asarray(msg.T_base_cam, dtype=np.float64)
        self._typed("tf", "FrameTransformsChannel").log(
            FrameTransforms(transforms=[_transform(msg.stamp_ns, BASE, CAMERA, T[:3, 3], T[:3, :3])]), log_time=t
        )

    # ----------------------------------------------------------------- decisions
    def _scene_msg(self, msg: SceneObservation, t: int) -> None:
        from foxglove.messages import CompressedImage

        self._scene = msg
        if msg.image:
            self._typed("marked", "CompressedImageChannel").log(
                CompressedImage(timestamp=_timestamp(msg.stamp_ns), frame_id=CAMERA, data=msg.image, format="jpeg"),
                log_time=t,
            )
        self._json("scene").log(
            {
                "cycle": msg.cycle,
                "stamp_ns": msg.stamp_ns,
                "description": msg.description,
                "transcript": msg.transcript,
                "source": msg.source,
                "frame_index": msg.frame_index,
                "candidates": [c.model_dump(mode="json") for c in msg.candidates],
                "events": [e.model_dump(mode="json") for e in msg.events],
            },
            log_time=t,
        )
        self._json("latency").log(
            {"stage": "perception", "cycle": msg.cycle, "latency_s": None, "timings_ms": dict(msg.timings_ms)},
            log_time=t,
        )
        self._scene_3d(t, force=True)

    def _decision(self, msg: GazeTarget, t: int) -> None:
        self._target = msg
        self._json("decision").log(
            msg.model_dump(
                mode="json",
                include={
                    "cycle",
                    "mark",
                    "track_id",
                    "category",
                    "label",
                    "regularity",
                    "source",
                    "reason",
                    "point_2d",
                    "point_3d",
                    "latency_s",
                },
            ),
            log_time=t,
        )
        self._json("latency").log(
            {"stage": "reasoner", "cycle": msg.cycle, "latency_s": msg.latency_s, "timings_ms": {}}, log_time=t
        )
        self._scene_3d(t, force=True)

    def _shift(self, msg: GazeShift, t: int) -> None:
        self._json("shift").log(
            msg.model_dump(
                mode="json",
                include={
                    "cycle",
                    "code",
                    "target_point",
                    "eye_start",
                    "head_start",
                    "eye_final",
                    "head_final",
                    "clamped",
                    "refined",
                    "duration_s",
                    "latency_s",
                },
            ),
            log_time=t,
        )
        self._json("latency").log(
            {"stage": "motion", "cycle": msg.cycle, "latency_s": msg.latency_s, "timings_ms": {}}, log_time=t
        )

    def _history(self, msg: InteractionHistory, t: int) -> None:
        self._json("history").log({"k": msg.k, "last_cycle": msg.last_cycle, "entries": len(msg.entries)}, log_time=t)

    def _estop(self, msg: EmergencyStop, t: int) -> None:
        self._json("estop").log({"engage": msg.engage, "reason": msg.reason, "origin": msg.origin}, log_time=t)

    # ----------------------------------------------------------------- the head
    def _joint_state(self, msg: JointState, t: int) -> None:
        from foxglove.messages import FrameTransforms

        self._joints = msg
        self._json("joints").log(
            {
                "eye_yaw": msg.eye.yaw,
                "eye_pitch": msg.eye.pitch,
                "head_yaw": msg.head.yaw,
                "head_pitch": msg.head.pitch,
                "head_roll": msg.head.roll,
                "gaze_yaw": msg.eye.yaw + msg.head.yaw,
                "mode": msg.mode,
                "torque_on": msg.torque_on,
                "moving": msg.moving,
                "backend": msg.backend,
            },
            log_time=t,
        )
        if self.scene_period_ns and t - self._last_scene_3d_ns < self.scene_period_ns:
            return
        R_head = head_rotation(*msg.head.as_tuple())
        R_eye = eye_rotation(*msg.eye.as_tuple())
        self._typed("tf", "FrameTransformsChannel").log(
            FrameTransforms(
                transforms=[
                    _transform(msg.stamp_ns, BASE, HEAD, (0.0, 0.0, 0.0), R_head),
                    _transform(msg.stamp_ns, HEAD, EYES, self.eye_offset, R_eye),
                ]
            ),
            log_time=t,
        )
        self._scene_3d(t)

    def _scene_3d(self, t: int, force: bool = False) -> None:
        """The 3-D scene: head, eyes and gaze ray in their frames, target and candidates in base."""
        from foxglove.messages import (
            ArrowPrimitive,
            CubePrimitive,
            SceneEntity,
            SceneUpdate,
            SpherePrimitive,
            TextPrimitive,
            Vector3,
        )

        if not force and self.scene_period_ns and t - self._last_scene_3d_ns < self.scene_period_ns:
            return
        self._last_scene_3d_ns = t
        stamp = _timestamp(t)
        entities = [
            SceneEntity(
                timestamp=stamp,
                frame_id=HEAD,
                id="head",
                frame_locked=True,
                cubes=[
                    CubePrimitive(pose=_pose(), size=Vector3(x=0.12, y=0.16, z=0.14), color=_color(0.7, 0.7, 0.75, 0.6))
                ],
            ),
            SceneEntity(
                timestamp=stamp,
                frame_id=EYES,
                id="eyes",
                frame_locked=True,
                spheres=[
                    SpherePrimitive(
                        pose=_pose((0.0, side * 0.03, 0.0)),
                        size=Vector3(x=0.025, y=0.025, z=0.025),
                        color=_color(1.0, 1.0, 1.0),
                    )
                    for side in (-1.0, 1.0)
                ],
                arrows=[
                    ArrowPrimitive(
                        pose=_pose(),
                        shaft_length=self._gaze_length(),
                        shaft_diameter=0.006,
                        head_length=0.04,
                        head_diameter=0.02,
                        color=_color(1.0, 0.2, 0.1),
                    )
                ],
            ),
        ]
        target = self._target
        if target is not None and target.point_3d is not None:
            entities.append(
                SceneEntity(
                    timestamp=stamp,
                    frame_id=BASE,
                    id="target",
                    spheres=[
                        SpherePrimitive(
                            pose=_pose(target.point_3d),
                            size=Vector3(x=0.08, y=0.08, z=0.08),
                            color=_color(1.0, 0.1, 0.1, 0.8),
                        )
                    ],
                    texts=[
                        TextPrimitive(
                            pose=_pose((target.point_3d[0], target.point_3d[1], target.point_3d[2] + 0.1)),
                            billboard=True,
                            font_size=14.0,
                            scale_invariant=True,
                            color=_color(1.0, 0.2, 0.2),
                            text=f"gaze [{target.mark}] {target.label} ({target.source})",
                        )
                    ],
                )
            )
        scene = self._scene
        if scene is not None:
            located = [c for c in scene.candidates if c.point_3d is not None]
            entities.append(
                SceneEntity(
                    timestamp=stamp,
                    frame_id=BASE,
                    id="candidates",
                    spheres=[
                        SpherePrimitive(
                            pose=_pose(c.point_3d),
                            size=Vector3(x=0.05, y=0.05, z=0.05),
                            color=_color(0.2, 0.6, 1.0, 0.8) if c.category == "person" else _color(0.3, 0.9, 0.3, 0.8),
                        )
                        for c in located
                    ],
                    texts=[
                        TextPrimitive(
                            pose=_pose((c.point_3d[0], c.point_3d[1], c.point_3d[2] + 0.06)),  # type: ignore[index]
                            billboard=True,
                            font_size=12.0,
                            scale_invariant=True,
                            color=_color(1.0, 1.0, 1.0),
                            text=f"[{c.mark}] {c.label or c.track_id}",
                        )
                        for c in located
                    ],
                )
            )
        self._typed("scene_3d", "SceneUpdateChannel").log(SceneUpdate(entities=entities), log_time=t)

    def _gaze_length(self) -> float:
        """Length of the drawn gaze ray: to the target when there is one, else 1 m."""
        target = self._target
        if target is None or target.point_3d is None:
            return 1.0
        return float(max(0.1, np.linalg.norm(np.asarray(target.point_3d) - self.eye_offset)))
