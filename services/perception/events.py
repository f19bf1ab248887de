"""What people did during a cycle's window, read from the per-frame results.

Pure functions over the sampled frames of one window and the final frame's candidates:

* looking: the head's facing direction (face landmarks) from the face's 3-D position, against
  the direction to every other candidate's 3-D anchor; the nearest within ``look_max_deg`` in
  at least ``min_fraction`` of the person's samples is the one looked at.
* pointing: a straight arm away from the body (body pose); the image-plane ray from the
  shoulder through the wrist, against the direction to every other candidate's 2-D point
  beyond the wrist; the nearest within ``point_max_deg`` is the one pointed at.
* waving: a hand raised above elbow and shoulder in several samples, moving from side to
  side (at least one reversal, amplitude ``wave_min_amplitude`` shoulder widths).
"""

from __future__ import annotations

import math
from collections import Counter
from dataclasses import dataclass

import numpy as np

from services.perception.models.pipeline import FrameAnalysis, PersonObs

FACE_WIDTH_M = 0.15  # a face box's width, to estimate distance when depth is missing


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


def looked_at(person: PersonObs, origin: np.ndarray, targets: list[Target], max_deg: float) -> Target | None:
    """The target nearest the person's facing direction (corrected for the viewing ray), within ``max_deg``."""
    if person.landmarks is None:
        return None
    facing = along_ray(person.landmarks.facing_cam, origin)
    best, best_angle = None, max_deg
    for target in targets:
        if target.track_id == person.track_id or target.point_cam is None:
            continue
        angle = _angle(facing, np.asarray(target.point_cam) - origin)
        if angle < best_angle:
            best, best_angle = target, angle
    return best


def pointed_at(person: PersonObs, targets: list[Target], max_deg: float) -> tuple[bool, Target | None]:
    """(is an arm pointing, the target it points at or None)."""
    if person.pose is None:
        return False, None
    arms = [a for a in person.pose.arms if a.extended]
    if not arms:
        return False, None
    best, best_angle = None, max_deg
    for arm in arms:
        reach = float(np.linalg.norm(arm.wrist - arm.shoulder))
        for target in targets:
            if target.track_id == person.track_id:
                continue
            to_target = np.asarray(target.point_2d) - arm.shoulder
            if float(np.dot(to_target, arm.direction)) < 0.8 * reach:
                continue  # behind or at the hand: not what the arm points at
            angle = _angle(arm.direction, to_target)
            if angle < best_angle:
                best, best_angle = target, angle
    return True, best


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
) -> list[Finding]:
    """Looking, pointing and waving of every person seen in the window's samples."""
    fx, fy, cx, cy = intrinsics
    findings: list[Finding] = []
    for track_id, series in person_series(samples).items():
        onset = lambda frame: max(0.0, (frame.stamp_ns - window_start_ns) / 1e9)  # noqa: E731
        looks: Counter[int] = Counter()
        points: Counter[int] = Counter()
        first: dict[tuple[str, int], float] = {}
        with_face = with_pose = pointing_any = 0
        for frame, person in series:
            if person.landmarks is not None:
                with_face += 1
                origin = face_origin(person, fx, fy, cx, cy, face_depths.get(track_id))
                target = looked_at(person, origin, targets, settings.look_max_deg)
                if target is not None:
                    looks[target.mark] += 1
                    first.setdefault(("looking", target.mark), onset(frame))
            if person.pose is not None:
                with_pose += 1
                pointing, target = pointed_at(person, targets, settings.point_max_deg)
                if pointing:
                    pointing_any += 1
                    first.setdefault(("pointing", -1), onset(frame))
                if target is not None:
                    points[target.mark] += 1
                    first.setdefault(("pointing", target.mark), onset(frame))
        by_mark = {t.mark: t for t in targets}
        findings += _majority("looking", track_id, looks, with_face, by_mark, first, settings.min_fraction)
        pointed = _majority("pointing", track_id, points, with_pose, by_mark, first, settings.min_fraction)
        if not pointed and with_pose and pointing_any / with_pose >= settings.min_fraction:
            pointed = [Finding("pointing", track_id, None, first[("pointing", -1)], pointing_any / with_pose)]
        findings += pointed
        people = [p for _, p in series]
        if is_waving(people, min_amplitude=settings.wave_min_amplitude):
            wave_onset = next((onset(f) for f, p in series if p.pose and any(a.raised for a in p.pose.arms)), 0.0)
            findings.append(Finding("waving", track_id, None, wave_onset, 1.0))
    return findings


def _majority(kind, track_id, counts: Counter, total: int, by_mark, first, min_fraction) -> list[Finding]:
    if not counts or total == 0:
        return []
    mark, n = counts.most_common(1)[0]
    if n / total < min_fraction:
        return []
    return [Finding(kind, track_id, by_mark[mark], first[(kind, mark)], min(1.0, n / total))]
