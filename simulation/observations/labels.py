"""Candidate labels in perception's style (``NoiseConfig.label_style = "perception"``).

* ``scenario`` (default): objects carry their scenario labels ("red cup"), people their ids
  (when ``names_known``), as a detector with class names and enrolled face recognition would.
* ``perception``: what the perception service's models produce. Objects are named by the depth
  segmenter, by size and colour: ``"<small|medium|large> <colour> object"`` (size from
  ``size_m`` with a relative measurement error ``size_noise``, bins below 0.08 m and above
  0.20 m; colour from the object's ``color``, else the first colour word of its label, else the
  colour the scenario renderer draws that kind in, else grey). People are named by the colour
  of their clothes: ``"person in <colour>"``, from a colour word in ``appearance``, else the
  suit colour the renderer gives the person (orange, blue, green, purple by the appearance
  variant or the person's index). Each cycle a colour is misnamed as a neighbouring one with
  ``colour_confusion``. Spurious detections are ``"person"`` and ``"<size> <colour> object"``.
"""

from __future__ import annotations

import random

from common.scenario import Scenario
from simulation.observations.camera import View
from simulation.observations.noise import NoiseConfig

# perception-style labels: the colour words of perception's colour namer and its likely confusions
COLOUR_NEIGHBOURS = {
    "red": ("orange", "pink", "brown"),
    "orange": ("red", "yellow", "brown"),
    "yellow": ("orange", "green"),
    "green": ("cyan", "yellow"),
    "cyan": ("blue", "green"),
    "blue": ("cyan", "purple"),
    "purple": ("pink", "blue"),
    "pink": ("red", "purple"),
    "white": ("grey",),
    "grey": ("white", "black"),
    "black": ("grey", "brown"),
    "brown": ("orange", "red", "black"),
}
COLOUR_SYNONYMS = {"gray": "grey", "violet": "purple", "gold": "yellow", "silver": "grey", "beige": "white"}
# colour the scenario renderer draws a kind of object in when its label names no colour
KIND_COLOURS = {
    "cup": "red",
    "mug": "red",
    "coffee": "red",
    "glass": "white",
    "book": "blue",
    "notebook": "green",
    "bottle": "green",
    "ball": "orange",
    "apple": "red",
    "orange": "orange",
    "box": "brown",
    "block": "yellow",
    "cube": "yellow",
    "phone": "black",
}
SUIT_COLOURS = ("orange", "blue", "green", "purple")  # the renderer's person variants, by index
SMALL_M, LARGE_M = 0.08, 0.20  # perception's size bins (largest extent)


class PerceptionLabels:
    """Names candidates as perception's models would, drawing its noise from ``prng``."""

    def __init__(self, scenario: Scenario, noise: NoiseConfig, prng: random.Random):
        self.noise = noise
        self.prng = prng
        self.colours = entity_colours(scenario)

    def label(self, v: View) -> str:
        if v.category == "person":
            return f"person in {self._seen_colour(self.colours[v.entity])}" if v.entity else "person"
        colour = self.colours.get(v.entity) or self.prng.choice(sorted(COLOUR_NEIGHBOURS))
        size = max(0.0, v.size_m * (1.0 + self.prng.gauss(0.0, self.noise.size_noise)))
        word = "small" if size < SMALL_M else "large" if size > LARGE_M else "medium"
        return f"{word} {self._seen_colour(colour)} object"

    def _seen_colour(self, colour: str) -> str:
        if self.prng.random() < self.noise.colour_confusion:
            return self.prng.choice(COLOUR_NEIGHBOURS.get(colour, ("grey",)))
        return colour


def entity_colours(scenario: Scenario) -> dict[str, str]:
    """Clothing colour of each person and colour of each object, as perception would see them."""
    out = {}
    for index, person in enumerate(scenario.people):
        hint = colour_word(person.appearance or "")
        variant = index
        if person.appearance and person.appearance.rsplit("-", 1)[-1].isdigit():
            variant = int(person.appearance.rsplit("-", 1)[-1])
        out[person.id] = hint or SUIT_COLOURS[variant % len(SUIT_COLOURS)]
    for obj in scenario.objects:
        kind = next((KIND_COLOURS[w] for w in reversed(obj.label.lower().split()) if w in KIND_COLOURS), "grey")
        out[obj.id] = colour_word(obj.color or "") or colour_word(obj.label) or kind
    return out


def colour_word(text: str) -> str | None:
    """The first colour word of a text, in perception's colour vocabulary, or None."""
    for word in text.lower().replace("-", " ").split():
        word = COLOUR_SYNONYMS.get(word, word)
        if word in COLOUR_NEIGHBOURS:
            return word
    return None
