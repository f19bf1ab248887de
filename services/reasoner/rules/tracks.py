"""Track identity and bookkeeping: what the reasoner remembers of each tracked entity.

Track switches of the tracker are undone by position: a new person track that appears where
a lost track was seen lately takes the lost track's identity (not a newcomer).
"""

from __future__ import annotations

import math

from common.messages import Candidate, SceneObservation
from services.reasoner.rules.context import Part
from services.reasoner.rules.model import LABEL_MEMORY, TrackInfo


class TrackBook(Part):
    """Maps this cycle's candidates to canonical tracks and keeps their last known place and labels."""

    def update(self, scene: SceneObservation) -> None:
        st = self.state
        lost = self._lost_people(scene)
        st.present = {}
        for cand in scene.candidates:
            canon = self._identify(cand, lost, scene.cycle)
            st.present[canon] = cand
            info = st.tracks.get(canon)
            if info is None:
                info = TrackInfo(canon, cand.category, cand.label, scene.cycle, scene.cycle)
                st.tracks[canon] = info
            info.last_seen, info.label, info.confidence = scene.cycle, cand.label, cand.confidence
            info.recent_labels = [*info.recent_labels[-(LABEL_MEMORY - 1) :], cand.label]
            info.point_2d, info.box = cand.point_2d, cand.box
            if cand.point_3d is not None:
                info.point_3d, info.point_3d_cycle = cand.point_3d, scene.cycle

    def _lost_people(self, scene: SceneObservation) -> list[TrackInfo]:
        """People seen lately whose tracks are not in this scene (candidates for re-identification)."""
        st = self.state
        here = {self.ctx.canonical(c.track_id) for c in scene.candidates}
        return [
            t
            for t in st.tracks.values()
            if t.category == "person" and t.track not in here and scene.cycle - t.last_seen <= self.settings.reid_window
        ]

    def _identify(self, cand: Candidate, lost: list[TrackInfo], cycle: int) -> str:
        st = self.state
        known = self.ctx.canonical(cand.track_id)
        if known in st.tracks or cand.category != "person":
            return known
        match = next((t for t in lost if self._same_place(t, cand)), None)
        if match is not None:
            st.alias[cand.track_id] = match.track
            lost.remove(match)
            return match.track
        return known

    def _same_place(self, info: TrackInfo, cand: Candidate) -> bool:
        if info.point_3d is not None and cand.point_3d is not None:
            return math.dist(info.point_3d, cand.point_3d) <= self.settings.reid_distance_m
        return math.dist(info.point_2d, cand.point_2d) <= self.settings.reid_pixels
