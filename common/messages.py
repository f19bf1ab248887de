"""Wire schema of every RGS message (pydantic v2).

Each message has a literal ``kind`` and a ``schema`` version; on the wire (see
``common.codec``) it is one msgpack map with ``kind`` and ``schema`` at top level. Binary
fields are ``bytes`` (msgpack bin). Units are SI: metres, radians, nanosecond stamps.

Frames: the robot base frame follows REP-103 (x forward, y left, z up) with its origin at the
head's rotation centre. Angles follow ``common.geometry``: positive pitch turns the gaze DOWN.
"""

from __future__ import annotations

import math
import time
from typing import Annotated, Any, ClassVar, Literal

from pydantic import BaseModel, BeforeValidator, ConfigDict, Field, ValidationInfo, field_validator

# Bounds for hostile but valid messages: generous for real use (the largest of what the
# simulator, perception and the tests produce is far below each), small enough that no field
# can carry an absurd value or size. An out-of-bounds message fails validation, so the
# subscriber drops it with one line naming the field.
MAX_COORD_M = 1e3  # a 3-D point further than a kilometre from the head is no gaze target
MAX_PIXELS = 1e5  # pixel coordinates (boxes, 2-D points), beyond any image side allowed
MAX_SIDE = 8192  # image width and height
MAX_SHIFT_S = 10.0  # the longest gaze shift (a human one lasts well under a second)
MAX_AUDIO_S = 10.0  # the longest audio chunk
MAX_SAMPLE_RATE = 192_000
COMPRESSED_SLACK = 65_536  # headers and incompressible data: a compressed image may exceed its raw size a little
MAX_IMAGE_BYTES = MAX_SIDE * MAX_SIDE * 3 * 2 + COMPRESSED_SLACK

Name = Annotated[str, Field(max_length=128)]  # ids, sources, origins, joint and fault names
Label = Annotated[str, Field(max_length=256)]  # labels and short reasons
Text = Annotated[str, Field(max_length=4096)]  # one utterance, one reasoned answer
LongText = Annotated[str, Field(max_length=16_384)]  # a scene description, a window's transcript


def _cut(limit: int) -> BeforeValidator:
    """Cut an over-long string to ``limit`` characters instead of refusing the message."""
    return BeforeValidator(lambda v: v[:limit] if isinstance(v, str) else v)


# an e-stop is obeyed whatever its text: its reason and origin are cut, never a cause to drop it
StopReason = Annotated[str, _cut(256), Field(max_length=256)]
StopOrigin = Annotated[str, _cut(128), Field(max_length=128)]
Coord = Annotated[float, Field(ge=-MAX_COORD_M, le=MAX_COORD_M)]
MAX_SPEED_M_S = 50.0  # a followed target faster than this is no person
Speed = Annotated[float, Field(ge=-MAX_SPEED_M_S, le=MAX_SPEED_M_S)]
Pixel = Annotated[float, Field(ge=-MAX_PIXELS, le=MAX_PIXELS)]
Side = Annotated[int, Field(gt=0, le=MAX_SIDE)]

Vec2 = tuple[Pixel, Pixel]
Vec3 = tuple[Coord, Coord, Coord]
Box = tuple[Pixel, Pixel, Pixel, Pixel]  # x0, y0, x1, y1 in pixels
Matrix4 = tuple[
    tuple[Coord, Coord, Coord, Coord],
    tuple[Coord, Coord, Coord, Coord],
    tuple[Coord, Coord, Coord, Coord],
    tuple[Coord, Coord, Coord, Coord],
]
NonNegInt = Annotated[int, Field(ge=0)]


def _check_size(data: bytes | None, limit: int) -> bytes | None:
    if data is not None and len(data) > limit:
        raise ValueError(f"{len(data)} bytes, more than the {limit} its size allows")
    return data


def _side(info: ValidationInfo, name: str) -> int:
    """A width or height validated before the payload (0 when it failed: its own error says so)."""
    value = info.data.get(name)
    return value if isinstance(value, int) else 0


def now_ns() -> int:
    """Wall-clock stamp in nanoseconds (the stamp of every message)."""
    return time.time_ns()


class Message(BaseModel):
    """Base of every wire message. Subclasses set ``kind`` (a Literal) and SCHEMA."""

    model_config = ConfigDict(extra="forbid", populate_by_name=True, frozen=False)
    SCHEMA: ClassVar[int] = 1

    schema_version: int = Field(1, alias="schema", ge=1)
    stamp_ns: NonNegInt = Field(default_factory=now_ns)

    @field_validator("schema_version")
    @classmethod
    def _known_schema(cls, value: int) -> int:
        if value != cls.SCHEMA:
            raise ValueError(f"schema {value} is not supported by {cls.__name__} (expects {cls.SCHEMA})")
        return value


class _Finite(BaseModel):
    """Rejects NaN and infinity in every float field."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)


# --------------------------------------------------------------------------- poses


class EyePose(_Finite):
    """Coupled eye pose relative to the head, radians: R = Rz(yaw)·Ry(pitch)."""

    yaw: float = 0.0
    pitch: float = 0.0

    def as_tuple(self) -> Vec2:
        return (self.yaw, self.pitch)


class HeadPose(_Finite):
    """Head pose in the base frame, radians: R = Rz(yaw)·Ry(pitch)·Rx(roll)."""

    yaw: float = 0.0
    pitch: float = 0.0
    roll: float = 0.0

    def as_tuple(self) -> Vec3:
        return (self.yaw, self.pitch, self.roll)


# --------------------------------------------------------------------------- sensors


class ColorFrame(Message):
    """One colour image. ``encoding``: 'jpeg', 'png' (compressed) or 'rgb8'/'bgr8' (raw rows)."""

    kind: Literal["ColorFrame"] = "ColorFrame"
    index: NonNegInt
    width: Side
    height: Side
    encoding: Literal["jpeg", "png", "rgb8", "bgr8"]
    data: bytes

    @field_validator("data")
    @classmethod
    def _bounded_data(cls, data: bytes, info: ValidationInfo) -> bytes:
        raw = _side(info, "width") * _side(info, "height") * 3
        _check_size(data, raw if info.data.get("encoding") in ("rgb8", "bgr8") else 2 * raw + COMPRESSED_SLACK)
        return data


class DepthFrame(Message):
    """Depth image aligned to colour, metres = value·depth_scale, 0 = invalid. ``encoding``:
    'raw16' (little-endian uint16 rows) or 'png16' (the same values as a lossless 16-bit PNG)."""

    kind: Literal["DepthFrame"] = "DepthFrame"
    index: NonNegInt
    width: Side
    height: Side
    depth_scale: float = Field(gt=0, allow_inf_nan=False)
    aligned_to_color: bool = True
    encoding: Literal["raw16", "png16"] = "raw16"
    data: bytes

    @field_validator("data")
    @classmethod
    def _bounded_data(cls, data: bytes, info: ValidationInfo) -> bytes:
        raw = _side(info, "width") * _side(info, "height") * 2
        _check_size(data, raw if info.data.get("encoding", "raw16") == "raw16" else 2 * raw + COMPRESSED_SLACK)
        return data


class AudioChunk(Message):
    """Mono little-endian int16 PCM; ``stamp_ns`` is the time of the first sample."""

    kind: Literal["AudioChunk"] = "AudioChunk"
    index: NonNegInt
    sample_rate: int = Field(16000, gt=0, le=MAX_SAMPLE_RATE)
    channels: Literal[1] = 1
    data: bytes

    @field_validator("data")
    @classmethod
    def _bounded_data(cls, data: bytes, info: ValidationInfo) -> bytes:
        rate = info.data.get("sample_rate")
        _check_size(data, int((rate if isinstance(rate, int) else MAX_SAMPLE_RATE) * MAX_AUDIO_S) * 2)
        return data


class CameraInfo(Message):
    """Pinhole intrinsics (pixels) and the camera's pose T_base_cam (optical frame → base)."""

    kind: Literal["CameraInfo"] = "CameraInfo"
    width: Side
    height: Side
    fx: float = Field(gt=0, le=MAX_PIXELS, allow_inf_nan=False)
    fy: float = Field(gt=0, le=MAX_PIXELS, allow_inf_nan=False)
    cx: Pixel
    cy: Pixel
    distortion: list[float] = Field(default_factory=list, max_length=16)
    depth_scale: float = Field(0.001, gt=0, le=1.0)
    has_depth: bool = True
    T_base_cam: Matrix4
    source: Label = ""


# --------------------------------------------------------------------------- perception


class Candidate(_Finite):
    """One marked instance of the final frame of a cycle: a candidate gaze target.

    ``point_2d`` is the gaze point (face-box centre for people, box centre for objects);
    ``point_3d`` its anchor in the base frame, ``None`` when depth was missing there
    (``depth_valid`` False) — never a zero vector.
    """

    mark: int = Field(ge=1)
    category: Literal["person", "object"]
    track_id: Name
    label: Label = ""
    box: Box
    face_box: Box | None = None
    point_2d: Vec2
    point_3d: Vec3 | None = None
    depth_valid: bool = True
    confidence: float = Field(1.0, ge=0.0, le=1.0)


class SceneEvent(_Finite):
    """Something that happened during a cycle's window.

    ``type``: entered | left | waving | pointing | looking | speaking.
    ``target_mark`` is the mark pointed or looked at; ``text`` what was said.
    ``onset_s`` is seconds after the window start.
    """

    type: Literal["entered", "left", "waving", "pointing", "looking", "speaking"]
    actor: Name  # track id
    actor_mark: int | None = None
    target_mark: int | None = None
    target_track: Name | None = None
    text: Text | None = None
    onset_s: float = Field(0.0, ge=-3600.0, le=3600.0)
    confidence: float = Field(1.0, ge=0.0, le=1.0)


class SceneObservation(Message):
    """Perception's output for cycle t: T_t^{i,*} (``description`` + structured fields),
    the mark-annotated final frame I_t^{m,*,f} (``image``, JPEG) and the candidates."""

    kind: Literal["SceneObservation"] = "SceneObservation"
    cycle: NonNegInt
    window_start_ns: NonNegInt = 0
    window_end_ns: NonNegInt = 0
    description: LongText = ""
    candidates: list[Candidate] = Field(default_factory=list, max_length=256)
    events: list[SceneEvent] = Field(default_factory=list, max_length=1024)
    transcript: LongText = ""
    image_width: int = Field(0, ge=0, le=MAX_SIDE)
    image_height: int = Field(0, ge=0, le=MAX_SIDE)
    image: bytes | None = None  # after its width and height, which bound its size
    source: Label = ""
    frame_index: NonNegInt | None = None  # the colour frame the image and candidates are from (None: not said)
    # the colour frames the people models ran on in this window, in order, the final one included
    # (a replay that gives perception only these reproduces its sampling: ``rgs replay --frames sampled``)
    sampled_frames: list[NonNegInt] = Field(default_factory=list, max_length=4096)
    timings_ms: dict[Name, float] = Field(default_factory=dict, max_length=256)

    @field_validator("image")
    @classmethod
    def _bounded_image(cls, image: bytes | None, info: ValidationInfo) -> bytes | None:
        w, h = _side(info, "image_width"), _side(info, "image_height")
        return _check_size(image, 2 * w * h * 3 + COMPRESSED_SLACK if w and h else MAX_IMAGE_BYTES)

    def candidate(self, mark: int) -> Candidate | None:
        """The candidate with ``mark``, or None."""
        return next((c for c in self.candidates if c.mark == mark), None)


class TrackedPerson(_Finite):
    """One person in one sampled frame of ``PeopleTracks``.

    ``face_3d`` is the face centre in the base frame from depth, ``None`` when depth was missing
    there (never a zero vector). ``new``: the track has not been reported in a scene yet (first
    seen since the last scene). ``voice``: voice activity is open on the audio now; ``mouth`` the
    face's mouth openness (0 closed), ``mouth_moving`` whether it changed lately (the person may
    be the one speaking). ``waving``: a raised, open hand, when the models tell it.
    """

    track_id: Name
    box: Box
    face_box: Box | None = None
    face_2d: Vec2
    face_3d: Vec3 | None = None
    new: bool = False
    first_seen_ns: NonNegInt = 0
    confirmed: bool = True
    mouth: float | None = Field(None, ge=0.0, le=10.0)
    mouth_moving: bool = False
    voice: bool = False
    waving: bool | None = None
    score: float = Field(1.0, ge=0.0, le=1.0)


class PeopleTracks(Message):
    """Perception's people in one sampled frame (about 10 Hz), between the cycle's scenes: the
    fast path's input (the reflex, following a moving person). ``stamp_ns`` is the frame's sensor
    stamp; ``voice_since_ns`` the start of the voice segment open on the audio (None: silence)."""

    kind: Literal["PeopleTracks"] = "PeopleTracks"
    frame_index: NonNegInt
    cycle: NonNegInt = 0
    image_width: int = Field(0, ge=0, le=MAX_SIDE)
    image_height: int = Field(0, ge=0, le=MAX_SIDE)
    voice_since_ns: NonNegInt | None = None
    people: list[TrackedPerson] = Field(default_factory=list, max_length=256)


# --------------------------------------------------------------------------- reasoning

# reflex: an orienting target of the fast path on a salient onset (between cycles);
# pursuit: the person looked at, followed from the tracks as they move
Source = Literal["vlm", "rules", "hold", "reflex", "pursuit"]
BETWEEN_CYCLES = ("reflex", "pursuit")  # sources of the reflex layer's targets and shifts, not a cycle's decision
Regularity = Literal["H1", "H2", "H3", "H4", "idle", "persist", "none"]


class GazeTarget(Message):
    """T_t^{g,full} with u_t^{g,2d} and x_t^{g,3d}: the target chosen for cycle t.

    ``mark`` is None only when there was nothing to look at (source 'hold').
    """

    kind: Literal["GazeTarget"] = "GazeTarget"
    cycle: NonNegInt
    mark: int | None = None
    track_id: Name | None = None
    category: Literal["person", "object"] | None = None
    label: Label = ""
    regularity: Regularity = "none"
    box: Box | None = None
    point_2d: Vec2 | None = None
    point_3d: Vec3 | None = None
    source: Source = "rules"
    reason: Text = ""
    latency_s: float = Field(0.0, ge=0)
    # source 'pursuit': the followed point's velocity in the base frame, m/s (None: still)
    velocity_3d: tuple[Speed, Speed, Speed] | None = None

    @field_validator("point_3d")
    @classmethod
    def _finite(cls, value: Vec3 | None) -> Vec3 | None:
        if value is not None and not all(math.isfinite(v) for v in value):
            raise ValueError("point_3d must be finite")
        return value

    @property
    def is_cycle_decision(self) -> bool:
        """The reasoner's decision for its cycle (not a reflex or pursuit target between cycles)."""
        return self.source not in BETWEEN_CYCLES


MAX_HISTORY = 1024  # cycles of interaction history (the paper keeps 10)


class HistoryEntry(_Finite):
    """One past cycle in the interaction memory (text only)."""

    cycle: NonNegInt
    stamp_ns: NonNegInt = 0
    description: LongText = ""
    transcript: LongText = ""
    events: list[SceneEvent] = Field(default_factory=list, max_length=1024)
    target_mark: int | None = None
    target_track: Name | None = None
    target_label: Label = ""
    target_regularity: Regularity = "none"


class InteractionHistory(Message):
    """H_{t-1} = {T_{t-1}^{i,*}, I_{t-1}^{m,*,f}, T_{t-1}^{g,full}, T_{t-k:t-1}^{hist}}."""

    kind: Literal["InteractionHistory"] = "InteractionHistory"
    k: int = Field(10, ge=0, le=MAX_HISTORY)
    last_cycle: int | None = None
    previous_scene: SceneObservation | None = None
    previous_target: GazeTarget | None = None
    entries: list[HistoryEntry] = Field(default_factory=list, max_length=MAX_HISTORY)


# --------------------------------------------------------------------------- motion / actuation


class GazeShift(Message):
    """The motion for one gaze shift: joint-space increments (θ_final = θ + Δθ)."""

    kind: Literal["GazeShift"] = "GazeShift"
    cycle: NonNegInt = 0
    target_point: Vec3
    eye_start: EyePose
    head_start: HeadPose
    d_eye: EyePose
    d_head: HeadPose
    eye_final: EyePose
    head_final: HeadPose
    code: int | None = None
    code_probs: list[float] = Field(default_factory=list, max_length=4096)
    refined: bool = False
    clamped: list[Name] = Field(default_factory=list, max_length=64)
    rest_pose_assumed: bool = False
    duration_s: float | None = Field(None, gt=0, le=MAX_SHIFT_S)
    latency_s: float = Field(0.0, ge=0)
    # smooth pursuit of a moving target: the eyes follow target_point + target_velocity·t
    # (base frame, m/s) without a saccade, the head follows; False: a saccadic gaze shift
    pursuit: bool = False
    target_velocity: tuple[Speed, Speed, Speed] | None = None
    # the source of the target this shift answers ('reflex' / 'pursuit' between cycles; '' from older senders)
    source: Source | Literal[""] = ""


class JointState(Message):
    """Measured joint state of the head, radians; ``clamped`` names joints held at a limit.

    ``cycle`` is the cycle of the gaze shift the head executes or holds (modes shift and
    fixation); None otherwise, and from senders that predate the field."""

    kind: Literal["JointState"] = "JointState"
    cycle: NonNegInt | None = None
    eye: EyePose
    head: HeadPose
    torque_on: bool = False
    moving: bool = False
    mode: Literal["idle", "shift", "fixation", "hold", "rest", "estop", "fault"] = "idle"
    clamped: list[Name] = Field(default_factory=list, max_length=64)
    faults: list[Label] = Field(default_factory=list, max_length=256)
    backend: Name = ""


class EmergencyStop(Message):
    """Releases torque at once (``engage`` True) or clears the stop (``engage`` False)."""

    kind: Literal["EmergencyStop"] = "EmergencyStop"
    engage: bool = True
    reason: StopReason = ""
    origin: StopOrigin = ""


# --------------------------------------------------------------------------- health


class TopicHealth(_Finite):
    """One topic of a service, counted since it started; times are the service's wall clock (ns)."""

    received: NonNegInt = 0  # messages handed to the service
    published: NonNegInt = 0  # messages put (or replies given, for a queryable)
    bad: NonNegInt = 0  # payloads that did not decode or validate
    stale: NonNegInt = 0  # dropped: stamped too long ago
    future: NonNegInt = 0  # dropped: stamped ahead of the receiver's clock
    failed: NonNegInt = 0  # the service's handler raised
    last_in_ns: NonNegInt | None = None
    last_out_ns: NonNegInt | None = None


class Heartbeat(Message):
    """A service's health, put every ``period_s`` on ``rgs/<robot>/health/<service>/beat``.

    ``stalled`` holds the service's own findings (a handler running too long; an output it
    expects missing while its inputs keep arriving); empty while it makes progress.
    ``beat_age_s`` is 0 on a put; a reply to a GET says how long ago the last put was.
    """

    kind: Literal["Heartbeat"] = "Heartbeat"
    service: Name
    pid: NonNegInt
    host: Label = ""
    uptime_s: float = Field(ge=0)
    period_s: float = Field(gt=0)
    beat_age_s: float = Field(0.0, ge=0)
    topics: dict[Name, TopicHealth] = Field(default_factory=dict, max_length=256)
    notes: dict[Name, NonNegInt] = Field(default_factory=dict, max_length=256)
    last_error: Text = ""
    last_error_ns: NonNegInt | None = None
    last_input_ns: NonNegInt | None = None
    last_output_ns: NonNegInt | None = None
    stalled: list[Label] = Field(default_factory=list, max_length=64)


MESSAGE_TYPES: tuple[type[Message], ...] = (
    ColorFrame,
    DepthFrame,
    AudioChunk,
    CameraInfo,
    SceneObservation,
    InteractionHistory,
    GazeTarget,
    GazeShift,
    JointState,
    EmergencyStop,
    Heartbeat,
    PeopleTracks,
)
BY_KIND: dict[str, type[Message]] = {t.model_fields["kind"].default: t for t in MESSAGE_TYPES}


def kind_of(model: type[Message] | Message) -> str:
    """The literal ``kind`` of a message class or instance."""
    cls = model if isinstance(model, type) else type(model)
    return str(cls.model_fields["kind"].default)


def to_plain(message: Message) -> dict[str, Any]:
    """The message as a plain dict with wire names (``schema``), bytes kept as bytes."""
    return message.model_dump(by_alias=True, mode="python")
