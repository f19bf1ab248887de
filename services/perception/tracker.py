"""Stable ids across frames and cycles: Hungarian assignment on box overlap and centre distance.

A track survives ``max_age_s`` seconds (sensor time) without a detection, so a person who is
briefly occluded, turns away or blinks out of the detector keeps their id; a detection that
matches no live track starts a new one. A track counts as confirmed after ``min_hits``
detections, which keeps one-frame false positives out of the scene. A track may carry its
own ``max_age_s`` (people found by their body alone are seen once per cycle, not every frame).
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, field

import numpy as np

from services.perception.models.base import Box, box_centre, box_iou

GATED = 1e6  # cost of a pair that may not match


@dataclass
class Track:
    """One tracked instance; stamps are sensor time in nanoseconds."""

    id: str
    box: Box
    first_seen_ns: int
    last_seen_ns: int
    label: str = ""
    hits: int = 1
    reported: bool = False  # has appeared in a published scene
    data: dict = field(default_factory=dict)
    max_age_s: float | None = None  # overrides the tracker's

    def age_s(self, now_ns: int) -> float:
        return (now_ns - self.last_seen_ns) / 1e9


def _diagonal(box: Box) -> float:
    return math.hypot(box[2] - box[0], box[3] - box[1])


def match_cost(
    track: Track, box: Box, label: str, max_centre_dist: float, min_iou: float, min_scale_px: float = 1.0
) -> float:
    """0 for a perfect match; GATED when the pair is too far apart to be the same instance.
    Centre distance is in box diagonals, at least ``min_scale_px`` (small boxes of a moving
    person, seen every few frames, move more than their own size)."""
    iou = box_iou(track.box, box)
    (tx, ty), (bx, by) = box_centre(track.box), box_centre(box)
    scale = max(min_scale_px, 0.5 * (_diagonal(track.box) + _diagonal(box)))
    dist = math.hypot(tx - bx, ty - by) / scale
    if iou < min_iou and dist > max_centre_dist:
        return GATED
    size_ratio = _diagonal(box) / max(1.0, _diagonal(track.box))
    if not 0.5 <= size_ratio <= 2.0:
        return GATED
    penalty = 0.3 if label and track.label and label != track.label else 0.0
    return (1.0 - iou) + 0.5 * dist + penalty


class Tracker:
    """Multi-object tracker of one category (ids ``<prefix><n>``)."""

    def __init__(
        self,
        prefix: str = "P",
        max_age_s: float = 1.0,
        min_hits: int = 2,
        min_iou: float = 0.1,
        max_centre_dist: float = 1.0,
        min_scale_px: float = 1.0,
    ):
        self.prefix = prefix
        self.max_age_s = max_age_s
        self.min_hits = min_hits
        self.min_iou = min_iou
        self.max_centre_dist = max_centre_dist
        self.min_scale_px = min_scale_px
        self.tracks: dict[str, Track] = {}
        self._removed: list[Track] = []
        self._ids = itertools.count(1)

    def update(
        self, boxes: list[Box], stamp_ns: int, labels: list[str] | None = None, exclude: set[str] | None = None
    ) -> list[str]:
        """Assign each detection a track id (new tracks as needed); drop tracks gone too long.
        Tracks in ``exclude`` (already matched in this frame) take no detection."""
        labels = labels or [""] * len(boxes)
        self._expire(stamp_ns)
        live = [t for t in self.tracks.values() if not exclude or t.id not in exclude]
        ids: list[str | None] = [None] * len(boxes)
        if live and boxes:
            ids = self._assign(live, boxes, labels)
        for i, box in enumerate(boxes):
            if ids[i] is None:
                track = Track(f"{self.prefix}{next(self._ids)}", box, stamp_ns, stamp_ns, labels[i])
                self.tracks[track.id] = track
                ids[i] = track.id
            else:
                track = self.tracks[ids[i]]
                track.box, track.last_seen_ns, track.label = box, stamp_ns, labels[i] or track.label
                track.hits += 1
        return [i for i in ids if i is not None]

    def _assign(self, live: list[Track], boxes: list[Box], labels: list[str]) -> list[str | None]:
        from scipy.optimize import linear_sum_assignment

        cost = np.array(
            [
                [
                    match_cost(t, b, lab, self.max_centre_dist, self.min_iou, self.min_scale_px)
                    for b, lab in zip(boxes, labels)
                ]
                for t in live
            ]
        )
        rows, cols = linear_sum_assignment(cost)
        ids: list[str | None] = [None] * len(boxes)
        for r, c in zip(rows, cols):
            if cost[r, c] < GATED:
                ids[c] = live[r].id
        return ids

    def _expire(self, stamp_ns: int) -> None:
        for tid in [tid for tid, t in self.tracks.items() if t.age_s(stamp_ns) > (t.max_age_s or self.max_age_s)]:
            self._removed.append(self.tracks.pop(tid))

    def expire(self, stamp_ns: int) -> None:
        """Drop tracks unseen for more than ``max_age_s`` at ``stamp_ns`` (no detections needed)."""
        self._expire(stamp_ns)

    def pop_removed(self) -> list[Track]:
        """Tracks removed since the last call."""
        removed, self._removed = self._removed, []
        return removed

    def confirmed(self, track_id: str) -> bool:
        track = self.tracks.get(track_id)
        return track is not None and track.hits >= self.min_hits

    def get(self, track_id: str) -> Track | None:
        return self.tracks.get(track_id)
