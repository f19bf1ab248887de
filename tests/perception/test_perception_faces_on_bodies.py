"""A face on another person's clothes is not a person: on a real photograph (scikit-image's
astronaut), a copy of her own face pasted onto her suit at under half its size (as a print or a
mission patch) is found by the face search, and dropped; pasted at full size (as someone in front
of her would be) it stays a person."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from services.perception.models import pipeline as pipeline_module
from services.perception.models.faces import MediapipeFaceDetector
from services.perception.models.pipeline import FramePipeline, on_a_body

S = 1_000_000_000


def pasted(frame: np.ndarray, face: tuple[float, ...], ratio: float) -> tuple[np.ndarray, tuple[float, float]]:
    """``frame`` with its face scaled by ``ratio`` pasted onto the chest; (frame, pasted centre)."""
    x0, y0, x1, y1 = (int(round(v)) for v in face)
    crop = frame[y0 - 10 : y1 + 10, x0 - 10 : x1 + 10]
    small = cv2.resize(crop, None, fx=ratio, fy=ratio, interpolation=cv2.INTER_AREA)
    cx, cy = (x0 + x1) // 2 + 30, y1 + int(1.6 * (y1 - y0))
    h, w = small.shape[:2]
    out = frame.copy()
    out[cy - h // 2 : cy - h // 2 + h, cx - w // 2 : cx - w // 2 + w] = small
    return out, (cx, cy)


def faces_found(frame: np.ndarray) -> list[tuple[float, ...]]:
    """The face boxes of the people a fresh pipeline finds on two still frames (every tile searched)."""
    pipe = FramePipeline()
    try:
        for k in range(2):
            result = pipe.people(frame, k * S // 10, k, still=True)
        return [p.face.box for p in result.people]
    finally:
        pipe.close()


@pytest.fixture(scope="module")
def her_face(astronaut_640):
    (face,) = MediapipeFaceDetector().detect(astronaut_640)
    return face.box


def _at(boxes, point) -> bool:
    return any(b[0] <= point[0] <= b[2] and b[1] <= point[1] <= b[3] for b in boxes)


@pytest.mark.parametrize("ratio", [0.35, 0.45])
def test_a_small_face_on_the_suit_is_found_by_the_search_but_is_no_person(astronaut_640, her_face, ratio, monkeypatch):
    frame, where = pasted(astronaut_640, her_face, ratio)
    found = faces_found(frame)
    assert len(found) == 1 and not _at(found, where)
    with monkeypatch.context() as patch:  # without the check the search takes it for a second person
        patch.setattr(pipeline_module.FramePipeline, "_off_bodies", lambda self, faces, *args: faces)
        assert _at(faces_found(frame), where)


def test_a_full_size_face_in_front_of_her_is_a_person(astronaut_640, her_face):
    frame, where = pasted(astronaut_640, her_face, 1.0)
    found = faces_found(frame)
    assert len(found) == 2 and _at(found, where)


def test_on_a_body_needs_below_the_face_inside_the_body_and_much_smaller():
    owner = (100.0, 100.0, 150.0, 150.0)  # a 50 px face; its body spans x 45 to 205 px
    assert on_a_body((120.0, 200.0, 140.0, 220.0), owner, 640, 480)  # 20 px, on the chest
    assert not on_a_body((110.0, 190.0, 150.0, 230.0), owner, 640, 480)  # 40 px: someone in front
    assert not on_a_body((120.0, 120.0, 140.0, 140.0), owner, 640, 480)  # inside the face: the detector's merge
    assert not on_a_body((300.0, 200.0, 320.0, 220.0), owner, 640, 480)  # beside the body
    assert not on_a_body((120.0, 40.0, 140.0, 60.0), owner, 640, 480)  # above: a person further back
