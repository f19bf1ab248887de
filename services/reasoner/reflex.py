"""The reflex layer: orienting targets on salient onsets between cycles, and following a person.

The cycle decides once per window (1.5 s), a scene and a reasoning step after the window's
end: up to about 1.6 s from an onset to the first eye movement. People orient to a sudden onset
in 200–300 ms. ``Reflex`` runs in the reasoner process on perception's ``perception/tracks``
(about 10 Hz) and publishes a ``GazeTarget`` with source ``reflex`` on

* **entered**: a person whose track is new (not yet reported in a scene) and confirmed, or seen
  at once with a detection score of at least ``entry_min_score``;
* **speaking**: a voice onset on the audio (a new voice segment) and a person whose mouth moves
  while it is open (waiting up to ``voice_wait_s`` for the mouth);
* **waving**: a person whose raised hand starts moving from side to side.

It never fights the reasoner: no reflex while an H1 shift (pointing, referring) decided by the
cycle is under way (``h1_hold_s``) nor for ``inhibit_after_cycle_s`` after any cycle decision
(an onset held back meanwhile stays pending for ``pending_s``), none within ``min_interval_s``
of the last one, none to the person already looked at; the next cycle decision supersedes a
reflex (the motion service executes whatever target comes last) and cancels a pending onset of
the person it chose. The motion service treats a reflex target like any target.

**Following.** While the target (a cycle decision or a reflex) is a person, their face point
in the tracks is followed: from the last ``velocity_window_s`` of points a velocity is fitted,
and while the face moves faster than ``pursuit_min_speed_m_s`` each tracks message gives a
target with source ``pursuit``, the point predicted to now (the tracks' latency, at most
``max_lead_s``) and the velocity (``velocity_3d``), which the motion service and the actuator
execute as smooth pursuit instead of a new saccade.

Bad tracks (stale, stamped in the future, a face point out of reach) are logged (rate-limited)
and dropped; ``stats`` counts what happened.
"""

from __future__ import annotations

import logging
import math
import threading
import time
from collections import Counter, deque
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from common.messages import GazeTarget, PeopleTracks, TrackedPerson

log = logging.getLogger(__name__)
Onset = Literal["entered", "speaking", "waving"]
ONSETS: tuple[Onset, ...] = ("entered", "speaking", "waving")


class ReflexSettings(BaseModel):
    """Config section ``reasoner.reflex`` (config file or environment)."""

    model_config = ConfigDict(extra="forbid")
    enabled: bool = Field(True, description="publish orienting targets on salient onsets between cycles")
    onsets: list[Onset] = Field(default_factory=lambda: list(ONSETS), description="onsets that trigger a reflex")
    entry_min_score: float = Field(
        0.75,
        ge=0,
        le=1.0,
        description="a newcomer seen this surely fires at first sight, before the track is confirmed",
    )
    min_interval_s: float = Field(1.0, ge=0, description="shortest time between two reflexes, in s")
    inhibit_after_cycle_s: float = Field(0.3, ge=0, description="no reflex this long after a cycle decision, in s")
    h1_hold_s: float = Field(
        2.0, ge=0, description="an H1 shift decided by the cycle is not interrupted this long, in s"
    )
    pending_s: float = Field(1.0, gt=0, description="an onset held back stays pending this long, in s")
    voice_wait_s: float = Field(0.8, gt=0, description="a voice onset waits this long for a moving mouth, in s")
    same_place_deg: float = Field(
        5.0, ge=0, description="an onset this close to the current target is no reflex, in deg"
    )
    max_age_s: float = Field(1.0, gt=0, description="tracks stamped longer ago are dropped, in s")
    max_ahead_s: float = Field(2.0, gt=0, description="tracks stamped further ahead are dropped, in s")
    max_target_m: float = Field(20.0, gt=0, description="face points farther than this are no target, in m")
    pursuit: bool = Field(True, description="follow the person looked at while they move")
    pursuit_min_speed_m_s: float = Field(0.08, ge=0, description="a face slower than this is not followed, in m/s")
    velocity_window_s: float = Field(0.5, gt=0, description="face points a velocity is fitted over, in s")
    max_lead_s: float = Field(0.3, ge=0, description="longest prediction of a followed face to now, in s")
    lost_after_s: float = Field(1.0, gt=0, description="a followed person unseen this long is no longer followed, in s")


def _angle(a: np.ndarray, b: np.ndarray) -> float:
    """Angle (deg) between two points as seen from the head's centre (the base frame's origin)."""
    na, nb = float(np.linalg.norm(a)), float(np.linalg.norm(b))
    if na < 1e-9 or nb < 1e-9:
        return 180.0
    return math.degrees(math.acos(max(-1.0, min(1.0, float(a @ b) / (na * nb)))))


@dataclass
class Pending:
    kind: Onset
    track_id: str | None  # None: a voice onset whose speaker is not known yet
    since: float  # local monotonic s when it was seen
    voice_since_ns: int | None = None


@dataclass
class Followed:
    """The person the current target is on, and their recent face points (sensor ns, m)."""

    track_id: str
    mark: int | None
    cycle: int
    label: str
    source: str
    points: deque[tuple[int, np.ndarray]] = field(default_factory=lambda: deque(maxlen=64))
    last_seen: float = 0.0


class Reflex:
    """The reflex layer's state and decisions, without the bus (see the module doc).

    ``on_tracks(msg)`` returns the targets to publish; ``on_decision(target)`` is told every
    target the cycle published. Thread-safe (the bus calls both from its threads)."""

    def __init__(self, settings: ReflexSettings | None = None, clock=time.monotonic, wall_ns=time.time_ns):  # noqa: ANN001
        self.settings = settings or ReflexSettings()
        self.clock, self.wall_ns = clock, wall_ns
        self.stats: Counter[str] = Counter()
        self._lock = threading.Lock()
        self._seen: set[str] = set()  # tracks seen (an entry is a first sight)
        self._waving: set[str] = set()
        self._voice_since: int | None = None
        self._pending: list[Pending] = []
        self._last_reflex: float | None = None
        self._last_decision: tuple[float, GazeTarget] | None = None
        self.followed: Followed | None = None
        self._warned: dict[str, float] = {}

    # ------------------------------------------------------------------ cycle decisions
    def on_decision(self, target: GazeTarget) -> None:
        """A target the cycle published: it supersedes any reflex; it is followed when a person."""
        now = self.clock()
        with self._lock:
            self._last_decision = (now, target)
            self._pending = [p for p in self._pending if p.track_id is None or p.track_id != target.track_id]
            if target.category == "person" and target.track_id:
                if self.followed is None or self.followed.track_id != target.track_id:
                    # the points come from the tracks (newer than the scene's)
                    self.followed = Followed(target.track_id, target.mark, target.cycle, target.label, "cycle")
                self.followed.mark, self.followed.cycle, self.followed.last_seen = target.mark, target.cycle, now
            elif target.point_3d is not None or target.source != "hold":
                self.followed = None

    # ------------------------------------------------------------------ tracks
    def on_tracks(self, msg: PeopleTracks) -> list[GazeTarget]:
        """Targets to publish for one tracks message (a reflex, a pursuit target, or none)."""
        s = self.settings
        now, wall = self.clock(), self.wall_ns()
        age_s = (wall - msg.stamp_ns) / 1e9
        if age_s > s.max_age_s or age_s < -s.max_ahead_s:
            self.stats["dropped_tracks"] += 1
            self._warn("stamp", f"tracks of frame {msg.frame_index} stamped {age_s:+.2f} s from now: dropped")
            return []
        people = [p for p in msg.people if self._usable(p)]
        out: list[GazeTarget] = []
        with self._lock:
            self._detect(msg, people, now)
            reflex = self._fire(msg, people, now)
            if reflex is not None:
                out.append(reflex)
            else:
                pursuit = self._pursue(msg, people, now, wall)
                if pursuit is not None:
                    out.append(pursuit)
        return out

    def _usable(self, p: TrackedPerson) -> bool:
        if p.face_3d is None:
            return True  # seen, without a point to look at
        d = math.sqrt(sum(v * v for v in p.face_3d))
        if not 0.05 <= d <= self.settings.max_target_m:
            self.stats["dropped_people"] += 1
            self._warn("reach", f"track {p.track_id}: face point {d:.3g} m from the head: ignored")
            return False
        return True

    def _detect(self, msg: PeopleTracks, people: list[TrackedPerson], now: float) -> None:
        s = self.settings
        for p in people:
            sure = p.confirmed or p.score >= s.entry_min_score
            if p.new and sure and p.track_id not in self._seen and "entered" in s.onsets:
                self._pending.append(Pending("entered", p.track_id, now))
                self.stats["onset_entered"] += 1
            if sure or not p.new:  # an unconfirmed first sight may still become an entry
                self._seen.add(p.track_id)
            if p.waving and p.track_id not in self._waving and "waving" in s.onsets:
                self._pending.append(Pending("waving", p.track_id, now))
                self.stats["onset_waving"] += 1
        self._waving = {p.track_id for p in people if p.waving}
        voice = msg.voice_since_ns
        if voice is not None and voice != self._voice_since and "speaking" in s.onsets:
            self._pending.append(Pending("speaking", None, now, voice))
            self.stats["onset_voice"] += 1
        self._voice_since = voice
        keep = []
        for p in self._pending:
            limit = s.voice_wait_s if p.track_id is None else s.pending_s
            if now - p.since <= limit:
                keep.append(p)
            else:
                self.stats[f"expired_{p.kind}"] += 1
        self._pending = keep

    def _blocked(self, now: float) -> str | None:
        s = self.settings
        if not s.enabled:
            return "disabled"
        if self._last_reflex is not None and now - self._last_reflex < s.min_interval_s:
            return "interval"
        if self._last_decision is not None:
            since, decision = now - self._last_decision[0], self._last_decision[1]
            if decision.regularity == "H1" and since < s.h1_hold_s:
                return "h1"
            if since < s.inhibit_after_cycle_s:
                return "cycle"
        return None

    def _fire(self, msg: PeopleTracks, people: list[TrackedPerson], now: float) -> GazeTarget | None:
        if not self._pending:
            return None
        by_id = {p.track_id: p for p in people}
        current = self._current_point()
        for pending in sorted(self._pending, key=lambda p: p.since):
            person = self._speaker(people) if pending.track_id is None else by_id.get(pending.track_id)
            if person is None or person.face_3d is None:
                continue  # not seen now, or no depth there: try again on the next tracks
            if self.followed is not None and person.track_id == self.followed.track_id:
                self._pending.remove(pending)
                self.stats["already_there"] += 1
                continue
            if current is not None and _angle(np.asarray(person.face_3d), current) < self.settings.same_place_deg:
                self._pending.remove(pending)
                self.stats["already_there"] += 1
                continue
            why = self._blocked(now)
            if why is not None:
                self.stats[f"held_{why}"] += 1
                return None
            self._pending.remove(pending)
            self._last_reflex = now
            self.stats[f"reflex_{pending.kind}"] += 1
            self.followed = Followed(person.track_id, None, msg.cycle, f"person {person.track_id}", "reflex")
            self.followed.last_seen = now
            self.followed.points.append((msg.stamp_ns, np.asarray(person.face_3d, float)))
            return GazeTarget(
                cycle=msg.cycle,
                track_id=person.track_id,
                category="person",
                label=f"person {person.track_id}",
                box=person.box,
                point_2d=person.face_2d,
                point_3d=person.face_3d,
                source="reflex",
                reason=f"reflex: {pending.kind} ({person.track_id})",
                latency_s=max(0.0, now - pending.since),
            )
        return None

    @staticmethod
    def _speaker(people: list[TrackedPerson]) -> TrackedPerson | None:
        """The person whose mouth moves after a voice onset (the widest open of several; the voice
        may pause between words while the onset waits)."""
        moving = [p for p in people if p.mouth_moving]
        if not moving:
            return None
        return max(moving, key=lambda p: p.mouth or 0.0)

    def _current_point(self) -> np.ndarray | None:
        f = self.followed
        if f is not None and f.points:
            return f.points[-1][1]
        if self._last_decision is not None and self._last_decision[1].point_3d is not None:
            return np.asarray(self._last_decision[1].point_3d, float)
        return None

    # ------------------------------------------------------------------ following
    def _pursue(self, msg: PeopleTracks, people: list[TrackedPerson], now: float, wall: int) -> GazeTarget | None:
        s, f = self.settings, self.followed
        if f is None:
            return None
        person = next((p for p in people if p.track_id == f.track_id), None)
        if person is None:
            if now - f.last_seen > s.lost_after_s:
                self.stats["pursuit_lost"] += 1
                self.followed = None
            return None
        f.last_seen = now
        if person.face_3d is None:
            return None
        if f.points and msg.stamp_ns <= f.points[-1][0]:
            return None  # not newer than what is known
        f.points.append((msg.stamp_ns, np.asarray(person.face_3d, float)))
        while f.points and f.points[0][0] < msg.stamp_ns - int(s.velocity_window_s * 1e9):
            f.points.popleft()
        velocity = self._velocity(f)
        if not s.pursuit or velocity is None or float(np.linalg.norm(velocity)) < s.pursuit_min_speed_m_s:
            return None
        lead = min(max((wall - msg.stamp_ns) / 1e9, 0.0), s.max_lead_s)
        t, p = f.points[-1]
        point = p + velocity * lead
        self.stats["pursuit"] += 1
        return GazeTarget(
            cycle=msg.cycle,
            mark=f.mark,
            track_id=f.track_id,
            category="person",
            label=f.label,
            box=person.box,
            point_2d=person.face_2d,
            point_3d=tuple(float(v) for v in point),
            velocity_3d=tuple(float(v) for v in velocity),
            source="pursuit",
            reason=f"following {f.track_id} at {float(np.linalg.norm(velocity)):.2f} m/s",
        )

    @staticmethod
    def _velocity(f: Followed) -> np.ndarray | None:
        """Least-squares velocity (m/s) of the face points; None with fewer than 3 or a short span."""
        if len(f.points) < 3:
            return None
        t = np.array([(a - f.points[0][0]) / 1e9 for a, _ in f.points])
        if t[-1] - t[0] < 0.15:
            return None
        x = np.stack([p for _, p in f.points])
        a = np.vstack([t, np.ones_like(t)]).T
        coef, *_ = np.linalg.lstsq(a, x, rcond=None)
        return coef[0]

    def _warn(self, what: str, text: str, every_s: float = 5.0) -> None:
        now = self.clock()
        if now - self._warned.get(what, -math.inf) >= every_s:
            self._warned[what] = now
            log.warning("reflex: %s", text)
