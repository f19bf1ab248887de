"""People's colour labels: the colour of a person's clothes read from the torso, and the
label book that keeps each track's label steady from cycle to cycle."""

from __future__ import annotations

from collections import Counter, deque

import numpy as np

from services.perception.anchors import box_region
from services.perception.models.objects import colour_name
from services.perception.models.pipeline import PersonObs

LABEL_HISTORY = 7  # a person's colour label is the most frequent of this many last readings
SKIN_CR = (133, 173)  # YCrCb chroma of skin (Chai and Ngan): the neck and hands, not clothes
SKIN_CB = (77, 127)


class LabelBook:
    """People's colour labels, each the most frequent of the track's last ``history`` readings,
    so one odd frame or a turn of the body does not rename a person. On a tie the label the
    person already has stays (else the latest reading wins): a label changes only when another
    colour is read more often."""

    def __init__(self, history: int = LABEL_HISTORY) -> None:
        self.history = history
        self.readings: dict[str, deque[str]] = {}
        self.given: dict[str, str] = {}  # the colour each track was last labelled with

    def label(self, track_id: str, colour: str | None) -> str:
        seen = self.readings.setdefault(track_id, deque(maxlen=self.history))
        if colour:
            seen.append(colour)
        if not seen:
            return "person"
        counts = Counter(seen)
        best = max(counts.values())
        given = self.given.get(track_id)
        colour = given if counts.get(given) == best else next(c for c in reversed(seen) if counts[c] == best)
        self.given[track_id] = colour
        return "person in " + colour

    def forget(self, keep: set[str]) -> None:
        for track_id in [t for t in self.readings if t not in keep]:
            del self.readings[track_id]
            self.given.pop(track_id, None)


def torso_region(shape: tuple[int, int], person: PersonObs) -> np.ndarray:
    """The chest, below the shoulders: with both shoulders in the pose, the middle half between
    them (long hair falls over the shoulders), from a quarter of the shoulder width under the
    shoulder line down 0.7 shoulder widths (at most 60% of the way to the hips); without, from
    0.3 head heights under the chin (the neck left out), a head width wide and 1.2 head
    heights deep."""
    pose = person.pose
    if pose is not None and min(pose.visibility[11], pose.visibility[12]) >= 0.5:
        left, right = pose.points[11], pose.points[12]
        sw = float(np.linalg.norm(left - right))
        if sw >= 8:
            top = max(left[1], right[1]) + sw / 4
            bottom = top + 0.7 * sw
            if min(pose.visibility[23], pose.visibility[24]) >= 0.5:
                hips = (pose.points[23][1] + pose.points[24][1]) / 2
                if hips > top + sw / 4:
                    bottom = min(bottom, top + 0.6 * (hips - top))
            mid, half = (left[0] + right[0]) / 2, max(abs(left[0] - right[0]), 0.5 * sw) / 4
            return box_region(shape, (mid - half, top, mid + half, bottom))
    x0, y0, x1, y1 = person.head_box
    hw, hh = x1 - x0, y1 - y0
    cx = (x0 + x1) / 2
    return box_region(shape, (cx - 0.5 * hw, y1 + 0.3 * hh, cx + 0.5 * hw, y1 + 1.5 * hh))


def skin(pixels: np.ndarray) -> np.ndarray:
    """Which of (N, 3) RGB pixels are skin-coloured (YCrCb chroma box)."""
    import cv2

    ycc = cv2.cvtColor(pixels.reshape(-1, 1, 3).astype(np.uint8), cv2.COLOR_RGB2YCrCb).reshape(-1, 3)
    cr, cb = ycc[:, 1], ycc[:, 2]
    return (cr >= SKIN_CR[0]) & (cr <= SKIN_CR[1]) & (cb >= SKIN_CB[0]) & (cb <= SKIN_CB[1])


def person_colour(rgb: np.ndarray, person: PersonObs) -> str | None:
    """The colour of a person's clothes: the torso region on their mask, skin-coloured pixels
    left out while enough others remain (a neck or an open collar is no shirt; an orange or
    beige shirt, mostly 'skin', keeps its pixels). None when too little of the torso is seen."""
    region = torso_region(rgb.shape[:2], person)
    if person.mask is not None:
        region &= person.mask
    if np.count_nonzero(region) < 30:
        return None
    pixels = rgb[region]
    clothes = ~skin(pixels)
    if np.count_nonzero(clothes) >= max(30, 0.3 * len(pixels)):
        pixels = pixels[clothes]
    return colour_name(pixels[::3])


def person_label(rgb: np.ndarray, person: PersonObs) -> str:
    """'person in <colour>' from the clothes of the torso (one frame; ``LabelBook`` keeps it steady)."""
    colour = person_colour(rgb, person)
    return f"person in {colour}" if colour else "person"
