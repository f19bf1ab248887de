"""Set-of-Mark: one mark per instance, at an interior point, labels never overlapping."""

from __future__ import annotations

import cv2
import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from services.perception.marks import (
    PALETTE,
    MarkInstance,
    draw_marks,
    interior_point,
    overlaps,
    place_labels,
    text_colour,
)


def _rects_disjoint(rects):
    return all(not overlaps(a, b) for i, a in enumerate(rects) for b in rects[i + 1 :])


def test_interior_point_of_a_ring_lies_on_the_ring():
    mask = np.zeros((200, 200), np.uint8)
    cv2.circle(mask, (100, 100), 80, 1, -1)
    cv2.circle(mask, (100, 100), 50, 0, -1)  # the centre is a hole: a box centre would miss the mask
    u, v = interior_point(mask.astype(bool), (20, 20, 180, 180))
    assert mask[v, u] == 1
    assert 55 <= np.hypot(u - 100, v - 100) <= 75  # in the middle of the ring's width


def test_interior_point_is_farthest_from_the_border():
    mask = np.zeros((100, 300), bool)
    mask[20:80, 10:290] = True
    u, v = interior_point(mask, (10, 20, 290, 80))
    assert 45 <= v <= 55 and 140 <= u <= 160  # on the ridge, at its middle


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.lists(st.tuples(st.integers(0, 639), st.integers(0, 479)), min_size=1, max_size=30))
def test_labels_never_overlap_and_stay_inside(anchors):
    sizes = [(24, 18)] * len(anchors)
    rects = place_labels(anchors, sizes, 640, 480)
    assert len(rects) == len(anchors)
    assert _rects_disjoint(rects)
    for (x0, y0, x1, y1), (w, h) in zip(rects, sizes):
        assert 0 <= x0 and x1 <= 640 and 0 <= y0 and y1 <= 480
        assert (x1 - x0, y1 - y0) == (w, h)


def test_a_free_label_sits_on_its_anchor():
    (rect,) = place_labels([(300, 200)], [(20, 16)], 640, 480)
    assert rect[0] <= 300 < rect[2] and rect[1] <= 200 < rect[3]


def test_draw_marks_on_crowded_real_image(astronaut_640):
    """Twelve instances clustered on the photo: every mark drawn once, no label overlap."""
    rng = np.random.default_rng(1)
    instances = []
    for mark in range(1, 13):
        mask = np.zeros((480, 640), np.uint8)
        cx, cy = int(rng.integers(250, 390)), int(rng.integers(150, 300))
        cv2.ellipse(mask, (cx, cy), (int(rng.integers(15, 60)), int(rng.integers(15, 60))), 0, 0, 360, 1, -1)
        m = mask.astype(bool)
        ys, xs = np.nonzero(m)
        instances.append(MarkInstance(mark, (xs.min(), ys.min(), xs.max() + 1, ys.max() + 1), m))
    out, placed = draw_marks(astronaut_640, instances)
    assert out.shape == astronaut_640.shape and not np.array_equal(out, astronaut_640)
    assert sorted(p.mark for p in placed) == list(range(1, 13))
    assert _rects_disjoint([p.rect for p in placed])
    for p, inst in zip(placed, instances):
        assert inst.mask[p.anchor[1], p.anchor[0]]  # the mark's anchor is on its own mask
    # distinct colours while the palette lasts, each from the palette
    assert len({p.colour for p in placed}) == 12 and all(p.colour in PALETTE for p in placed)
    # every label is drawn: its pixels carry the label colour
    for p in placed:
        x0, y0, x1, y1 = p.rect
        patch = out[y0:y1, x0:x1].reshape(-1, 3)
        assert np.any(np.all(patch == p.colour, axis=1))


def test_mark_colour_contrasts_with_the_instance():
    red = np.zeros((100, 100, 3), np.uint8)
    red[:] = (230, 25, 75)  # the palette's first colour
    mask = np.ones((100, 100), bool)
    _, (placed,) = draw_marks(red, [MarkInstance(1, (0, 0, 100, 100), mask)])
    assert np.linalg.norm(np.subtract(placed.colour, (230, 25, 75))) > 150


def test_text_colour_contrasts():
    assert text_colour((255, 225, 25)) == (0, 0, 0)
    assert text_colour((0, 0, 128)) == (255, 255, 255)
