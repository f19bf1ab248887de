"""People on real photographs (tests/data/photos: test data of public packages, annotated by
hand): faces found at group scale and at a distance, no phantoms, the same people mirrored,
every Set-of-Mark digit on its own person, body-only people, steady colour labels.

Each photo is letterboxed into a 640×480 frame (the robot camera's) and shown to the pipeline
as a still image: two frames (a track is confirmed on its second detection), every face tile
searched, then the final frame's masks. The models load once for the module."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from services.perception.models.base import Box
from services.perception.models.pipeline import FrameAnalysis, FramePipeline, ModelSettings
from services.perception.samples import default_camera

PHOTOS = Path(__file__).resolve().parents[1] / "data" / "photos"
ANNOTATIONS = json.loads((PHOTOS / "annotations.json").read_text())["photos"]
FRAME = (640, 480)
MIN_FACE_PX = 35  # faces at least this wide in the 640×480 frame must be found (90 %)
S = 1_000_000_000


def letterbox(bgr: np.ndarray) -> tuple[np.ndarray, float, int, int]:
    """The photo scaled into a 640×480 frame (grey borders), as RGB; (frame, scale, x offset, y offset)."""
    w, h = FRAME
    scale = min(w / bgr.shape[1], h / bgr.shape[0])
    size = (round(bgr.shape[1] * scale), round(bgr.shape[0] * scale))
    photo = cv2.resize(bgr, size, interpolation=cv2.INTER_AREA)
    frame = np.full((h, w, 3), 40, np.uint8)
    x0, y0 = (w - size[0]) // 2, (h - size[1]) // 2
    frame[y0 : y0 + size[1], x0 : x0 + size[0]] = photo
    return cv2.cvtColor(frame, cv2.COLOR_BGR2RGB), scale, x0, y0


def to_frame(box: list[float], scale: float, x0: int, y0: int, mirrored: bool = False) -> Box:
    b = (box[0] * scale + x0, box[1] * scale + y0, box[2] * scale + x0, box[3] * scale + y0)
    return (FRAME[0] - b[2], b[1], FRAME[0] - b[0], b[3]) if mirrored else b


def centre(box: Box) -> tuple[float, float]:
    return (box[0] + box[2]) / 2, (box[1] + box[3]) / 2


def inside(point: tuple[float, float], box: Box) -> bool:
    return box[0] <= point[0] <= box[2] and box[1] <= point[1] <= box[3]


def analyse(pipeline: FramePipeline, rgb: np.ndarray, frames: int = 2) -> FrameAnalysis:
    pipeline.reset()
    for k in range(frames):
        result = pipeline.people(rgb, k * S // 10, k, still=True)
    return pipeline.finish(result, rgb, None, default_camera())


@pytest.fixture(scope="module")
def pipeline():
    pipe = FramePipeline(ModelSettings())
    yield pipe
    pipe.close()


@pytest.fixture(scope="module")
def seen(pipeline):
    """Per photo: (frame, scale, x0, y0, analysis, analysis of the mirrored frame)."""
    out = {}
    for name in ANNOTATIONS:
        rgb, scale, x0, y0 = letterbox(cv2.imread(str(PHOTOS / name)))
        mirrored = np.ascontiguousarray(rgb[:, ::-1])
        out[name] = (rgb, scale, x0, y0, analyse(pipeline, rgb), analyse(pipeline, mirrored))
    return out


def people_boxes(name: str, scale: float, x0: int, y0: int, mirrored: bool = False) -> list[tuple[Box, Box | None]]:
    return [
        (
            to_frame(p["box"], scale, x0, y0, mirrored),
            to_frame(p["face"], scale, x0, y0, mirrored) if p["face"] else None,
        )
        for p in ANNOTATIONS[name]["people"]
    ]


def test_the_photo_set_is_as_described():
    assert sum((PHOTOS / n).stat().st_size for n in ANNOTATIONS) < 3_000_000
    for name, a in ANNOTATIONS.items():
        bgr = cv2.imread(str(PHOTOS / name))
        assert bgr is not None and (bgr.shape[1], bgr.shape[0]) == tuple(a["size"]) and max(a["size"]) <= 1280
    counts = {n: len(a["people"]) for n, a in ANNOTATIONS.items()}
    assert max(counts.values()) >= 5 and 0 in counts.values()
    assert any(p["face"] is None for a in ANNOTATIONS.values() for p in a["people"])


def test_faces_of_35_px_and_more_are_found(seen):
    found = expected = 0
    for name, (_, scale, x0, y0, result, _) in seen.items():
        heads = [p.head_box for p in result.people if p.face is not None]
        for _, face in people_boxes(name, scale, x0, y0):
            if face is None or face[2] - face[0] < MIN_FACE_PX:
                continue
            expected += 1
            found += any(inside(centre(h), face) and inside(centre(face), h) for h in heads)
    assert expected >= 7
    assert found >= 0.9 * expected, f"{found}/{expected} faces of >= {MIN_FACE_PX} px found"


def test_no_phantom_people(seen):
    """Nobody on the empty photos; elsewhere every person found stands on an annotated person."""
    for name, (_, scale, x0, y0, result, mirrored) in seen.items():
        for flip, analysis in ((False, result), (True, mirrored)):
            boxes = [b for b, _ in people_boxes(name, scale, x0, y0, flip)]
            for person in analysis.people:
                assert any(inside(centre(person.head_box), b) for b in boxes), (name, flip, person.head_box)
        if not ANNOTATIONS[name]["people"]:
            assert result.people == [] and mirrored.people == [], name


def test_a_mirrored_photo_shows_the_same_people(seen):
    for name, (*_, result, mirrored) in seen.items():
        n = len(ANNOTATIONS[name]["people"])
        assert abs(len(result.people) - len(mirrored.people)) <= (1 if n >= 5 else 0), name
        faces = sum(p.face is not None for p in result.people)
        assert abs(faces - sum(p.face is not None for p in mirrored.people)) <= (1 if n >= 5 else 0), name


def test_the_group_is_found_whole(seen):
    """All six at the poker table, each face once, each person's mask their own: no mask
    holds another person's face."""
    _, scale, x0, y0, result, _ = seen["group.jpg"]
    assert len(result.people) == 6 and all(p.face is not None for p in result.people)
    for person in result.people:
        for other in result.people:
            if other is not person:
                u, v = (int(c) for c in centre(other.head_box))
                assert not person.mask[v, u], (person.track_id, other.track_id)


def test_a_person_turned_away_is_found_by_the_body(seen):
    _, scale, x0, y0, result, mirrored = seen["turned_away.jpg"]
    for flip, analysis in ((False, result), (True, mirrored)):
        (body,) = [p for p in analysis.people if p.face is None]
        box, _ = people_boxes("turned_away.jpg", scale, x0, y0, flip)[1]
        assert inside(centre(body.head_box), box) and body.head_box[1] < box[1] + 0.3 * (box[3] - box[1])
        assert body.mask is not None and body.mask.any()


def test_small_faces_of_people_at_four_to_five_metres(pipeline):
    """The astronaut photograph shrunk until her face is ~25 px wide (the face of a person
    4-5 m from the robot's camera) and pasted three times into a 640×480 frame: every face
    is found on a still frame, and in a stream (three tiles a frame) each is confirmed within
    one sweep of the tiles."""
    from skimage import data

    astronaut = data.astronaut()  # her face spans about x 160-290 of 512
    small = cv2.resize(astronaut, None, fx=25 / 130, fy=25 / 130, interpolation=cv2.INTER_AREA)
    frame = cv2.cvtColor(cv2.imread(str(PHOTOS / "empty_table.jpg")), cv2.COLOR_BGR2RGB)
    spots = [(40, 30), (300, 180), (520, 330)]
    for x, y in spots:
        frame[y : y + small.shape[0], x : x + small.shape[1]] = small
    faces = [(x + 160 * 25 / 130, y + 50 * 25 / 130, x + 290 * 25 / 130, y + 190 * 25 / 130) for x, y in spots]

    def found(result):
        heads = [p.face.box for p in result.people if p.face is not None]
        return sum(any(inside(centre(h), f) for h in heads) for f in faces), heads

    pipeline.reset()
    n, heads = found(pipeline.people(frame, 0, 0, still=True))
    assert n == 3, heads
    assert all(10 <= h[2] - h[0] <= 30 for h in heads)
    pipeline.reset()
    for k in range(6):
        result = pipeline.people(frame, k * S // 10, k)
    assert len({p.track_id for p in result.people}) == len(result.people)
    confirmed = [t for t in pipeline.people_tracker.tracks.values() if t.hits >= 2]
    assert sum(any(inside(centre(t.box), f) for t in confirmed) for f in faces) == 3


def test_every_mark_digit_lies_on_its_own_person(pipeline):
    """The group photo through the cycle builder: every person candidate's digit is drawn
    inside that person's own mask, on the same person as their face point (the candidate the
    reasoner is told about is the one the digit marks)."""
    from common.messages import ColorFrame
    from services.perception.cycle import CycleBuilder
    from services.perception.settings import Settings as PerceptionSettings

    rgb, scale, x0, y0 = letterbox(cv2.imread(str(PHOTOS / "group.jpg")))
    ok, jpeg = cv2.imencode(".jpg", cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
    settings = PerceptionSettings()
    settings.speech.enabled = False
    pipeline.reset()
    builder = CycleBuilder(settings, camera=default_camera(), pipeline=pipeline)
    scenes = []
    for i in range(17):  # 1.6 s at 10 Hz: cycle 0 closes
        frame = ColorFrame(
            index=i, stamp_ns=S + i * S // 10, width=640, height=480, encoding="jpeg", data=jpeg.tobytes()
        )
        scenes += builder.add_color(frame)
    builder.speech.close()
    (scene,) = scenes
    people = {c.mark: c for c in scene.candidates if c.category == "person"}
    assert len(people) == 6
    annotated = people_boxes("group.jpg", scale, x0, y0)
    drawn = {inst.mark: (inst, placed) for inst, placed in builder.last_marks}
    for mark, cand in people.items():
        inst, placed = drawn[mark]
        u, v = placed.centre
        assert inst.mask is not None and inst.mask[v, u], (mark, placed.centre)
        assert inst.mask[placed.anchor[1], placed.anchor[0]]
        # the annotated person whose face the candidate's point is on is the one under the digit
        (who,) = [b for b, f in annotated if f is not None and inside(cand.point_2d, f)]
        assert inside((u, v), who), (mark, cand.point_2d, placed.centre)


def test_colour_labels_come_from_the_torso_and_hold_over_the_track(seen):
    """Labels read the clothes under the shoulders, not the face, the neck or the hair: the man
    in the dark shirt is grey, the woman in the black top on the right is black; a person whose
    neck is skin over a blue shirt is blue. A label is the majority of the track's recent
    readings, so a stray reading does not flip it."""
    from services.perception.labels import LabelBook, person_label
    from services.perception.models.base import FaceDetection
    from services.perception.models.pipeline import PersonObs

    rgb, scale, x0, y0, result, _ = seen["group.jpg"]
    faces = [to_frame(p["face"], scale, x0, y0) for p in ANNOTATIONS["group.jpg"]["people"]]
    by_face = {i: next(p for p in result.people if inside(centre(p.head_box), f)) for i, f in enumerate(faces)}
    assert person_label(rgb, by_face[2]) == "person in grey"  # dark shirt
    assert person_label(rgb, by_face[5]) == "person in black"  # black top, fair hair over the shoulders

    frame = np.full((480, 640, 3), 200, np.uint8)
    face = (300.0, 100.0, 340.0, 150.0)
    frame[100:150, 300:340] = (224, 172, 140)  # face
    frame[150:175, 305:335] = (215, 160, 130)  # neck and an open collar, skin
    frame[165:320, 250:390] = (30, 60, 170)  # blue shirt
    frame[175:200, 300:322] = (215, 160, 130)  # the collar's skin
    mask = np.zeros((480, 640), bool)
    mask[100:320, 250:390] = True
    assert person_label(frame, PersonObs("P9", FaceDetection(face, 0.9), mask=mask)) == "person in blue"

    book = LabelBook()
    labels = [book.label("P1", c) for c in ("red", "red", "orange", "red", "brown", None, "orange")]
    assert labels == ["person in red"] * 7
    # a tie keeps the label given; another colour takes over once it is read more often
    labels = [book.label("P3", c) for c in ("orange", "brown", None, "brown", "orange", "orange")]
    assert labels == ["person in " + c for c in ("orange", "orange", "orange", "brown", "brown", "orange")]
    assert book.label("P2", None) == "person"
    book.forget({"P2"})
    assert "P1" not in book.readings


def main() -> None:
    """Print the figures of docs/perception.md's 'Real photographs': per photo, the people
    found (of them by the body alone), faces of >= 35 px found, phantoms, and the mirrored
    photo's people and count difference."""
    pipe = FramePipeline(ModelSettings())
    print(f"{'photo':20s} people found bodies faces>=35 phantoms | mirrored: found phantoms difference")
    try:
        for name, a in ANNOTATIONS.items():
            rgb, scale, x0, y0 = letterbox(cv2.imread(str(PHOTOS / name)))
            row = []
            for flip in (False, True):
                result = analyse(pipe, np.ascontiguousarray(rgb[:, ::-1]) if flip else rgb)
                boxes = people_boxes(name, scale, x0, y0, flip)
                on = [[i for i, (b, _) in enumerate(boxes) if inside(centre(p.head_box), b)] for p in result.people]
                found = {min(hits, key=lambda i: boxes[i][0][2] - boxes[i][0][0]) for hits in on if hits}
                heads = [p.head_box for p in result.people if p.face is not None]
                big = [f for _, f in boxes if f is not None and f[2] - f[0] >= MIN_FACE_PX]
                faces = sum(any(inside(centre(h), f) and inside(centre(f), h) for h in heads) for f in big)
                bodies = sum(p.face is None for p in result.people)
                row.append(
                    (len(found), bodies, f"{faces}/{len(big)}", sum(not hits for hits in on), len(result.people))
                )
            (n, bodies, faces, phantoms, count), (mn, _, _, mphantoms, mcount) = row
            print(
                f"{name:20s} {len(a['people']):6d} {n:5d} {bodies:6d} {faces:>10s} {phantoms:8d} |"
                f" {mn:15d} {mphantoms:8d} {mcount - count:+10d}"
            )
    finally:
        pipe.close()


if __name__ == "__main__":
    main()
