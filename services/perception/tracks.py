"""perception/tracks: the people of each sampled frame (``PeopleTracks``, about ``sample_hz``).

The cycle publishes one scene per window; the fast path under it (the reasoner's reflex,
following a moving person) needs the people as they are now. After each colour frame the
worker samples, ``TrackPublisher.message`` builds one ``PeopleTracks`` from that sample
(``builder.window.samples[-1]``): per person the track id, the image box and face box, the
face centre in the base frame from the nearest depth frame (median valid depth over the inner
face box; None when missing), whether the track is new (not yet reported in a scene), its
mouth openness and whether the mouth moved lately, whether a hand is raised and moving (a
wave, when the pose model runs), and, for the whole frame, the start of the voice segment open
on the audio. It only reads the builder's state; nothing of the cycle changes.
"""

from __future__ import annotations

import logging
from collections.abc import Iterable
from typing import Any

import numpy as np

from common.errors import RejectedInput
from common.messages import DepthFrame, PeopleTracks, TrackedPerson

log = logging.getLogger(__name__)
MOUTH_SPAN_S = 0.5  # mouth openness over this long tells whether the mouth moves
MOUTH_MOVING = 0.06  # range of openness over that span that counts as moving
WAVE_SAMPLES = 5  # samples of a person the wave is looked for in


def _clip(value: float, low: float, high: float) -> float:
    return float(min(max(value, low), high))


class TrackPublisher:
    """Builds a ``PeopleTracks`` per new sample of a ``CycleBuilder`` (see the module doc)."""

    def __init__(self, builder: Any, depth_match_s: float = 0.1):
        self.builder = builder
        self.depth_match_ns = int(depth_match_s * 1e9)
        self._last: Any = None  # the sample last published
        self._recent: dict[str, list[Any]] = {}  # track -> its last PersonObs (wave)
        self.published = 0

    def latest(self) -> Any:
        """The newest sample of the open window, None when there is none or it was published."""
        window = self.builder.window
        if window is None or not window.samples:
            return None
        sample = window.samples[-1]
        return None if sample is self._last else sample

    def message(self) -> PeopleTracks | None:
        """The tracks of the newest sample not yet published (None: nothing new)."""
        sample = self.latest()
        if sample is None:
            return None
        self._last = sample
        analysis, frame = sample.analysis, sample.frame
        h, w = sample.rgb.shape[:2]
        depth_m = self._depth(frame, w, h)
        camera = self._camera(w, h)
        tracker = self.builder.pipeline.people_tracker
        voice = self._voice_since()
        people = []
        for person in analysis.people:
            track = tracker.get(person.track_id)
            people.append(self._person(person, track, depth_m, camera, w, h, frame.stamp_ns, voice is not None))
        live = {p.track_id for p in analysis.people}
        self._recent = {k: v for k, v in self._recent.items() if k in live}
        window = self.builder.window
        self.published += 1
        return PeopleTracks(
            stamp_ns=frame.stamp_ns,
            frame_index=frame.index,
            cycle=window.cycle if window is not None else 0,
            image_width=w,
            image_height=h,
            voice_since_ns=voice,
            people=people,
        )

    # ------------------------------------------------------------------ parts
    def _person(self, person, track, depth_m, camera, w: int, h: int, stamp_ns: int, voice: bool) -> TrackedPerson:  # noqa: ANN001
        from services.perception.anchors import anchor, face_region

        box = tuple(_clip(v, -1e4, 1e4) for v in person.box)
        face = tuple(_clip(v, -1e4, 1e4) for v in person.head_box)
        centre = ((face[0] + face[2]) / 2, (face[1] + face[3]) / 2)
        point = None
        if depth_m is not None and camera is not None:
            try:
                a = anchor(depth_m, face_region((h, w), face, None), centre, camera)
                point = a.point_base
            except (ValueError, IndexError) as exc:
                log.debug("no face point for %s: %s", person.track_id, exc)
        mouth = person.landmarks.mouth_openness if person.landmarks is not None else None
        recent = self._recent.setdefault(person.track_id, [])
        recent.append(person)
        del recent[:-WAVE_SAMPLES]
        return TrackedPerson(
            track_id=person.track_id,
            box=box,
            face_box=face if person.face is not None else None,
            face_2d=centre,
            face_3d=point if point is not None and all(np.isfinite(point)) else None,
            new=track is not None and not track.reported,
            first_seen_ns=track.first_seen_ns if track is not None else stamp_ns,
            confirmed=track is None or track.hits >= getattr(self.builder.pipeline.people_tracker, "min_hits", 1),
            mouth=_clip(mouth, 0.0, 10.0) if mouth is not None and np.isfinite(mouth) else None,
            mouth_moving=self._mouth_moving(person.track_id, stamp_ns),
            voice=voice,
            waving=self._waving(recent) if self.builder.pipeline.pose is not None else None,
            score=_clip(person.score, 0.0, 1.0),
        )

    def _mouth_moving(self, track_id: str, stamp_ns: int) -> bool:
        series = self.builder.mouths.get(track_id)
        if not series:
            return False
        since = stamp_ns - int(MOUTH_SPAN_S * 1e9)
        values = [v for t, v in series if t >= since]
        return len(values) >= 2 and max(values) - min(values) >= MOUTH_MOVING

    @staticmethod
    def _waving(recent: list[Any]) -> bool:
        from services.perception.events import is_waving

        return len(recent) >= 3 and is_waving(recent)

    def _voice_since(self) -> int | None:
        """Start of the voice segment open on the audio now (the speech tracker's streaming VAD)."""
        voice = getattr(self.builder.speech, "_voice", None)
        start = getattr(voice, "open_start_ns", None) if voice is not None else None
        return int(start) if isinstance(start, (int, np.integer)) and start >= 0 else None

    def _camera(self, w: int, h: int) -> Any:
        try:
            return self.builder.camera_for(w, h)
        except (RejectedInput, ValueError) as exc:
            log.debug("no camera for the tracks: %s", exc)
            return None

    def _depth(self, frame: Any, w: int, h: int) -> np.ndarray | None:
        """Depth (m) of the colour frame: the same index, else the nearest within the match (quietly None)."""
        from services.perception.camera import depth_for_color

        frames: Iterable[DepthFrame] = list(self.builder.depth)
        near = [d for d in frames if d.index == frame.index or abs(d.stamp_ns - frame.stamp_ns) <= self.depth_match_ns]
        if not near:
            return None
        best = min(near, key=lambda d: (d.index != frame.index, abs(d.stamp_ns - frame.stamp_ns)))
        try:
            return depth_for_color(best, w, h)
        except RejectedInput:
            return None
