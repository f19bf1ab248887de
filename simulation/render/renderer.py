"""Sensor-level scenario renderer: colour, depth and audio streams from a scenario file.

What it shows: people (the astronaut photo, suit colour and mirroring vary per person) at
their ``head`` positions, facing the camera, walking in from the side on ``enter`` and out on
``leave``; objects standing upright on a wooden table, named by colour and kind; speech by
espeak-ng for ``speak`` events with the speaker's mouth opening with the loudness of the
speech; on ``look`` the head turns inside the photo towards the target (a 3-D rotation of
the photo's own face mesh, ``render/head.py``; yaw up to 50°, pitch up to 40°) while the body
keeps facing the camera; on ``point`` an arm of adult proportions in the suit's photo texture
with a pointing hand rises from the shoulder towards the target; on ``wave`` a raised
forearm with an open hand swings at 2 Hz. Depth is exact per pixel (planes) plus noise
growing with Z² and holes.

What it cannot show: eyes turning without the head; head turns past ~50° (no profile views);
arms from a photograph (they are drawn, textured with a photo patch); bodies are flat; there
is no lighting or shadow; one person photo is reused (recoloured / mirrored).

Deterministic: the same scenario, camera, settings and seed give the same bytes; any frame
can be rendered on its own (``frame(index)``).
"""

from __future__ import annotations

import logging
import math
from collections import OrderedDict
from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from common.audio import BUS_RATE, float_to_int16
from common.scenario import Scenario
from simulation.render.assets import Sprite, object_sprite, person_sprite
from simulation.render.head import angles_of, turn_head
from simulation.render.scene import Billboard, Canvas, RenderCamera, background, draw_billboard, draw_capsule
from simulation.render.voice import envelope, pink_noise, synthesize

log = logging.getLogger(__name__)
UP = np.array([0.0, 0.0, 1.0])
WALL_CLEARANCE_M = (
    0.6  # the back wall stands at least this far behind the farthest head (the table reaches 0.35 m past it)
)
UPPER_ARM_M, FOREARM_M = 0.29, 0.25  # shoulder-elbow, elbow-wrist of an adult


class RenderSettings(BaseModel):
    """Renderer options (metres, seconds, dB relative to full scale)."""

    model_config = ConfigDict(extra="forbid")
    width: int = Field(640, gt=0)
    height: int = Field(480, gt=0)
    fps: float = Field(15.0, gt=0)
    seed: int = 0
    depth_noise_m: float = Field(0.002, ge=0)  # σ of depth noise at 1 m; grows with Z²
    depth_holes: float = Field(0.01, ge=0, le=1)  # fraction of pixels with invalid (0) depth
    color_noise: float = Field(2.0, ge=0)  # σ of colour noise, 0..255 scale
    room_noise_dbfs: float = -50.0  # RMS of the pink room noise
    speech_dbfs: float = -20.0  # RMS of speech heard from 1 m
    speech_onset_s: float = Field(0.2, ge=0)  # speech starts this long after its cycle starts
    voice: str = "en-us"
    speed_wpm: int = Field(165, gt=0)
    walk_s: float = Field(0.6, ge=0)
    turn_s: float = Field(0.3, ge=0)
    max_turn_deg: float = 50.0  # head yaw limit on look
    max_tilt_deg: float = 40.0  # head pitch limit on look
    wall_x: float = 3.0  # the back wall, moved back to stand behind the farthest person (see WALL_CLEARANCE_M)
    floor_z: float = -1.0
    table_z: float | None = None  # default: the base of the lowest object, else -0.30
    cache_dir: str | None = None


@dataclass
class SpeechSpan:
    """One rendered utterance; times in seconds from the scenario start."""

    actor: str
    text: str
    start_s: float
    end_s: float
    envelope: np.ndarray  # mouth opening per 20 ms

    def openness(self, t: float) -> float:
        if not self.start_s <= t < self.end_s:
            return 0.0
        return float(self.envelope[min(int((t - self.start_s) / 0.02), len(self.envelope) - 1)])


@dataclass
class RenderedFrame:
    """One time step: RGB colour, uint16 depth (0 = invalid) and instance labels."""

    index: int
    t_s: float
    color: np.ndarray  # (H, W, 3) uint8 RGB
    depth: np.ndarray  # (H, W) uint16, metres = value · depth_scale
    labels: np.ndarray  # (H, W) int16 index into ``label_ids``
    label_ids: list[str]
    depth_scale: float


def _ease(x: float) -> float:
    x = min(max(x, 0.0), 1.0)
    return x * x * (3 - 2 * x)


def _unit(v: np.ndarray) -> np.ndarray:
    n = float(np.linalg.norm(v))
    return v / n if n > 1e-9 else v


def _horizontal(v: np.ndarray) -> np.ndarray:
    return _unit(np.array([v[0], v[1], 0.0]))


def open_mouth(sprite: Sprite, openness: float) -> np.ndarray:
    """The sprite's pixels with the jaw lowered and a dark mouth gap of ``openness`` (0..1)."""
    import cv2

    if sprite.mouth_px is None or openness < 0.03:
        return sprite.rgb
    rgb = sprite.rgb.copy()
    mx, my = sprite.mouth_px
    mw = sprite.mouth_width_px
    gap = openness * 0.45 * mw
    y0, y1 = int(my - 2), int(min(my + 1.4 * mw, rgb.shape[0]))
    x0, x1 = int(max(mx - 0.9 * mw, 0)), int(min(mx + 0.9 * mw, rgb.shape[1]))
    yy, xx = np.mgrid[y0:y1, x0:x1].astype(np.float32)
    fall = np.clip(1 - np.abs(xx - mx) / (0.9 * mw), 0, 1) ** 0.5 * np.clip(1 - (yy - my) / (1.4 * mw), 0, 1) ** 0.5
    rgb[y0:y1, x0:x1] = cv2.remap(sprite.rgb, xx, yy - gap * fall, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    mask = np.zeros(rgb.shape[:2], np.float32)
    cv2.ellipse(mask, (int(mx), int(my + gap / 2)), (int(0.36 * mw), max(int(gap / 2), 1)), 0, 0, 360, 1.0, -1)
    mask = cv2.GaussianBlur(mask, (3, 3), 0)[..., None]
    return (rgb * (1 - mask) + np.array([70, 25, 30]) * mask).astype(np.uint8)


class ScenarioRenderer:
    """Renders a Scenario through a robot camera; see the module docstring for what it shows."""

    def __init__(self, scenario: Scenario, camera: RenderCamera | None = None, settings: RenderSettings | None = None):
        from common.robot import load_robot

        self.scenario = scenario
        self.settings = settings or RenderSettings()
        s = self.settings
        self.camera = camera or RenderCamera.from_robot(load_robot("head"), s.width, s.height)
        self.duration_s = scenario.cycles * scenario.cycle_s
        self.n_frames = int(math.floor(self.duration_s * s.fps + 1e-9))
        self._heights: dict[str, float] = {}
        self.table_z = s.table_z if s.table_z is not None else self._default_table_z()
        self.label_ids = ["background", "table", *[p.id for p in scenario.people], *[o.id for o in scenario.objects]]
        self._label = {name: i for i, name in enumerate(self.label_ids)}
        self._background: Canvas | None = None
        self._audio: np.ndarray | None = None
        self._speech: list[SpeechSpan] | None = None
        self._turned: OrderedDict[tuple[int, int, int], tuple[np.ndarray, np.ndarray]] = OrderedDict()

    # ------------------------------------------------------------------ scene layout
    def _default_table_z(self) -> float:
        if not self.scenario.objects:
            return -0.30
        return min(o.position[2] - self._object_height(o) / 2 for o in self.scenario.objects)

    def _object_height(self, obj) -> float:  # noqa: ANN001 - a ScenarioObject
        if obj.id not in self._heights:
            sprite = object_sprite(obj.label, obj.color, obj.size_m)
            self._heights[obj.id] = sprite.size_px[1] * sprite.metres_per_px
        return self._heights[obj.id]

    def object_position(self, obj) -> np.ndarray:  # noqa: ANN001 - a ScenarioObject
        """Where an object is drawn: at its x, y, standing on the table (its centre half its
        height above ``table_z``), whatever the z of its scenario position."""
        x, y, _ = obj.position
        return np.array([x, y, self.table_z + self._object_height(obj) / 2], dtype=np.float64)

    def target_position(self, entity_id: str, t: float = 0.0) -> np.ndarray:
        """What a look or point aims at: a person's face centre (where they are at ``t``) or an
        object's drawn centre."""
        obj = next((o for o in self.scenario.objects if o.id == entity_id), None)
        if obj is not None:
            return self.object_position(obj)
        return np.asarray(self.scenario.head_at(entity_id, t), dtype=np.float64)

    @property
    def camera_position(self) -> np.ndarray:
        return self.camera.T_base_cam[:3, 3]

    @property
    def wall_x(self) -> float:
        """The back wall: ``RenderSettings.wall_x``, or farther when a person stands beyond it
        (a person behind the wall would be drawn nowhere, never seen by any camera)."""
        farthest = max((h[0] for p in self.scenario.people for h in self.scenario.head_positions(p.id)), default=0.0)
        return max(self.settings.wall_x, farthest + WALL_CLEARANCE_M)

    def static_background(self) -> Canvas:
        if self._background is None:
            xs = [o.position[0] for o in self.scenario.objects] or [0.6]
            behind = [h[0] + 0.35 for p in self.scenario.people for h in self.scenario.head_positions(p.id)]
            table_x = (max(0.15, min(xs) - 0.35), max([x + 0.45 for x in xs] + behind))
            self._background = background(self.camera, self.table_z, table_x, 0.9, self.wall_x, self.settings.floor_z)
        return self._background

    # ------------------------------------------------------------------ audio
    @property
    def speech(self) -> list[SpeechSpan]:
        """The utterances with their times (the ground truth of voice activity)."""
        if self._speech is None:
            self._render_audio()
        return self._speech  # type: ignore[return-value]

    @property
    def audio(self) -> np.ndarray:
        """The whole 16 kHz mono int16 track of the scenario (room noise + speech)."""
        if self._audio is None:
            self._render_audio()
        return self._audio  # type: ignore[return-value]

    def audio_between(self, t0: float, t1: float) -> np.ndarray:
        a, b = int(round(t0 * BUS_RATE)), int(round(t1 * BUS_RATE))
        return self.audio[max(a, 0) : max(b, 0)]

    def _render_audio(self) -> None:
        s, sc = self.settings, self.scenario
        n = int(round(self.duration_s * BUS_RATE))
        rng = np.random.default_rng([s.seed, 7])
        track = pink_noise(n, 10 ** (s.room_noise_dbfs / 20), rng)
        spans: list[SpeechSpan] = []
        for ev in (e for e in sc.events if e.action == "speak"):
            who = [p.id for p in sc.people].index(ev.actor)
            if not sc.present(ev.actor, ev.cycle):
                log.warning("scenario %s: %s speaks at cycle %d while absent", sc.name, ev.actor, ev.cycle)
            pcm = synthesize(ev.text or "", s.voice, 38 + 14 * (who % 4), s.speed_wpm, s.cache_dir)
            x = pcm.astype(np.float64) / 32768.0
            rms = float(np.sqrt(np.mean(x[np.abs(x) > 0.01] ** 2))) if np.any(np.abs(x) > 0.01) else 1.0
            start = ev.cycle * sc.cycle_s + s.speech_onset_s
            dist = max(float(np.linalg.norm(np.asarray(sc.head_at(ev.actor, start)) - self.camera_position)), 0.3)
            a = int(round(start * BUS_RATE))
            seg = x[: max(0, n - a)] * (10 ** (s.speech_dbfs / 20) / rms / dist)
            track[a : a + len(seg)] += seg
            spans.append(SpeechSpan(ev.actor, ev.text or "", start, start + len(pcm) / BUS_RATE, envelope(pcm)))
        self._audio = float_to_int16(track)
        self._speech = spans

    # ------------------------------------------------------------------ people
    def _presence_offset(self, pid: str, t: float) -> float | None:
        """Sideways walking offset (m) at ``t``, or None when the person is not in view."""
        sc, walk = self.scenario, self.settings.walk_s
        start, end = sc.presence(pid)
        t_in, t_out = start * sc.cycle_s, end * sc.cycle_s
        if not t_in <= t < t_out:
            return None
        off = 0.0
        if start > 0 and walk > 0:
            off = max(off, 1.0 - _ease((t - t_in) / walk))
        if end < sc.cycles and walk > 0:
            off = max(off, 1.0 - _ease((t_out - t) / walk))
        return 1.1 * off

    def _active(self, pid: str, action: str, t: float):  # noqa: ANN202 - (event, seconds since start) | None
        cs = self.scenario.cycle_s
        for ev in self.scenario.events:
            if ev.actor == pid and ev.action == action and ev.cycle * cs <= t < (ev.cycle + ev.duration) * cs:
                return ev, t - ev.cycle * cs, (ev.cycle + ev.duration) * cs - t
        return None

    def _head_turn(self, head: np.ndarray, board: Billboard, pid: str, t: float) -> tuple[float, float]:
        """(yaw, pitch) radians of the head in its photo's view frame: 0 faces the camera; on
        ``look`` it turns towards the target (yaw within ``max_turn_deg``, pitch within
        ``max_tilt_deg``), easing in and out over ``turn_s``."""
        look = self._active(pid, "look", t)
        if look is None:
            return 0.0, 0.0
        ev, since, left = look
        away = _unit(head - self.camera_position)  # view z: from the camera through the face
        right = _unit(board.right - float(board.right @ away) * away)
        down = np.cross(away, right)
        d = _unit(self.target_position(ev.target, t) - head)
        yaw, pitch = angles_of(np.array([d @ right, d @ down, d @ away]))
        s, turn = self.settings, self.settings.turn_s
        progress = min(_ease(since / turn), _ease(left / turn)) if turn else 1.0
        yaw = max(-math.radians(s.max_turn_deg), min(math.radians(s.max_turn_deg), yaw))
        pitch = max(-math.radians(s.max_tilt_deg), min(math.radians(s.max_tilt_deg), pitch))
        return yaw * progress, pitch * progress

    def _face_pixels(
        self, variant: int, sprite: Sprite, openness: float, yaw: float, pitch: float
    ) -> tuple[np.ndarray, np.ndarray | None]:
        """The person photo (RGB, and alpha when it changed) with the mouth open by
        ``openness`` and the head turned (the head's outline turns with it)."""
        rgb = open_mouth(sprite, openness)
        if sprite.mesh is None or (abs(yaw) < 1e-3 and abs(pitch) < 1e-3):
            return rgb, None
        key = (variant, round(math.degrees(yaw) * 2), round(math.degrees(pitch) * 2))  # 0.5° steps
        if rgb is sprite.rgb and key in self._turned:
            self._turned.move_to_end(key)
            return self._turned[key]
        rgba = np.dstack([rgb, np.round(sprite.alpha * 255).astype(np.uint8)])
        turned = turn_head(rgba, sprite.mesh, math.radians(key[1] / 2), math.radians(key[2] / 2))
        out = (np.ascontiguousarray(turned[..., :3]), turned[..., 3].astype(np.float32) / 255.0)
        if rgb is sprite.rgb:  # a closed mouth: the turned photo can be reused
            self._turned[key] = out
            while len(self._turned) > 24:
                self._turned.popitem(last=False)
        return out

    def _draw_person(self, canvas: Canvas, index: int, t: float) -> None:
        person = self.scenario.people[index]
        offset = self._presence_offset(person.id, t)
        if offset is None:
            return
        head = np.asarray(self.scenario.head_at(person.id, t), dtype=np.float64)
        side = 1.0 if head[1] >= 0 else -1.0
        head = head + np.array([0.0, side * offset, 0.0])
        variant = index
        if person.appearance and person.appearance.rsplit("-", 1)[-1].isdigit():
            variant = int(person.appearance.rsplit("-", 1)[-1])
        sprite = person_sprite(variant)
        normal = _horizontal(self.camera_position - head)  # the body faces the camera
        board = Billboard(sprite, head, np.cross(UP, normal))
        label = self._label[person.id]
        openness = max((sp.openness(t) for sp in self.speech if sp.actor == person.id), default=0.0)
        yaw, pitch = self._head_turn(head, board, person.id, t)
        rgb, alpha = self._face_pixels(variant, sprite, openness, yaw, pitch)
        draw_billboard(canvas, self.camera, board, label, rgb, alpha)
        self._draw_arms(canvas, person.id, board, normal, label, t)

    def _shoulder(self, board: Billboard, normal: np.ndarray, which: str) -> np.ndarray:
        return board.point(board.sprite.shoulders_px[which]) + 0.05 * normal

    def _draw_arms(self, canvas: Canvas, pid: str, board: Billboard, normal: np.ndarray, label: int, t: float) -> None:
        sprite, turn = board.sprite, max(self.settings.turn_s, 1e-6)
        point = self._active(pid, "point", t)
        if point is not None:
            ev, since, left = point
            target = self.target_position(ev.target, t)
            head_u = self.camera.project(board.origin)[0]
            which = "image_left" if self.camera.project(target)[0] < head_u else "image_right"
            shoulder = self._shoulder(board, normal, which)
            p = min(_ease(since / turn), _ease(left / turn))
            direction = _unit((1 - p) * np.array([0.0, 0.0, -1.0]) + p * _unit(target - shoulder))
            elbow, wrist = shoulder + UPPER_ARM_M * direction, shoulder + (UPPER_ARM_M + FOREARM_M) * direction
            self._limb(canvas, shoulder, elbow, wrist, sprite, label)
            self._pointing_hand(canvas, wrist, direction, board.right, sprite, label)
        wave = self._active(pid, "wave", t)
        if wave is not None:  # elbow out and down beside the body, forearm up: the hand at head height, swinging
            _, since, _ = wave
            outer = -1.0 if self.camera.project(board.origin)[0] < self.camera.width / 2 else 1.0
            for side in (outer, -outer):  # the outer arm, unless its hand would leave the image
                which = "image_left" if side < 0 else "image_right"
                shoulder = self._shoulder(board, normal, which)
                out = side * board.right
                elbow = shoulder + UPPER_ARM_M * _unit(0.75 * out - 0.65 * UP)
                u = self.camera.project(elbow + (FOREARM_M + 0.1) * _unit(UP + 0.45 * out))[0]
                if 0 <= u < self.camera.width:
                    break
            swing = 0.45 * math.sin(2 * math.pi * 2.0 * since)
            along = _unit(math.cos(swing) * UP + math.sin(swing) * out)
            wrist = elbow + FOREARM_M * along
            self._limb(canvas, shoulder, elbow, wrist, sprite, label)
            draw_capsule(
                canvas, self.camera, wrist, wrist + 0.09 * along, 0.032, 0.036, sprite.skin_rgb, label
            )  # open palm
            for k in (-1.5, -0.5, 0.5, 1.5):  # fingers spread
                base = wrist + 0.09 * along + 0.016 * k * board.right
                draw_capsule(
                    canvas,
                    self.camera,
                    base,
                    base + 0.07 * _unit(along + 0.12 * k * board.right),
                    0.009,
                    0.008,
                    sprite.skin_rgb,
                    label,
                )

    def _limb(
        self, canvas: Canvas, shoulder: np.ndarray, elbow: np.ndarray, wrist: np.ndarray, sprite: Sprite, label: int
    ) -> None:
        """Upper arm and forearm in the sleeve's photo texture, a skin-coloured wrist."""
        tex, m = sprite.sleeve_texture, sprite.metres_per_px
        draw_capsule(
            canvas, self.camera, shoulder, shoulder, 0.052, 0.052, sprite.sleeve_rgb, label, tex, m
        )  # the shoulder joint
        draw_capsule(canvas, self.camera, shoulder, elbow, 0.055, 0.045, sprite.sleeve_rgb, label, tex, m)
        draw_capsule(canvas, self.camera, elbow, wrist, 0.045, 0.034, sprite.sleeve_rgb, label, tex, m)
        draw_capsule(
            canvas, self.camera, wrist - 0.02 * _unit(wrist - elbow), wrist, 0.026, 0.025, sprite.skin_rgb, label
        )

    def _pointing_hand(
        self, canvas: Canvas, wrist: np.ndarray, direction: np.ndarray, right: np.ndarray, sprite: Sprite, label: int
    ) -> None:
        """A fist with the index finger out along ``direction`` and the thumb on top (human sizes, m)."""
        skin, cam = sprite.skin_rgb, self.camera
        side = _unit(np.cross(direction, UP)) if abs(float(direction @ UP)) < 0.95 else right
        top = _unit(np.cross(side, direction))
        knuckles = wrist + 0.075 * direction
        draw_capsule(canvas, cam, wrist, knuckles, 0.03, 0.034, skin, label)  # palm and folded fingers
        draw_capsule(canvas, cam, knuckles - 0.02 * top, knuckles - 0.02 * top, 0.025, 0.025, skin, label)
        draw_capsule(canvas, cam, knuckles, knuckles + 0.075 * direction, 0.0095, 0.008, skin, label)  # index finger
        thumb = wrist + 0.035 * direction + 0.02 * top
        draw_capsule(canvas, cam, thumb, thumb + 0.045 * _unit(direction + 0.4 * side), 0.011, 0.009, skin, label)

    # ------------------------------------------------------------------ objects
    def _draw_object(self, canvas: Canvas, index: int) -> None:
        obj = self.scenario.objects[index]
        sprite = object_sprite(obj.label, obj.color, obj.size_m)
        pos = self.object_position(obj)
        normal = _horizontal(self.camera_position - pos)
        draw_billboard(canvas, self.camera, Billboard(sprite, pos, np.cross(UP, normal)), self._label[obj.id])

    # ------------------------------------------------------------------ frames
    def frame(self, index: int) -> RenderedFrame:
        """Render time step ``index`` (t = index / fps), independently of any other."""
        s = self.settings
        t = index / s.fps
        canvas = Canvas.copy_of(self.static_background())
        cam_pos = self.camera_position
        items = [
            (float(np.linalg.norm(self.object_position(o) - cam_pos)), "object", i)
            for i, o in enumerate(self.scenario.objects)
        ]
        items += [
            (float(np.linalg.norm(np.asarray(self.scenario.head_at(p.id, t)) - cam_pos)), "person", i)
            for i, p in enumerate(self.scenario.people)
        ]
        for _, kind, i in sorted(items, reverse=True):  # far to near, so soft edges blend right
            self._draw_person(canvas, i, t) if kind == "person" else self._draw_object(canvas, i)
        return self._sensor(canvas, index, t)

    def _sensor(self, canvas: Canvas, index: int, t: float) -> RenderedFrame:
        s, cam = self.settings, self.camera
        rng = np.random.default_rng([s.seed, index])
        color = canvas.color
        if s.color_noise > 0:
            color = color + rng.normal(0.0, s.color_noise, color.shape).astype(np.float32)
        z = canvas.depth
        finite = np.isfinite(z)
        z = np.where(finite, z, 0.0)
        if s.depth_noise_m > 0:
            z = z + rng.normal(0.0, 1.0, z.shape) * s.depth_noise_m * z * z
        units = np.round(z / cam.depth_scale)
        valid = finite & (units > 0) & (units < 65535)
        if s.depth_holes > 0:
            valid &= rng.random(z.shape) >= s.depth_holes
        depth = np.where(valid, units, 0).astype(np.uint16)
        rgb = np.clip(color, 0, 255).astype(np.uint8)
        return RenderedFrame(index, t, rgb, depth, canvas.labels.copy(), list(self.label_ids), cam.depth_scale)

    def frames(self) -> Iterator[RenderedFrame]:
        for i in range(self.n_frames):
            yield self.frame(i)
