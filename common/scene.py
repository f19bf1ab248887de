"""The mark-indexed interaction description T_t^{i,*}, rendered from a SceneObservation.

Perception fills ``SceneObservation.description`` with it and the reasoner's simulator does the
same, so a VLM reads one wording whichever produced the scene.
"""

from __future__ import annotations

import math
from collections import defaultdict
from collections.abc import Callable

from common.messages import Candidate, SceneEvent, SceneObservation

_PHRASES: dict[str, Callable[[SceneEvent], str]] = {
    "entered": lambda e: "entered the scene",
    "left": lambda e: "left the scene",
    "waving": lambda e: "is waving",
    "pointing": lambda e: f"is pointing at [{e.target_mark}]" if e.target_mark else "is pointing",
    "looking": lambda e: f"is looking at [{e.target_mark}]" if e.target_mark else "is looking away",
    "speaking": lambda e: f'is speaking: "{e.text}"' if e.text else "is speaking",
}


def _where(c: Candidate) -> str:
    if c.point_3d is None:
        return "distance unknown (no depth)"
    x, y, z = c.point_3d
    side = "left" if y > 0.05 else "right" if y < -0.05 else "ahead"
    return f"{math.sqrt(x * x + y * y + z * z):.1f} m away, {side}"


def event_phrase(event: SceneEvent) -> str:
    return _PHRASES[event.type](event)


def describe(scene: SceneObservation) -> str:
    """Plain-text description: one line per mark, with what each person did this cycle."""
    by_actor: dict[str, list[SceneEvent]] = defaultdict(list)
    for event in scene.events:
        by_actor[event.actor].append(event)
    lines = [f"Cycle {scene.cycle}: {len(scene.candidates)} marked candidates."]
    for c in sorted(scene.candidates, key=lambda c: c.mark):
        name = c.label or c.category
        line = f"[{c.mark}] {c.category} '{name}' (track {c.track_id}), {_where(c)}"
        actions = [event_phrase(e) for e in by_actor.get(c.track_id, [])]
        if actions:
            line += "; " + "; ".join(actions)
        lines.append(line + ".")
    gone = [e for e in scene.events if e.type == "left" and scene.candidate(e.actor_mark or -1) is None]
    for e in gone:
        lines.append(f"Track {e.actor} left the scene.")
    if scene.transcript:
        lines.append(f'Heard this cycle: "{scene.transcript}"')
    return "\n".join(lines)
