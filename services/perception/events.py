"""What people did during a cycle's window, read from the per-frame results.

Pure functions over the sampled frames of one window and the final frame's candidates:

* looking: the head's facing direction (face landmarks) from the face's 3-D position, against
  the direction to every other candidate's 3-D anchor; the nearest within ``look_max_deg`` in
  at least ``min_fraction`` of the person's samples is the one looked at. The head does not
  turn all the way in a large gaze shift: the eyes carry the gaze up to ``look_eye_lead_deg``
  further (the head's contribution grows with amplitude past an eye-only range of 16–20°,
  the eyes saturating near 35°). So where the head has turned away from facing the camera by
  ``LEAD_MIN_TURN_DEG`` or more and no candidate lies within ``look_max_deg`` of its facing,
  the nearest within that angle of the arc beyond the facing, in the same turn, up to the lead
  is taken (never back toward the camera).
* pointing: an arm raised away from the body towards something, held for a moment. Per
  sample, an arm points when it is not low (wrist at or below the hip), its hand is not open
  (hand model, where it read the hand) and its posture says so: in 3-D when the frame's depth
  at the hand is valid (shoulder and hand back-projected, judged in the base frame: a
  shoulder→hand reach of at least ``POINT_MIN_REACH_M``, at least ``POINT_MIN_FROM_DOWN_DEG``
  from straight down and ``POINT_MIN_FROM_UP_DEG`` from straight up, the hand at most
  ``POINT_MAX_DROP_M`` below the shoulder), else in the image (``Arm.extended``). Two arms out
  in opposite directions are balancing or stretching, not pointing, unless a hand has the
  pointing shape. The ray runs from the shoulder through the hand (the index fingertip where
  the hand model read a pointing hand): in 3-D it is matched against the direction to every
  other candidate's 3-D anchor beyond the hand, in the image (no depth at the hand) against
  their 2-D points; the nearest within ``point_max_deg`` is the one pointed at. An event
  needs pointing samples spanning ``point_min_hold_s`` without a gap over ``point_max_gap_s``,
  ``point_min_samples`` of them at the nominal sample rate; the hold is in time, so where the
  window was sampled more slowly (a loaded host: the median step of its samples) it needs as
  many samples as fit in the hold (two at least: one frame is no point) and a gap may be up to
  ``GAP_STEPS`` sample steps (at most ``POINT_MAX_GAP_CAP_S``); its target is the one most of
  those samples name (at least half). A point held at the end of the window before goes on in
  this one on a single sighting of the same arm at the same target, within ``point_carry_s`` of
  its last one and with no sample between where that arm is seen and not pointing: the pose
  model misses arms now and then, and on a loaded host a window may have few samples.
* waving: a hand raised above elbow and shoulder in several samples, moving from side to
  side (at least one reversal, amplitude ``wave_min_amplitude`` shoulder widths).
"""

from __future__ import annotations

import math
from collections import Counter
from dataclasses import dataclass

import numpy as np

from services.perception.models.base import Arm
from services.perception.models.pipeline import FrameAnalysis, PersonObs

FACE_WIDTH_M = 0.15  # a face box's width, to estimate distance when depth is missing
LEAD_MIN_TURN_DEG = 10.0  # a head turned less than this from the camera has no telling direction for the eyes' lead
LEAD_STEP_DEG = 2.5  # the eyes' lead arc is sampled at this step
POINT_MIN_REACH_M = 0.40  # shoulder→hand in 3-D: an adult arm is ~0.55 m straight, ~0.38 m bent at a right angle
POINT_MIN_FROM_DOWN_DEG = 45.0  # a hand resting on a knee is ~35° from straight down, a point at a table ~55°
POINT_MIN_FROM_UP_DEG = 20.0  # an arm straight up is a raised hand (asking to speak), not pointing
GAP_STEPS = 2.5  # a held point may miss a sample or so: a gap of this many sample steps is no break
POINT_MAX_GAP_CAP_S = 1.0  # however slowly a window was sampled, a longer gap ends the point
POINT_MAX_DROP_M = 0.35  # the hand no lower below the shoulder than this (the hip is ~0.5 m below it)
POINT_MAX_REACH_M = 1.0  # a longer shoulder→hand is a depth error (background or foreground at the hand)
FOREARM_MAX_M = 0.5  # elbow→hand (fingertip) at most; farther, the 'hand' is something in front of or behind the arm
ON_SUPPORT_M = 0.06  # a hand this close to the table plane rests on it (or is the pose model's guess onto it)
OPPOSITE_DEG = 120.0  # two arms out this far apart in direction: balancing or stretching
SHOULDER_PATCH_SW = 0.2  # depth patch radii around the shoulder and the hand, in shoulder widths
HAND_PATCH_SW = 0.25
HAND_PERCENTILE = 20.0  # the hand is the nearest surface around the wrist: a low percentile of the patch
BODY_BAND_M = (-0.15, 0.4)  # shoulder depth relative to the face's: nearer is an arm in front, farther background


@dataclass
class Target:
    """A candidate as a target of looking and pointing: optical-frame 3-D point and 2-D point."""

    mark: int
    track_id: str
    point_2d: tuple[float, float]
    point_cam: tuple[float, float, float] | None


@dataclass
class Finding:
    """One event of one person: type, target (or None), first sample time (s after window start)."""

    type: str
    actor: str
    target: Target | None
    onset_s: float
    confidence: float
    until_s: float | None = None  # a point's last pointing sample (s after window start)
    side: str | None = None  # a point's arm


@dataclass(frozen=True)
class HeldPoint:
    """A person's point held at the end of a window, carried into the next (``find_events``)."""

    side: str
    target_track: str | None
    last_ns: int  # its last pointing sample's stamp


def _angle(a: np.ndarray, b: np.ndarray) -> float:
    return math.degrees(math.atan2(float(np.linalg.norm(np.cross(a, b))), float(np.dot(a, b))))


def face_origin(person: PersonObs, fx: float, fy: float, cx: float, cy: float, z: float | None) -> np.ndarray:
    """Optical-frame position of a face: its box centre at depth ``z`` (or guessed from its size)."""
    x0, y0, x1, y1 = person.face.box
    if z is None:
        z = fx * FACE_WIDTH_M / max(1.0, x1 - x0)
    u, v = (x0 + x1) / 2, (y0 + y1) / 2
    return np.array([(u - cx) * z / fx, (v - cy) * z / fy, z])


def along_ray(facing_crop: np.ndarray, origin: np.ndarray) -> np.ndarray:
    """A facing direction read from a face crop, turned into the optical frame.

    A face mesh sees a crop as if the camera looked straight at it: a face off the optical
    axis that looks frontal in its crop faces back along the viewing ray, not along −z. The
    reading is therefore rotated by the rotation that takes +z onto the ray through the face.
    """
    ray = np.asarray(origin, dtype=np.float64)
    ray = ray / max(float(np.linalg.norm(ray)), 1e-9)
    z = np.array([0.0, 0.0, 1.0])
    axis = np.cross(z, ray)
    s, c = float(np.linalg.norm(axis)), float(ray[2])
    if s < 1e-9:
        return np.asarray(facing_crop, dtype=np.float64)
    k = axis / s
    K = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    R = np.eye(3) + s * K + (1.0 - c) * (K @ K)
    return R @ np.asarray(facing_crop, dtype=np.float64)


def gaze_arc(facing: np.ndarray, origin: np.ndarray, lead_deg: float) -> list[np.ndarray]:
    """Directions the gaze may take given the head's ``facing`` (unit, optical frame) at a face
    at ``origin``: the facing itself and, when the head has turned ``LEAD_MIN_TURN_DEG`` or more
    from facing the camera, the directions further along that turn up to ``lead_deg``."""
    facing = facing / max(float(np.linalg.norm(facing)), 1e-9)
    to_camera = -np.asarray(origin, dtype=np.float64)
    to_camera = to_camera / max(float(np.linalg.norm(to_camera)), 1e-9)
    turn = _angle(to_camera, facing)
    if lead_deg <= 0 or turn < LEAD_MIN_TURN_DEG or turn > 180.0 - LEAD_MIN_TURN_DEG:
        return [facing]
    side = facing - float(facing @ to_camera) * to_camera  # the turn's direction, orthogonal to the camera ray
    side = side / max(float(np.linalg.norm(side)), 1e-9)
    steps = int(math.ceil(lead_deg / LEAD_STEP_DEG))
    angles = [math.radians(min(180.0, turn + lead_deg * k / steps)) for k in range(steps + 1)]
    return [math.cos(a) * to_camera + math.sin(a) * side for a in angles]


def looked_at(
    person: PersonObs, origin: np.ndarray, targets: list[Target], max_deg: float, lead_deg: float = 0.0
) -> Target | None:
    """The target nearest the person's facing direction (corrected for the viewing ray) within
    ``max_deg``; when none is, the nearest within ``max_deg`` of the eyes' lead beyond it
    (``gaze_arc``): a target the head faces comes before one the eyes would have to reach."""
    if person.landmarks is None:
        return None
    facing = along_ray(person.landmarks.facing_cam, origin)
    others = [t for t in targets if t.track_id != person.track_id and t.point_cam is not None]
    faced = _nearest(others, origin, [facing], max_deg)
    if faced is not None or lead_deg <= 0:
        return faced
    return _nearest(others, origin, gaze_arc(facing, origin, lead_deg)[1:], max_deg)


def _nearest(targets: list[Target], origin: np.ndarray, gazes: list[np.ndarray], max_deg: float) -> Target | None:
    """The target whose direction from ``origin`` lies nearest any of ``gazes``, within ``max_deg``."""
    best, best_angle = None, max_deg
    for target in targets:
        to_target = np.asarray(target.point_cam) - origin
        angle = min((_angle(gaze, to_target) for gaze in gazes), default=math.inf)
        if angle < best_angle:
            best, best_angle = target, angle
    return best


def _depth_patch(depth_m: np.ndarray, point: np.ndarray, radius: float) -> np.ndarray:
    """Valid depth values (m) of the square patch of ``radius`` pixels around ``point``."""
    h, w = depth_m.shape
    r = max(2, int(round(radius)))
    u, v = int(round(float(point[0]))), int(round(float(point[1])))
    patch = depth_m[max(0, v - r) : max(0, min(h, v + r + 1)), max(0, u - r) : max(0, min(w, u + r + 1))]
    return patch[np.isfinite(patch) & (patch > 0)]


def lift_arm(arm: Arm, depth_m: np.ndarray, camera, face_z: float | None, plane=None) -> None:  # noqa: ANN001
    """Set ``arm.shoulder_cam``, ``arm.hand_cam`` and ``arm.posture_3d`` from a depth frame (m)
    (``camera``: a PinholeCamera; ``plane``: the table's plane in the base frame, if known).

    The shoulder's depth is the median of its patch within ``BODY_BAND_M`` of the face's
    depth (an arm held out in front of the shoulder, or background beside it, is left out),
    else the face's depth. The hand's is a low percentile of the patch around the index
    fingertip (where the hand model read a pointing hand) or the wrist: the hand is the
    nearest surface there. Too few valid pixels at the hand, a reach no arm has, or a hand
    farther than ``FOREARM_MAX_M`` from the elbow (read the same way: the pose model guesses
    an arm hidden behind a box onto the box's front) leave the arm without 3-D (the
    image-plane reading is used then). A hand within ``ON_SUPPORT_M`` of the table plane rests
    on it: no point (behind a table the pose model also guesses hidden arms onto its top).
    """
    sw = max(arm.shoulder_width_px, 8.0)
    shoulder = _depth_patch(depth_m, arm.shoulder, SHOULDER_PATCH_SW * sw)
    if face_z is not None:
        shoulder = shoulder[(shoulder >= face_z + BODY_BAND_M[0]) & (shoulder <= face_z + BODY_BAND_M[1])]
    z_s = float(np.median(shoulder)) if shoulder.size >= 5 else face_z
    tip = arm.tip
    hand = _depth_patch(depth_m, tip, HAND_PATCH_SW * sw)
    radius = max(2, int(round(HAND_PATCH_SW * sw)))
    if z_s is None or hand.size < max(6, 0.15 * (2 * radius + 1) ** 2):
        return
    z_h = float(np.percentile(hand, HAND_PERCENTILE))
    fx, fy, cx, cy = camera.fx, camera.fy, camera.cx, camera.cy
    s = np.array([(arm.shoulder[0] - cx) * z_s / fx, (arm.shoulder[1] - cy) * z_s / fy, z_s])
    p = np.array([(tip[0] - cx) * z_h / fx, (tip[1] - cy) * z_h / fy, z_h])
    reach = float(np.linalg.norm(p - s))
    if not 0.05 <= reach <= POINT_MAX_REACH_M:
        return
    elbow = _depth_patch(depth_m, arm.elbow, SHOULDER_PATCH_SW * sw)
    if elbow.size >= 5:
        z_e = float(np.percentile(elbow, HAND_PERCENTILE))
        e = np.array([(arm.elbow[0] - cx) * z_e / fx, (arm.elbow[1] - cy) * z_e / fy, z_e])
        if float(np.linalg.norm(p - e)) > FOREARM_MAX_M:
            return
    arm.shoulder_cam, arm.hand_cam = s, p
    T = np.asarray(camera.T_base_cam, dtype=np.float64)
    if plane is not None and float(plane.height(T[:3, :3] @ p + T[:3, 3])) < ON_SUPPORT_M:
        arm.posture_3d = False  # resting on the table
        return
    d = T[:3, :3] @ (p - s)  # base frame: z up
    up = np.array([0.0, 0.0, 1.0])
    arm.posture_3d = bool(
        reach >= POINT_MIN_REACH_M
        and _angle(d, -up) >= POINT_MIN_FROM_DOWN_DEG
        and _angle(d, up) >= POINT_MIN_FROM_UP_DEG
        and -d[2] <= POINT_MAX_DROP_M
    )


def _head_box(person: PersonObs):  # noqa: ANN202
    box = getattr(person, "head_box", None)
    return box if box is not None else person.face.box


def lift_arms(
    analysis: FrameAnalysis,
    depth_m: np.ndarray,
    camera,  # noqa: ANN001 - PinholeCamera
    read_hands=None,  # noqa: ANN001
    plane=None,  # noqa: ANN001
) -> int:
    """3-D shoulder and hand of every arm that may be pointing in a sampled frame (``plane``: the
    table's, see ``lift_arm``); how many were lifted. ``read_hands(which)`` reads the hands of
    the arms ``which(arm)`` picks: it is asked for the arms short in the image that point in 3-D (the
    hand model has not seen them: it runs as a frame is analysed only for arms straight out in
    the image); where it finds a pointing hand, the hand is lifted again at the fingertip."""
    from services.perception.anchors import face_region, robust_depth

    arms = []
    for person in analysis.people:
        mine = [a for a in (person.pose.arms if person.pose is not None else []) if a.candidate]
        if mine:
            face_z, _ = robust_depth(depth_m, face_region(depth_m.shape, _head_box(person), None))
            arms += [(a, face_z) for a in mine]
    for arm, face_z in arms:
        lift_arm(arm, depth_m, camera, face_z, plane)
    late = lambda arm: arm.posture_3d is True and arm.hand is None and not arm.extended  # noqa: E731
    if read_hands is not None and any(late(a) for a, _ in arms):
        read_hands(late)
        for arm, face_z in arms:
            if arm.hand is not None and arm.hand.pointing:
                lift_arm(arm, depth_m, camera, face_z, plane)
    return sum(arm.hand_cam is not None for arm, _ in arms)


def arm_out(arm: Arm) -> bool:
    """Whether an arm's posture is a pointing one: in 3-D where its depth was valid, else in the image."""
    if arm.low:
        return False
    return arm.posture_3d if arm.posture_3d is not None else arm.extended


def arm_points(arm: Arm) -> bool:
    """Whether one arm in one sample is pointing: its posture, and no open hand (see the module notes)."""
    return arm_out(arm) and not (arm.hand is not None and arm.hand.open)


@dataclass
class PointReading:
    """One sample's pointing of one person: the arm, the target (or None) and its angle."""

    arm: Arm
    target: Target | None
    angle_deg: float
    in_3d: bool

    @property
    def hand_cue(self) -> bool:
        return self.arm.hand is not None and self.arm.hand.pointing


def _opposite(a: Arm, b: Arm) -> bool:
    ra, rb = a.ray_cam, b.ray_cam
    if ra is not None and rb is not None:
        return _angle(ra, rb) > OPPOSITE_DEG
    return _angle(np.r_[a.direction, 0.0], np.r_[b.direction, 0.0]) > OPPOSITE_DEG


def _aim(arm: Arm, person: PersonObs, targets: list[Target], max_deg: float) -> tuple[Target | None, float, bool]:
    """The target nearest the arm's ray beyond the hand: in 3-D if the arm has depth, else in the image."""
    best, best_angle = None, max_deg
    ray = arm.ray_cam
    if ray is not None:
        reach = float(np.linalg.norm(arm.hand_cam - arm.shoulder_cam))
        for target in targets:
            if target.track_id == person.track_id or target.point_cam is None:
                continue
            to_target = np.asarray(target.point_cam, dtype=np.float64) - arm.shoulder_cam
            if float(np.dot(to_target, ray)) < 0.8 * reach:
                continue  # behind or at the hand: not what the arm points at
            angle = _angle(ray, to_target)
            if angle < best_angle:
                best, best_angle = target, angle
        return best, best_angle, True
    d = arm.tip - arm.shoulder
    reach = float(np.linalg.norm(d))
    if reach <= 0:
        return None, max_deg, False
    direction = d / reach
    for target in targets:
        if target.track_id == person.track_id:
            continue
        to_target = np.asarray(target.point_2d) - arm.shoulder
        if float(np.dot(to_target, direction)) < 0.8 * reach:
            continue
        angle = _angle(direction, to_target)
        if angle < best_angle:
            best, best_angle = target, angle
    return best, best_angle, False


def point_reading(person: PersonObs, targets: list[Target], max_deg: float) -> PointReading | None:
    """How the person points in one sample (None: not pointing)."""
    if person.pose is None:
        return None
    out = [a for a in person.pose.arms if arm_out(a)]
    hand_cue = [a for a in out if a.hand is not None and a.hand.pointing]
    if len(out) == 2 and _opposite(*out) and not hand_cue:
        return None  # both arms out to opposite sides: balancing or stretching
    arms = [a for a in out if arm_points(a)]
    if len(arms) == 2 and hand_cue:
        arms = hand_cue
    best: PointReading | None = None
    for arm in arms:
        target, angle, in_3d = _aim(arm, person, targets, max_deg)
        reading = PointReading(arm, target, angle if target is not None else 180.0, in_3d)
        if best is None or reading.angle_deg < best.angle_deg:
            best = reading
    return best


def pointed_at(person: PersonObs, targets: list[Target], max_deg: float) -> tuple[bool, Target | None]:
    """(is an arm pointing, the target it points at or None) in one sample."""
    reading = point_reading(person, targets, max_deg)
    return (False, None) if reading is None else (True, reading.target)


def held_runs(times: list[float], max_gap_s: float) -> list[list[int]]:
    """Indices of ``times`` (ascending) split where consecutive ones are more than ``max_gap_s`` apart."""
    runs: list[list[int]] = []
    for i, t in enumerate(times):
        if runs and t - times[runs[-1][-1]] <= max_gap_s:
            runs[-1].append(i)
        else:
            runs.append([i])
    return runs


def is_waving(series: list[PersonObs], min_samples: int = 3, min_amplitude: float = 0.25) -> bool:
    """A raised hand moving side to side over the window's samples of one person."""
    for side in ("left", "right"):
        xs = []
        for person in series:
            arm = next((a for a in (person.pose.arms if person.pose else []) if a.side == side and a.raised), None)
            if arm is not None and arm.shoulder_width_px > 1:
                xs.append((arm.wrist[0] - arm.elbow[0]) / arm.shoulder_width_px)
        if len(xs) < min_samples:
            continue
        steps = np.sign(np.diff(xs))
        steps = steps[steps != 0]
        reversals = int(np.count_nonzero(steps[1:] != steps[:-1])) if len(steps) > 1 else 0
        if max(xs) - min(xs) >= min_amplitude and reversals >= 1:
            return True
    return False


@dataclass
class EventSettings:
    look_max_deg: float = 20.0
    point_max_deg: float = 15.0
    min_fraction: float = 0.4
    wave_min_amplitude: float = 0.25
    point_min_samples: int = 3  # a point is held for this many samples at least ...
    point_min_hold_s: float = 0.2  # ... spanning this long (3 samples at 10 Hz: 0.3 s of video) ...
    point_max_gap_s: float = 0.35  # ... with no gap longer than this between pointing samples
    point_carry_s: float = 1.5  # a point held into a window goes on with one sighting this soon after its last
    look_eye_lead_deg: float = 0.0  # how much further than the head the eyes may carry the gaze

    def point_hold(self, step_s: float | None) -> tuple[int, float]:
        """(samples a held point needs, longest gap in it, s) when the window's samples came
        ``step_s`` apart (None: unknown, the nominal figures). The hold is in time: at a lower
        rate fewer samples fit in ``point_min_hold_s`` (never under two) and a missed sample
        leaves a longer gap."""
        if step_s is None or step_s <= 0:
            return self.point_min_samples, self.point_max_gap_s
        fit = 1 + round(self.point_min_hold_s / step_s)
        samples = max(2, min(self.point_min_samples, fit))
        gap = max(self.point_max_gap_s, min(POINT_MAX_GAP_CAP_S, GAP_STEPS * step_s))
        return samples, gap


def person_series(samples: list[FrameAnalysis]) -> dict[str, list[tuple[FrameAnalysis, PersonObs]]]:
    """Each track's observations over the window, in time order."""
    out: dict[str, list[tuple[FrameAnalysis, PersonObs]]] = {}
    for frame in samples:
        for person in frame.people:
            out.setdefault(person.track_id, []).append((frame, person))
    return out


def find_events(
    samples: list[FrameAnalysis],
    targets: list[Target],
    face_depths: dict[str, float | None],
    intrinsics: tuple[float, float, float, float],
    window_start_ns: int,
    settings: EventSettings,
    held: dict[str, HeldPoint] | None = None,
) -> list[Finding]:
    """Looking, pointing and waving of every person seen in the window's samples; ``held``: the
    points held at the end of the window before, by person."""
    fx, fy, cx, cy = intrinsics
    findings: list[Finding] = []
    step_s = sample_step_s(samples)
    for track_id, series in person_series(samples).items():
        onset = lambda frame: max(0.0, (frame.stamp_ns - window_start_ns) / 1e9)  # noqa: E731
        looks: Counter[int] = Counter()
        pointing: list[tuple[float, PointReading]] = []
        first: dict[tuple[str, int], float] = {}
        with_face = 0
        for frame, person in series:
            if person.landmarks is not None:
                with_face += 1
                origin = face_origin(person, fx, fy, cx, cy, face_depths.get(track_id))
                target = looked_at(person, origin, targets, settings.look_max_deg, settings.look_eye_lead_deg)
                if target is not None:
                    looks[target.mark] += 1
                    first.setdefault(("looking", target.mark), onset(frame))
            if person.pose is not None:
                reading = point_reading(person, targets, settings.point_max_deg)
                if reading is not None:
                    pointing.append((onset(frame), reading))
        by_mark = {t.mark: t for t in targets}
        findings += _majority("looking", track_id, looks, with_face, by_mark, first, settings.min_fraction)
        point = held_pointing(track_id, pointing, settings, step_s)
        if point is None and held and track_id in held:
            point = carried_pointing(track_id, series, pointing, held[track_id], window_start_ns, settings)
        if point is not None:
            findings.append(point)
        people = [p for _, p in series]
        if is_waving(people, min_amplitude=settings.wave_min_amplitude):
            wave_onset = next((onset(f) for f, p in series if p.pose and any(a.raised for a in p.pose.arms)), 0.0)
            findings.append(Finding("waving", track_id, None, wave_onset, 1.0))
    return findings


def sample_step_s(samples: list[FrameAnalysis]) -> float | None:
    """The median step between a window's sampled frames, in s (None with fewer than two)."""
    stamps = sorted(f.stamp_ns for f in samples)
    steps = [b - a for a, b in zip(stamps, stamps[1:], strict=False) if b > a]
    return float(np.median(steps)) / 1e9 if steps else None


def held_pointing(
    track_id: str, readings: list[tuple[float, PointReading]], settings: EventSettings, step_s: float | None = None
) -> Finding | None:
    """A 'pointing' finding from one person's pointing samples (onset s, reading), if held.

    The samples are split where two are more than the longest gap apart; the longest run counts
    if it has enough samples spanning ``point_min_hold_s`` (``EventSettings.point_hold`` at the
    window's sample step ``step_s``: ``point_min_samples`` and ``point_max_gap_s`` at the
    nominal rate). Its target is
    the one named by most of its samples if at least half of them name it, else none.
    Confidence: the share of the run naming the target (the run's share of ``min_samples``
    up to 1 without a target), raised by a quarter where the hand showed the pointing shape.
    """
    if not readings:
        return None
    times = [t for t, _ in readings]
    min_samples, max_gap_s = settings.point_hold(step_s)
    run = max(held_runs(times, max_gap_s), key=len)
    if len(run) < min_samples or times[run[-1]] - times[run[0]] < settings.point_min_hold_s - 1e-9:
        return None
    votes: Counter[int] = Counter(readings[i][1].target.mark for i in run if readings[i][1].target is not None)
    target, onset, confidence = None, times[run[0]], 1.0
    if votes:
        mark, n = votes.most_common(1)[0]
        if n >= 0.5 * len(run):
            target = next(
                readings[i][1].target
                for i in run
                if readings[i][1].target is not None and readings[i][1].target.mark == mark
            )
            onset = next(
                times[i] for i in run if readings[i][1].target is not None and readings[i][1].target.mark == mark
            )
            confidence = n / len(run)
    if target is None:
        confidence = min(1.0, len(run) / (2 * min_samples))
    if any(readings[i][1].hand_cue for i in run):
        confidence = min(1.0, confidence + 0.25)
    side = Counter(readings[i][1].arm.side for i in run).most_common(1)[0][0]
    return Finding("pointing", track_id, target, onset, round(confidence, 3), times[run[-1]], side)


def carried_pointing(
    track_id: str,
    series: list[tuple[FrameAnalysis, PersonObs]],
    readings: list[tuple[float, PointReading]],
    before: HeldPoint,
    window_start_ns: int,
    settings: EventSettings,
) -> Finding | None:
    """The point ``before`` going on in this window: its arm seen pointing at its target within
    ``point_carry_s`` of its last sighting, and not seen down (out, not pointing) in between.
    Onset at the window's start (the point began before it); confidence: the share of the
    window's pointing samples that go on with it."""

    def goes_on(reading: PointReading) -> bool:
        target = reading.target.track_id if reading.target is not None else None
        return reading.arm.side == before.side and target == before.target_track

    same = [(t, r) for t, r in readings if goes_on(r)]
    if not same:
        return None
    first_s, reading = same[0]
    first_ns = window_start_ns + round(first_s * 1e9)
    if first_ns - before.last_ns > settings.point_carry_s * 1e9 or _arm_seen_down(
        series, before.side, before.last_ns, first_ns
    ):
        return None
    confidence = round(len(same) / len(readings), 3)
    return Finding("pointing", track_id, reading.target, 0.0, confidence, same[-1][0], before.side)


def _arm_seen_down(series: list[tuple[FrameAnalysis, PersonObs]], side: str, after_ns: int, before_ns: int) -> bool:
    """Whether the person's arm ``side`` was read, not pointing, in a sample between the two stamps."""
    for frame, person in series:
        if after_ns < frame.stamp_ns < before_ns and person.pose is not None:
            if any(a.side == side and not arm_points(a) for a in person.pose.arms):
                return True
    return False


def _majority(kind, track_id, counts: Counter, total: int, by_mark, first, min_fraction) -> list[Finding]:
    if not counts or total == 0:
        return []
    mark, n = counts.most_common(1)[0]
    if n / total < min_fraction:
        return []
    return [Finding(kind, track_id, by_mark[mark], first[(kind, mark)], min(1.0, n / total))]
