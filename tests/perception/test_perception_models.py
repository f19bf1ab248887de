"""The per-frame models on real pixels: the astronaut photograph, the sample RGB-D frame."""

from __future__ import annotations

import math

import numpy as np
import pytest

from common.facemesh import FRONTAL_PITCH_DEG, facing_direction, head_angles
from common.frames import depth_to_metres
from services.perception.models.base import box_iou
from services.perception.models.faces import FACE_DETECTORS
from services.perception.models.landmarks import MediapipeFaceMesh
from services.perception.models.objects import DepthObjectDetector, colour_name
from services.perception.models.pipeline import FramePipeline, ModelSettings
from services.perception.models.pose import read_arm

# the astronaut's face in the 640x480 letterboxed frame (photo 512 px -> 480 px, shifted 80 px)
ASTRONAUT_FACE = (80 + 160 * 480 / 512, 50 * 480 / 512, 80 + 290 * 480 / 512, 190 * 480 / 512)


@pytest.mark.parametrize("name", sorted(FACE_DETECTORS))
def test_faces_found_on_astronaut(name, astronaut_640):
    faces = FACE_DETECTORS[name]().detect(astronaut_640)
    assert len(faces) == 1, f"{name} found {len(faces)} faces"
    assert box_iou(faces[0].box, ASTRONAUT_FACE) > 0.3
    assert 0.0 < faces[0].score <= 1.0


def test_no_face_on_a_plain_wall():
    wall = np.full((480, 640, 3), (200, 196, 186), dtype=np.uint8)
    assert FACE_DETECTORS["mediapipe"]().detect(wall) == []


def test_landmarks_of_astronaut_face_the_camera(astronaut_640):
    face = FACE_DETECTORS["mediapipe"]().detect(astronaut_640)[0]
    mesh = MediapipeFaceMesh().landmarks(astronaut_640, "P1", face.box)
    assert mesh is not None and mesh.points.shape == (468, 3)
    # she faces the camera: within 25 degrees of straight on, and her lips part in a smile
    assert math.degrees(math.acos(-mesh.facing_cam[2])) < 25
    assert 0.0 <= mesh.mouth_openness < 0.6
    assert box_iou(mesh.box, face.box) > 0.3


def test_head_angles_follow_the_facing_direction():
    frontal = np.zeros((468, 3))
    frontal[263], frontal[33], frontal[152], frontal[10] = (1, 0, 0), (-1, 0, 0), (0, 1, 0), (0, -1, 0)
    f = facing_direction(frontal, pitch_offset_deg=0.0)
    np.testing.assert_allclose(f, [0, 0, -1], atol=1e-12)
    assert head_angles(f) == pytest.approx((0.0, 0.0))
    # turn the face towards image left (the person's right): their left eye comes nearer; yaw positive
    turned = frontal.copy()
    a = math.radians(30)
    turned[263], turned[33] = (math.cos(a), 0, -math.sin(a)), (-math.cos(a), 0, math.sin(a))
    yaw, pitch = head_angles(facing_direction(turned, pitch_offset_deg=0.0))
    assert yaw == pytest.approx(a, abs=1e-9) and pitch == pytest.approx(0.0, abs=1e-9)
    # the default reading is tilted up by the frontal calibration, about the face's own right axis
    yaw, pitch = head_angles(facing_direction(turned))
    assert yaw == pytest.approx(a, abs=1e-9) and pitch == pytest.approx(-math.radians(FRONTAL_PITCH_DEG), abs=1e-9)


def _pose_points(wrist, elbow, shoulder=(100.0, 100.0), other_shoulder=(160.0, 100.0)):
    pts = np.zeros((33, 2))
    pts[11], pts[12] = shoulder, other_shoulder
    pts[13], pts[15] = elbow, wrist
    return pts, np.ones(33)


def test_arm_reading_tells_pointing_from_hanging_and_raising():
    straight_out = read_arm("left", *_pose_points(wrist=(-20.0, 120.0), elbow=(40.0, 110.0)))
    hanging = read_arm("left", *_pose_points(wrist=(100.0, 230.0), elbow=(100.0, 165.0)))
    raised_bent = read_arm("left", *_pose_points(wrist=(80.0, 20.0), elbow=(70.0, 80.0)))
    assert straight_out.extended and not straight_out.raised
    assert not hanging.extended
    assert raised_bent.raised and not raised_bent.extended
    np.testing.assert_allclose(np.linalg.norm(straight_out.direction), 1.0)


def test_colour_names_of_plain_colours():
    def px(rgb):
        return np.tile(np.array(rgb, np.uint8), (50, 1))

    assert colour_name(px((200, 30, 35))) == "red"
    assert colour_name(px((30, 70, 200))) == "blue"
    assert colour_name(px((40, 160, 60))) == "green"
    assert colour_name(px((240, 240, 240))) == "white"
    assert colour_name(px((10, 10, 10))) == "black"


def test_objects_from_depth_on_the_sample_table(sample):
    depth = depth_to_metres(sample.depth_raw, sample.depth_scale)
    detector = DepthObjectDetector()
    # the person's pixels are left out as the pipeline does: their box, minus what is well in front of them
    x0, y0, x1, y1 = sample.person_box_px
    person = np.zeros(depth.shape, dtype=bool)
    person[y0:y1, x0:x1] = True
    person &= ~(depth < sample.person_depth_m - 0.25)
    found = detector.detect(sample.rgb, depth, sample.camera, person)
    plane = detector.last_plane
    assert plane is not None and abs(plane.offset - (-0.30)) < 0.01 and plane.normal[2] > 0.99
    colours = sorted(o.colour for o in found)
    assert colours == ["blue", "green", "red"], [o.label for o in found]
    for obj in found:
        truth = next(b for b in sample.boxes if b.label.startswith(obj.colour))
        assert obj.size_m == pytest.approx(max(truth.size_m), abs=0.03)
        assert obj.label.endswith(f"{obj.colour} object")


def test_no_objects_without_depth(sample):
    assert DepthObjectDetector().detect(sample.rgb, None, sample.camera, None) == []


def test_pipeline_on_sample_frame(sample):
    pipeline = FramePipeline(ModelSettings())
    depth = depth_to_metres(sample.depth_raw, sample.depth_scale)
    for i in range(3):
        result = pipeline.people(sample.rgb, i * 100_000_000, i)
    result = pipeline.finish(result, sample.rgb, depth, sample.camera)
    pipeline.close()
    assert [p.track_id for p in result.people] == ["P1"]
    person = result.people[0]
    assert person.landmarks is not None
    x0, y0, x1, y1 = sample.person_box_px
    mask_rows, mask_cols = np.nonzero(person.mask)
    assert mask_cols.min() >= x0 - 2 and mask_cols.max() <= x1 + 2 and mask_rows.max() <= y1 + 2
    assert len(result.objects) == 3
    # no object is made of the person's pixels
    for obj in result.objects:
        assert np.count_nonzero(obj.detection.mask & person.mask) < 0.05 * np.count_nonzero(obj.detection.mask)
    for role in ("faces", "landmarks", "pose", "masks", "objects"):
        assert result.timings.ms[role] > 0


def test_person_mask_keeps_the_piece_under_the_face_without_specks():
    """A body blob plus scattered low-confidence specks (as the segmenter leaves on a table):
    after cleaning, the person is one connected piece under their face and no speck is left."""
    import cv2

    from services.perception.models.masks import clean, main_piece, split_person_mask

    rng = np.random.default_rng(0)
    mask = np.zeros((480, 640), bool)
    cv2.ellipse(mask.view(np.uint8), (320, 200), (90, 150), 0, 0, 360, 1, -1)
    specks = rng.random((480, 640)) < 0.01
    specks[:, 200:440] = False  # specks away from the body
    mask |= specks
    face = (290.0, 60.0, 350.0, 120.0)
    person = split_person_mask(clean(mask), [face], [None])[0]
    assert cv2.connectedComponents(person.astype(np.uint8))[0] == 2  # background + one piece
    assert person[90, 320] and not (person & specks).any()
    # a second, larger blob elsewhere is not the person's: the piece under the face wins
    other = np.zeros_like(mask)
    other[300:480, 450:640] = True
    assert not main_piece(person | other, face)[400, 500]


def test_table_pixels_leave_a_person_mask():
    """Mask pixels on (or below) the support plane are table, not person."""
    from common.geometry import PinholeCamera
    from services.perception.models.objects import Plane
    from services.perception.models.pipeline import trim_by_plane

    cam = PinholeCamera(64, 48, 50.0, 50.0, 32.0, 24.0)  # optical frame = base frame here: z forward
    depth = np.full((48, 64), 1.0, np.float32)
    mask = np.ones((48, 64), bool)
    plane = Plane(
        np.array([0.0, 0.0, 1.0]), 0.999, 1000
    )  # the plane z = 0.999 in the base frame: everything at z = 1 is on it
    assert not trim_by_plane(mask, depth, cam, plane).any()
    plane = Plane(np.array([0.0, 0.0, 1.0]), 0.5, 1000)  # half a metre below: all kept
    assert trim_by_plane(mask, depth, cam, plane).all()


def test_facing_read_in_a_crop_is_turned_onto_the_viewing_ray():
    from services.perception.events import along_ray

    origin = np.array([0.6, -0.3, 1.2])  # a face right of and above the optical axis
    frontal = along_ray(np.array([0.0, 0.0, -1.0]), origin)  # looks frontal in its crop
    np.testing.assert_allclose(frontal, -origin / np.linalg.norm(origin), atol=1e-9)  # it faces the camera
    np.testing.assert_allclose(along_ray(np.array([0.0, 0.0, -1.0]), np.array([0.0, 0.0, 2.0])), [0, 0, -1], atol=1e-12)


def test_a_missed_face_is_kept_by_the_landmark_model(astronaut_640):
    """When the detector misses a confirmed person for a few frames, the face mesh at the
    track's last box keeps the person (same track id, box on the face)."""
    from services.perception.models.faces import MediapipeFaceDetector

    class Flicker:  # the real detector, missing every face on frames 3-5 (as it does on small faces)
        name = "flicker"

        def __init__(self):
            self.real, self.n = MediapipeFaceDetector(), 0

        def detect(self, rgb):
            self.n += 1
            return [] if 3 <= self.n <= 5 else self.real.detect(rgb)

    pipe = FramePipeline(ModelSettings(pose="none"))
    pipe.faces = Flicker()
    try:
        ids = []
        for k in range(7):
            result = pipe.people(astronaut_640, k * 100_000_000, k)
            assert len(result.people) == 1, k
            ids.append(result.people[0].track_id)
            assert box_iou(result.people[0].face.box, ASTRONAUT_FACE) > 0.3
        assert len(set(ids)) == 1
    finally:
        pipe.close()


def test_primed_model_instances_go_to_new_people_first():
    from services.perception.models.base import ModelPool

    class Model:
        made = 0

        def __init__(self) -> None:
            Model.made += 1
            self.runs, self.closed = 0, False

        def close(self) -> None:
            self.closed = True

    pool = ModelPool(Model, capacity=3)
    pool.prime(5, lambda m: setattr(m, "runs", m.runs + 1))
    assert pool.spares == 3 and Model.made == 3  # never more than the pool holds
    first = pool.get("P1")
    assert first.runs == 1 and pool.get("P1") is first and pool.spares == 2
    pool.get("P2"), pool.get("P3")
    assert pool.spares == 0 and Model.made == 3  # the primed ones, none made while people came
    fresh = pool.get("P4")  # the least recently used (P1) is closed for a new one
    assert first.closed and fresh.runs == 0 and Model.made == 4
    pool.prime(1, lambda m: None)
    spare = pool._spares[0]
    pool.close()
    assert spare.closed and fresh.closed and pool.spares == 0


def test_pipeline_warm_up_primes_the_per_person_models(astronaut_640):
    pipeline = FramePipeline(ModelSettings(masks="none", objects="none"))
    pipeline.warm_up()
    assert pipeline.landmarks._models.spares > 0 and pipeline.pose._models.spares > 0
    analysis = pipeline.people(astronaut_640, 0, 0)  # her models are primed ones: she is read as before
    assert len(analysis.people) == 1 and analysis.people[0].landmarks is not None
    pipeline.close()


def test_a_body_only_piece_must_be_person_sized_where_depth_tells() -> None:
    """A thing near the camera fills as much of the frame as a far body; in 3-D it is small."""
    from common.geometry import PinholeCamera
    from services.perception.models.pipeline import person_sized

    camera = PinholeCamera(640, 480, 520.0, 520.0, 320.0, 240.0)
    depth = np.full((480, 640), np.nan, np.float32)
    vase = np.zeros((480, 640), bool)
    vase[140:260, 60:190] = True  # 130 x 120 px at 0.85 m: 0.21 x 0.20 m
    depth[vase] = 0.85
    assert not person_sized(vase, depth, camera)
    torso = np.zeros((480, 640), bool)
    torso[100:300, 300:400] = True  # 100 x 200 px at 1.8 m: 0.35 x 0.69 m
    depth[torso] = 1.8
    assert person_sized(torso, depth, camera)
    assert person_sized(vase, None, camera) and person_sized(vase, np.full((480, 640), np.nan), camera)
