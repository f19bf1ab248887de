"""Scene composition at a window's end: the marked candidates of the final frame (people and
objects with their 3-D anchors and labels), the events of the window (pointing, looking,
waving, entering), who is speaking, and the scene's words for recognition."""

from __future__ import annotations

from typing import Any

import numpy as np

from common.geometry import PinholeCamera
from common.messages import Candidate, SceneEvent
from services.perception.anchors import Anchor, anchor, face_region, upper_body_region
from services.perception.events import EventSettings, HeldPoint, Target, find_events
from services.perception.labels import LabelBook, person_colour
from services.perception.models.pipeline import FrameAnalysis, FramePipeline
from services.perception.window import Window

Anchors = dict[int, tuple[Anchor, np.ndarray | None, np.ndarray | None]]  # mark -> anchor, mask, core


class MarkBook:
    """Marks that stay with their track from cycle to cycle; a new track takes the lowest free one."""

    def __init__(self) -> None:
        self.marks: dict[str, int] = {}

    def assign(self, track_ids: list[str]) -> dict[str, int]:
        previous = self.marks
        kept = {t: previous[t] for t in track_ids if t in previous}
        freed = set(previous.values()) - set(kept.values())  # not reused in the cycle they are freed
        taken = set(kept.values()) | freed
        out = dict(kept)
        n = 1
        for t in track_ids:
            if t in out:
                continue
            while n in taken:
                n += 1
            out[t] = n
            taken.add(n)
        self.marks = out
        return out


class SceneComposer:
    """Candidates, events and speakers of a window's scene; the marks and labels it keeps over
    the tracks. ``settings`` are perception's (cycle, event thresholds, ``announce_initial``)."""

    def __init__(self, settings: Any, pipeline: FramePipeline):
        s = self.settings = settings
        self.pipeline = pipeline
        self.marks = MarkBook()
        self.labels = LabelBook()
        self.events = EventSettings(
            s.look_max_deg,
            s.point_max_deg,
            s.min_event_fraction,
            s.wave_min_amplitude,
            point_min_samples=s.point_min_samples,
            point_min_hold_s=s.point_min_hold_s,
            point_carry_s=s.point_carry_s,
            look_eye_lead_deg=s.look_eye_lead_deg,
        )
        self.points: dict[int, dict[str, HeldPoint]] = {}  # points held at the end of a window, by cycle

    def onset(self, w: Window, stamp_ns: int) -> float:
        return round(min(max(0.0, (stamp_ns - w.start_ns) / 1e9), self.settings.cycle_s), 3)

    def candidates(
        self, w: Window, analysis: FrameAnalysis, rgb: np.ndarray, depth_m: np.ndarray | None, camera: PinholeCamera
    ) -> tuple[list[Candidate], Anchors]:
        tracker = self.pipeline.people_tracker
        few_samples = len(w.samples) < tracker.min_hits
        people = [p for p in analysis.people if few_samples or tracker.confirmed(p.track_id)]
        objects = analysis.objects
        marks = self.marks.assign([p.track_id for p in people] + [o.track_id for o in objects])
        shape = rgb.shape[:2]
        out: list[Candidate] = []
        anchors: dict[int, tuple[Anchor, np.ndarray | None, np.ndarray | None]] = {}  # mark -> anchor, mask, core
        for p in people:
            head = p.head_box
            point = ((head[0] + head[2]) / 2, (head[1] + head[3]) / 2)
            # a person found by their body alone: the depth of the head and chest on their mask
            region = face_region(shape, head, p.mask) if p.face is not None else upper_body_region(shape, head, p.mask)
            a = anchor(depth_m, region, point, camera)
            mark = marks[p.track_id]
            anchors[mark] = (a, p.mask, upper_body_region(shape, head, p.mask) if p.mask is not None else None)
            out.append(
                Candidate(
                    mark=mark,
                    category="person",
                    track_id=p.track_id,
                    label=self.labels.label(p.track_id, person_colour(rgb, p)),
                    box=p.box,
                    face_box=p.face.box if p.face is not None else None,
                    point_2d=point,
                    point_3d=a.point_base,
                    depth_valid=a.valid,
                    confidence=min(1.0, max(0.0, p.score)),
                )
            )
        for o in objects:
            d = o.detection
            point = ((d.box[0] + d.box[2]) / 2, (d.box[1] + d.box[3]) / 2)
            a = anchor(depth_m, d.mask, point, camera)
            mark = marks[o.track_id]
            anchors[mark] = (a, d.mask, None)
            out.append(
                Candidate(
                    mark=mark,
                    category="object",
                    track_id=o.track_id,
                    label=d.label,
                    box=d.box,
                    point_2d=point,
                    point_3d=a.point_base,
                    depth_valid=a.valid,
                    confidence=min(1.0, max(0.0, d.score)),
                )
            )
        out.sort(key=lambda c: c.mark)
        return out, anchors

    def events_of(
        self,
        w: Window,
        analysis: FrameAnalysis,
        candidates: list[Candidate],
        anchors: Anchors,
        camera: PinholeCamera,
        published: int,
    ) -> list[SceneEvent]:
        """The window's events among the candidates (the window's samples lifted to 3-D first);
        ``published``: scenes published so far (none: people already there have not entered)."""
        targets = [Target(c.mark, c.track_id, c.point_2d, anchors[c.mark][0].point_cam) for c in candidates]
        robot = Target(
            0, "robot", (camera.cx, camera.cy), tuple(float(v) for v in np.linalg.inv(camera.T_base_cam)[:3, 3])
        )
        face_depths = {c.track_id: anchors[c.mark][0].depth_m for c in candidates if c.category == "person"}
        samples = [s.analysis for s in w.samples]
        if analysis not in samples:
            samples.append(analysis)
        findings = find_events(
            samples,
            targets + [robot],
            face_depths,
            (camera.fx, camera.fy, camera.cx, camera.cy),
            w.start_ns,
            self.events,
            self.points.get(w.cycle - 1),
        )
        self.points = {c: p for c, p in self.points.items() if c >= w.cycle - 1}
        self.points[w.cycle] = {
            f.actor: HeldPoint(f.side, f.target.track_id if f.target else None, w.start_ns + round(f.until_s * 1e9))
            for f in findings
            if f.type == "pointing" and f.side is not None and f.until_s is not None
        }
        by_track = {c.track_id: c for c in candidates}
        events = []
        for f in findings:
            actor = by_track.get(f.actor)
            if actor is None or (f.target is not None and f.target.track_id == "robot"):
                continue  # not marked in the final frame; looking at the robot has no mark to name
            events.append(
                SceneEvent(
                    type=f.type,
                    actor=f.actor,
                    actor_mark=actor.mark,
                    target_mark=f.target.mark if f.target else None,
                    target_track=f.target.track_id if f.target else None,
                    onset_s=round(f.onset_s, 3),
                    confidence=f.confidence,
                )
            )
        events += self.entered(w, candidates, published)
        return events

    def entered(self, w: Window, candidates: list[Candidate], published: int) -> list[SceneEvent]:
        if published == 0 and not self.settings.announce_initial:
            return []
        out = []
        for c in candidates:
            track = self.pipeline.people_tracker.get(c.track_id)
            if c.category == "person" and track is not None and not track.reported:
                out.append(
                    SceneEvent(
                        type="entered", actor=c.track_id, actor_mark=c.mark, onset_s=self.onset(w, track.first_seen_ns)
                    )
                )
        return out

    def speaking(self, w: Window, speech: Any, candidates: list[Candidate]) -> list[SceneEvent]:
        by_track = {c.track_id: c for c in candidates if c.category == "person"}
        texts: dict[str, list[str]] = {}
        for text, speaker, _ in speech.texts:
            if speaker in by_track:
                texts.setdefault(speaker, []).append(text)
        speakers = dict.fromkeys(([speech.speaker] if speech.speaker in by_track else []) + list(texts))
        onset = self.onset(w, speech.voiced[0][0]) if speech.voiced else 0.0
        return [
            SceneEvent(
                type="speaking",
                actor=t,
                actor_mark=by_track[t].mark,
                text=" ".join(texts.get(t, [])) or None,
                onset_s=onset,
            )
            for t in speakers
        ]

    @staticmethod
    def vocabulary(candidates: list[Candidate]) -> list[str]:
        """Words of this scene worth favouring in recognition: a detector's class names ("cup")
        whole, and the colour and size words of the depth segmenter's descriptions and of the
        people's labels ("small red object", "person in blue" → small, red, blue). The
        configured vocabulary and everyday object names are added by the speech tracker."""
        from services.perception.audio.asr import scene_words

        named = {c.label for c in candidates if c.category == "object" and c.label and not c.label.endswith(" object")}
        return sorted(named | set(scene_words(c.label for c in candidates if c.label)))
