"""Prompt synthesis: the text prompt T_t^p and the visual prompt I_t^p of a cycle.

The text fuses the regularities (system template), the current mark-indexed description, the
previous target and the k-cycle history of dialogue and events; the visual prompt is the current
marked image, optionally the previous one. Templates live in ``templates/<version>/`` as
``string.Template`` files, never in code.
"""

from __future__ import annotations

import base64
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path
from string import Template

from common.errors import ConfigError
from common.messages import GazeTarget, HistoryEntry, InteractionHistory, SceneEvent, SceneObservation
from common.scene import describe

TEMPLATES = Path(__file__).resolve().parent / "templates"


@dataclass(frozen=True)
class Templates:
    version: str
    system: Template
    user: Template


@lru_cache(maxsize=8)
def load_templates(version: str = "gaze-v1") -> Templates:
    """The system and user templates of one version (cached)."""
    folder = TEMPLATES / version
    try:
        return Templates(
            version, Template((folder / "system.md").read_text()), Template((folder / "user.md").read_text())
        )
    except OSError:
        known = sorted(p.name for p in TEMPLATES.iterdir() if p.is_dir())
        raise ConfigError(f"reasoner.template: unknown prompt template {version!r}; known: {known}") from None


@dataclass
class Prompt:
    """What is sent to the VLM for one cycle."""

    system: str
    text: str
    images: list[bytes] = field(default_factory=list)  # JPEG, current first
    marks: list[int] = field(default_factory=list)
    template: str = ""

    def messages(self, detail: str = "low") -> list[dict]:
        """OpenAI chat-completions messages, images as data URLs."""
        content: list[dict] = [{"type": "text", "text": self.text}]
        for jpeg in self.images:
            url = "data:image/jpeg;base64," + base64.b64encode(jpeg).decode("ascii")
            content.append({"type": "image_url", "image_url": {"url": url, "detail": detail}})
        return [{"role": "system", "content": self.system}, {"role": "user", "content": content}]


def _names(scene: SceneObservation) -> dict[str, str]:
    """track id -> how to call it now ("[3] person 'alice'")."""
    return {c.track_id: f"[{c.mark}] {c.category} '{c.label or c.category}'" for c in scene.candidates}


def _who(track: str | None, names: dict[str, str]) -> str:
    if not track:
        return "someone"
    return names.get(track, f"track {track} (not in view now)")


def _event_line(event: SceneEvent, names: dict[str, str]) -> str:
    actor = _who(event.actor, names)
    target = _who(event.target_track, names) if event.target_track else None
    phrases = {
        "entered": "entered the scene",
        "left": "left the scene",
        "waving": "waved",
        "pointing": f"pointed at {target}" if target else "pointed",
        "looking": f"looked at {target}" if target else "looked away",
        "speaking": f'said "{event.text}"' if event.text else "spoke",
    }
    return f"{actor} {phrases[event.type]}"


def _entry_line(entry: HistoryEntry, names: dict[str, str]) -> str:
    parts = [_event_line(e, names) for e in entry.events]
    if entry.transcript and not any(e.type == "speaking" and e.text for e in entry.events):
        parts.append(f'heard "{entry.transcript}"')
    if entry.target_track:
        label = f" '{entry.target_label}'" if entry.target_label else ""
        parts.append(
            f"robot looked at {_who(entry.target_track, names)}{label if entry.target_track not in names else ''}"
        )
    return f"- cycle {entry.cycle}: " + ("; ".join(parts) if parts else "nothing happened")


def _previous(target: GazeTarget | None, names: dict[str, str]) -> str:
    if target is None or target.track_id is None:
        return "nothing yet"
    where = names.get(target.track_id)
    if where is None:
        return f"track {target.track_id} '{target.label}', which is not in view now"
    return f"{where} (track {target.track_id}), chosen in cycle {target.cycle}"


def build_prompt(
    scene: SceneObservation,
    history: InteractionHistory | None = None,
    template: str = "gaze-v1",
    cycle_s: float = 1.5,
    previous_image: bool = False,
) -> Prompt:
    """The text and visual prompt of one cycle (history may be None: the memory did not answer)."""
    tpl = load_templates(template)
    names = _names(scene)
    marks = sorted(c.mark for c in scene.candidates)
    entries = history.entries if history else []
    lines = [_entry_line(e, names) for e in entries] or ["- (no history available)"]
    images = [scene.image] if scene.image else []
    prev_scene = history.previous_scene if history else None
    if previous_image and prev_scene is not None and prev_scene.image:
        images.append(prev_scene.image)
    note = {
        0: "No image is available this cycle; rely on the description.",
        1: "The image shows the current marked frame.",
        2: "The first image is the current marked frame; the second the previous cycle's (its marks differ).",
    }
    values = {
        "cycle_s": f"{cycle_s:g}",
        "cycle": scene.cycle,
        "marks": ", ".join(str(m) for m in marks) or "none",
        "description": scene.description or describe(scene),
        "previous_target": _previous(history.previous_target if history else None, names),
        "k": history.k if history else 0,
        "history": "\n".join(lines),
        "image_note": note[min(len(images), 2)],
    }
    return Prompt(tpl.system.substitute(values), tpl.user.substitute(values), images, marks, tpl.version)
