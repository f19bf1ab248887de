"""Tracker: stable ids through short occlusions, new ids after long ones, on boxes and real pixels."""

from __future__ import annotations

from services.perception.models.pipeline import FramePipeline, ModelSettings
from services.perception.tracker import Tracker

MS = 1_000_000


def test_ids_survive_a_short_occlusion_and_motion():
    tracker = Tracker("P", max_age_s=1.0)
    a, b = (100, 100, 160, 170), (400, 120, 450, 180)
    ids = tracker.update([a, b], 0)
    for k in range(1, 6):  # both move a little each frame
        a = (a[0] + 4, a[1], a[2] + 4, a[3])
        b = (b[0] - 3, b[1] + 1, b[2] - 3, b[3] + 1)
        assert tracker.update([a, b], k * 100 * MS) == ids
    # A is occluded for 0.6 s while B stays
    for k in range(6, 12):
        assert tracker.update([b], k * 100 * MS) == [ids[1]]
    assert tracker.update([b, a], 1200 * MS) == [ids[1], ids[0]]
    assert tracker.pop_removed() == []


def test_a_long_absence_ends_the_track():
    tracker = Tracker("P", max_age_s=1.0)
    (first,) = tracker.update([(100, 100, 160, 170)], 0)
    assert tracker.update([], 1500 * MS) == []
    removed = tracker.pop_removed()
    assert [t.id for t in removed] == [first]
    (second,) = tracker.update([(100, 100, 160, 170)], 1600 * MS)
    assert second != first


def test_far_or_differently_sized_boxes_do_not_match():
    tracker = Tracker("O", max_age_s=5.0, min_iou=0.2, max_centre_dist=0.5)
    (a,) = tracker.update([(100, 100, 140, 140)], 0)
    (b,) = tracker.update([(400, 300, 440, 340)], 100 * MS)
    (c,) = tracker.update([(90, 90, 250, 250)], 200 * MS)  # 4x the size at the same place
    assert len({a, b, c}) == 3


def test_confirmation_needs_hits():
    tracker = Tracker("P", min_hits=2)
    (tid,) = tracker.update([(0, 0, 10, 10)], 0)
    assert not tracker.confirmed(tid)
    tracker.update([(0, 0, 10, 10)], 100 * MS)
    assert tracker.confirmed(tid)


def test_real_face_keeps_its_id_through_an_occlusion(astronaut_640):
    """The astronaut is hidden behind a grey board for 0.5 s of a 10 Hz stream."""
    pipeline = FramePipeline(ModelSettings(pose="none", masks="none", objects="none"))
    occluded = astronaut_640.copy()
    occluded[:, 150:500] = 128
    ids = []
    for k in range(16):
        frame = occluded if 5 <= k < 10 else astronaut_640
        result = pipeline.people(frame, k * 100 * MS, k)
        ids.append([p.track_id for p in result.people])
    pipeline.close()
    assert all(ids[k] == [] for k in range(5, 10)), ids
    seen = {tid for k in list(range(5)) + list(range(10, 16)) for tid in ids[k]}
    assert seen == {"P1"}, ids
