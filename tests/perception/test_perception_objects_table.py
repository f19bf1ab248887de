"""Objects on a rendered table: every object stands on the table and is found, whatever the
z of its scenario position, its colour (black included) or its size; the table is taken over a
floor that fills more of the view."""

from __future__ import annotations

import numpy as np

from common.scenario import parse_scenario
from services.perception.models.objects import DepthObjectDetector, table_plane
from simulation.render import RenderSettings, ScenarioRenderer

SCENE = {
    "name": "objects-on-table",
    "cycles": 1,
    "cycle_s": 1.0,
    "people": [{"id": "ann", "head": [1.6, 0.0, 0.10]}],
    "objects": [
        {"id": "a", "label": "black bowl", "position": [0.75, 0.30, -0.14], "size_m": 0.09},
        {"id": "b", "label": "red cup", "position": [0.90, -0.05, -0.27], "size_m": 0.07},
        {"id": "c", "label": "green book", "position": [0.65, -0.35, -0.20], "size_m": 0.15},
        {"id": "d", "label": "black remote", "position": [1.00, 0.15, -0.12], "size_m": 0.06},
    ],
}


def _iou(a, b) -> float:
    ix = max(0.0, min(a[2], b[2]) - max(a[0], b[0]))
    iy = max(0.0, min(a[3], b[3]) - max(a[1], b[1]))
    union = (a[2] - a[0]) * (a[3] - a[1]) + (b[2] - b[0]) * (b[3] - b[1]) - ix * iy
    return ix * iy / union if union > 0 else 0.0


def _rendered(scenario: dict):
    """The scenario's renderer, its first frame, the camera, depth in metres (NaN: none) and ann's pixels."""
    r = ScenarioRenderer(parse_scenario(scenario), settings=RenderSettings(fps=10, seed=3))
    f = r.frame(0)
    depth = np.where(f.depth > 0, f.depth * f.depth_scale, np.nan).astype(np.float32)
    return r, f, r.camera, depth, f.labels == f.label_ids.index("ann")


def test_objects_at_any_scenario_height_stand_on_the_table_and_are_found() -> None:
    r, f, cam, depth, people = _rendered(SCENE)
    scene = r.scenario
    found = DepthObjectDetector().detect(f.color, depth, cam, people)
    for obj in scene.objects:
        mask = f.labels == f.label_ids.index(obj.id)
        assert mask.sum() > 100, obj.id
        drawn = r.object_position(obj)
        assert abs(drawn[2] - r._object_height(obj) / 2 - r.table_z) < 1e-6  # its base on the table top
        ys, xs = np.nonzero(mask)
        box = (xs.min(), ys.min(), xs.max() + 1, ys.max() + 1)
        best = max((_iou(box, d.box) for d in found), default=0.0)
        assert best > 0.3, (obj.id, box, [d.box for d in found])
    assert {d.colour for d in found} >= {"black", "red", "green"}


def test_the_table_is_taken_over_a_larger_floor() -> None:
    rng = np.random.default_rng(0)
    floor = np.c_[rng.uniform(0.5, 3.0, 6000), rng.uniform(-1.5, 1.5, 6000), rng.normal(-1.0, 0.003, 6000)]
    table = np.c_[rng.uniform(0.4, 1.2, 1500), rng.uniform(-0.6, 0.6, 1500), rng.normal(-0.25, 0.003, 1500)]
    wall_speck = np.c_[rng.uniform(2.9, 3.0, 100), rng.uniform(-1, 1, 100), rng.uniform(-1, 1, 100)]
    plane = table_plane(np.vstack([floor, table, wall_speck]), np.random.default_rng(1))
    assert plane is not None and abs(plane.offset + 0.25) < 0.01
    only_floor = table_plane(np.vstack([floor, wall_speck]), np.random.default_rng(1))
    assert only_floor is not None and abs(only_floor.offset + 1.0) < 0.01


TOUCHING = {
    "name": "touching-objects",
    "cycles": 1,
    "cycle_s": 1.0,
    "people": [{"id": "ann", "head": [1.6, 0.4, 0.10]}],
    "objects": [  # side by side at the same distance: no depth jump between them
        {"id": "ball", "label": "red ball", "position": [0.85, 0.29, -0.25], "size_m": 0.17},
        {"id": "box", "label": "black box", "position": [0.86, 0.20, -0.15], "size_m": 0.11},
        {"id": "book", "label": "green book", "position": [0.80, -0.30, -0.20], "size_m": 0.15},
    ],
}


def _box_of(mask):
    ys, xs = np.nonzero(mask)
    return (xs.min(), ys.min(), xs.max() + 1, ys.max() + 1)


def test_touching_things_of_different_colours_are_two_objects() -> None:
    _, f, cam, depth, people = _rendered(TOUCHING)
    whole = DepthObjectDetector(colour_split=False).detect(f.color, depth, cam, people)
    found = DepthObjectDetector().detect(f.color, depth, cam, people)
    assert len(whole) == 2  # the ball and the box are one component of the depth image
    for name, colour in (("ball", "red"), ("box", "black"), ("book", "green")):
        box = _box_of(f.labels == f.label_ids.index(name))
        best = max(found, key=lambda d: _iou(box, d.box))
        assert _iou(box, best.box) > 0.5 and best.colour == colour, (name, box, [(d.label, d.box) for d in found])
    assert len(found) == 3


def test_a_thing_with_a_fine_two_colour_pattern_stays_one_object() -> None:
    _, f, cam, depth, people = _rendered(TOUCHING)
    book = f.labels == f.label_ids.index("book")
    ys, xs = np.nonzero(book)
    checks = ((ys // 3 + xs // 3) % 2).astype(bool)  # 3 px squares of white over the green
    color = f.color.copy()
    color[ys[checks], xs[checks]] = (235, 235, 235)
    found = DepthObjectDetector().detect(color, depth, cam, people)
    box = _box_of(book)
    assert sum(_iou(box, d.box) > 0.1 for d in found) == 1, [(d.label, d.box) for d in found]
