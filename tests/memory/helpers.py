"""Small builders shared by the memory tests."""

from __future__ import annotations

from common.messages import Candidate, GazeTarget, SceneEvent, SceneObservation


def scene(
    cycle: int, stamp_ns: int | None = None, image: bytes | None = b"\xff\xd8jpeg", text: str = ""
) -> SceneObservation:
    cand = Candidate(
        mark=1,
        category="person",
        track_id="t1",
        label="alice",
        box=(10, 10, 50, 90),
        face_box=(20, 10, 40, 30),
        point_2d=(30, 20),
        point_3d=(1.0, 0.2, 0.1),
    )
    events = [SceneEvent(type="speaking", actor="t1", actor_mark=1, text=text)] if text else []
    return SceneObservation(
        cycle=cycle,
        stamp_ns=stamp_ns or 1_000_000 + cycle,
        description=f"cycle {cycle}",
        candidates=[cand],
        events=events,
        transcript=text,
        image=image,
    )


def target(cycle: int, stamp_ns: int | None = None) -> GazeTarget:
    return GazeTarget(
        cycle=cycle,
        stamp_ns=stamp_ns or 2_000_000 + cycle,
        mark=1,
        track_id="t1",
        category="person",
        label="alice",
        regularity="H3",
        point_3d=(1.0, 0.2, 0.1),
        source="rules",
    )
