"""People across a room: rendered at 2.5 to 4 m (faces of about 16 to 25 px at 640×480), each
person is found by the face search (whole frame and tiles) and confirmed within one sweep of
the tiles, and newcomers entering at 3.4 and 4.4 m are reported 'entered' in the cycle they
come in (or the next)."""

from __future__ import annotations

import math
import random

import numpy as np
import pytest

from common.scenario import Scenario, ScenarioPerson
from services.perception.evaluate import run_scenario, score
from services.perception.models.faces import face_tiles
from services.perception.models.pipeline import FramePipeline, ModelSettings
from simulation.render import ScenarioRenderer

FPS = 15.0


def layout(seed: int, distances: list[float]) -> list[ScenarioPerson]:
    """People at the given distances, spread over the camera's view so that no face hides
    another: azimuths at least 12° apart, within ±26°, heads 0.1 m below to 0.2 m above the eyes."""
    rng = random.Random(seed)
    while True:
        azimuths = sorted(rng.uniform(-26.0, 26.0) for _ in distances)
        if all(b - a >= 12.0 for a, b in zip(azimuths, azimuths[1:])):
            break
    rng.shuffle(azimuths)
    return [
        ScenarioPerson(
            id=f"p{k}",
            head=(
                round(d * math.cos(math.radians(az)), 2),
                round(d * math.sin(math.radians(az)), 2),
                round(rng.uniform(-0.1, 0.2), 2),
            ),
        )
        for k, (d, az) in enumerate(zip(distances, azimuths))
    ]


def face_pixel(renderer: ScenarioRenderer, person: ScenarioPerson) -> tuple[float, float]:
    """Where the person's face centre projects in the image."""
    uv = renderer.camera.project(np.asarray([person.head], dtype=np.float64))
    return float(uv[0][0]), float(uv[0][1])


@pytest.mark.parametrize("seed", [1, 2, 3, 4])
def test_people_two_and_a_half_to_four_metres_away_are_found_within_one_tile_sweep(seed: int) -> None:
    distances = random.Random(seed).sample([2.5, 3.0, 3.25, 3.5, 3.75, 4.0], 4)
    people = layout(seed, distances)
    renderer = ScenarioRenderer(Scenario(name=f"far-{seed}", cycles=1, people=people))
    pipeline = FramePipeline()
    settings = ModelSettings()
    sweep = math.ceil(len(face_tiles(640, 480, settings.face_tile_px)) / settings.face_tiles_per_frame)
    confirmed: dict[str, int] = {}
    frame = None
    for k in range(sweep + 2):  # a cold start searches every tile; then one sweep of turns, twice over
        i = 2 * k + 1  # every other frame, as the live loop samples 15 fps
        frame = renderer.frame(i)
        result = pipeline.people(frame.color, int(i / FPS * 1e9), i)
        for person in result.people:
            if person.face is None or not pipeline.people_tracker.confirmed(person.track_id):
                continue
            x0, y0, x1, y1 = (int(round(v)) for v in person.face.box)
            region = frame.labels[max(0, y0) : max(0, y1), max(0, x0) : max(0, x1)]
            ids, counts = np.unique(region[region >= 2], return_counts=True)
            if len(ids):
                confirmed.setdefault(frame.label_ids[int(ids[np.argmax(counts)])], k)
    assert frame is not None
    for person in people:
        u, v = face_pixel(renderer, person)
        assert 0 <= u < 640 and 0 <= v < 480, (person, u, v)
        assert person.id in confirmed, (seed, person.head, sorted(confirmed))
        assert confirmed[person.id] <= sweep, (person.head, confirmed[person.id], sweep)


def test_newcomers_entering_three_to_four_and_a_half_metres_away_are_reported_entered() -> None:
    """Offline at the live loop's sampling (15 fps, every other frame analysed): one person at
    the table from the start, two coming in at 3.4 and 4.4 m; both get an 'entered' event in
    the cycle they come in or the next, and nobody else does."""
    near, *far = layout(7, [1.4, 3.4, 4.4])
    people = [near] + [ScenarioPerson(id=f"new{k}", head=p.head, present_from=2 + k) for k, p in enumerate(far)]
    sc = Scenario(name="far-newcomers", cycles=5, people=people)
    run = run_scenario(sc, fps=FPS / 2)
    t = score(run)
    assert t["entered"].cues == 2 and t["entered"].hits == 2, t["entered"]
    assert t["entered"].false_events == 0, t["entered"]
