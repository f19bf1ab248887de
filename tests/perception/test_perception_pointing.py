"""Pointing: the arm and ray geometry on hand-built landmarks, the hand shape, holding a point,
no pointing on real photographs of people who do not point, and a rendered person who does."""

from __future__ import annotations

import math
from pathlib import Path

import cv2
import numpy as np
import pytest

from common.geometry import R_BODY_OPTICAL, PinholeCamera, make_transform
from services.perception.events import (
    EventSettings,
    HeldPoint,
    Target,
    arm_points,
    find_events,
    lift_arm,
    lift_arms,
    point_reading,
)
from services.perception.models.base import Arm, BodyPose, FaceDetection, HandShape
from services.perception.models.hands import HAND_MODELS, finger_states, read_hand
from services.perception.models.pipeline import FrameAnalysis, FramePipeline, ModelSettings, PersonObs
from services.perception.models.pose import read_arm

DATA = Path(__file__).resolve().parents[1] / "data" / "pointing"
# nobody points in these (tests/data/pointing/README.md): ours, and the people photos of tests/data/photos
PHOTOS = ("astronaut.jpg", "cameraman.jpg", "grace_hopper.jpg")
PHOTOS += ("../photos/group.jpg", "../photos/street.jpg", "../photos/turned_away.jpg")
S = 1_000_000_000
# a camera at the base origin looking along base +x (REP-103: x forward, y left, z up)
CAM = PinholeCamera(640, 480, 525.0, 525.0, 320.0, 240.0, make_transform(R_BODY_OPTICAL, [0.0, 0.0, 0.0]))


# --------------------------------------------------------------------------- a person in 3-D


def _optical(p_base) -> np.ndarray:
    return CAM.to_optical(np.asarray(p_base, dtype=np.float64))


def _pixel(p_base) -> np.ndarray:
    return CAM.project(np.asarray(p_base, dtype=np.float64))[:2]


class Body:
    """A person facing the camera ``x`` m ahead (base frame), joints in 3-D, their pose
    landmarks projected, and a depth frame with their torso, arm and hand in it."""

    def __init__(self, x: float = 2.0, y: float = 0.0, shoulder_z: float = -0.1, hip_drop: float = 0.5):
        self.x, self.y = x, y
        # facing the camera, the person's left is the camera's right (base -y)
        self.joints = {
            11: np.array([x, y - 0.19, shoulder_z]),
            12: np.array([x, y + 0.19, shoulder_z]),
            23: np.array([x, y - 0.14, shoulder_z - hip_drop]),
            24: np.array([x, y + 0.14, shoulder_z - hip_drop]),
            0: np.array([x - 0.08, y, shoulder_z + 0.28]),
        }
        self.face_centre = np.array([x, y, shoulder_z + 0.28])

    def arm_to(self, side: str, wrist, elbow=None) -> None:
        s, e, w = (11, 13, 15) if side == "left" else (12, 14, 16)
        wrist = np.asarray(wrist, dtype=np.float64)
        self.joints[w] = wrist
        self.joints[e] = (self.joints[s] + wrist) / 2 if elbow is None else np.asarray(elbow, dtype=np.float64)

    def point(self, side: str, target, length: float = 0.54) -> None:
        """A straight arm from the shoulder towards ``target`` (base frame)."""
        s = self.joints[11 if side == "left" else 12]
        d = np.asarray(target, dtype=np.float64) - s
        d /= np.linalg.norm(d)
        self.arm_to(side, s + length * d, s + 0.29 * d)

    def landmarks(self) -> tuple[np.ndarray, np.ndarray]:
        pts = np.tile(_pixel(self.face_centre), (33, 1))
        vis = np.zeros(33)
        for k, p in self.joints.items():
            pts[k] = _pixel(p)
            vis[k] = 1.0
        vis[0] = 1.0
        return pts, vis

    def face_box(self) -> tuple[float, float, float, float]:
        u, v = _pixel(self.face_centre)
        half = 525.0 * 0.08 / self.x
        return u - half, v - half, u + half, v + half

    def depth(self, background_m: float = 4.0) -> np.ndarray:
        """Depth (m): a far wall, the torso as a flat board at the shoulders, the face, the
        arms as 4 cm thick tubes and a hand of 5 cm radius, each pixel the nearest surface."""
        depth = np.full((CAM.height, CAM.width), background_m, dtype=np.float32)
        x0, y0 = _pixel([self.x, self.y + 0.2, self.joints[11][2] + 0.02])
        x1, y1 = _pixel([self.x, self.y - 0.2, self.joints[23][2]])
        depth[int(y0) : int(y1), int(x0) : int(x1)] = self.x
        fx0, fy0, fx1, fy1 = (int(v) for v in self.face_box())
        depth[fy0:fy1, fx0:fx1] = self.x - 0.05
        for s, e, w in ((11, 13, 15), (12, 14, 16)):
            if w not in self.joints:
                continue
            for a, b, r in ((s, e, 0.045), (e, w, 0.04)):
                for t in np.linspace(0.0, 1.0, 40):
                    self._disc(depth, self.joints[a] + t * (self.joints[b] - self.joints[a]), r)
            self._disc(depth, self.joints[w], 0.05)
        return depth

    @staticmethod
    def _disc(depth: np.ndarray, p_base: np.ndarray, radius_m: float) -> None:
        z = float(_optical(p_base)[2])
        u, v = _pixel(p_base)
        r = max(1, int(round(525.0 * radius_m / z)))
        ys, xs = np.ogrid[: depth.shape[0], : depth.shape[1]]
        disc = (xs - u) ** 2 + (ys - v) ** 2 <= r * r
        depth[disc] = np.minimum(depth[disc], z)

    def person(self, track: str = "P1", side: str = "left") -> PersonObs:
        pts, vis = self.landmarks()
        arm = read_arm(side, pts, vis)
        return PersonObs(track, FaceDetection(self.face_box(), 0.9), None, BodyPose(pts, vis, [arm] if arm else []))


def _target(mark: int, p_base) -> Target:
    u, v = _pixel(p_base)
    return Target(mark, f"O{mark}", (float(u), float(v)), tuple(float(c) for c in _optical(p_base)))


# --------------------------------------------------------------------------- arm geometry


def test_raised_straight_arm_pointing_sideways_points_at_the_target_on_its_ray():
    body = Body()
    lamp = np.array([2.0, -1.5, 0.1])  # far to the camera's right, a little above the shoulder
    body.point("left", lamp)
    person = body.person()
    (arm,) = person.pose.arms
    assert arm.extended and not arm.low and not arm.foreshortened and arm.candidate
    targets = [_target(1, lamp), _target(2, [2.0, 1.5, 0.1])]  # the other on the other side
    reading = point_reading(person, targets, 15.0)
    assert reading is not None and not reading.in_3d and reading.target.mark == 1
    lift_arm(arm, body.depth(), CAM, body.x - 0.05)  # with depth: the same, in 3-D
    assert arm.posture_3d is True
    reading = point_reading(person, targets, 15.0)
    assert reading.in_3d and reading.target.mark == 1 and reading.angle_deg < 5.0


def test_a_hanging_arm_does_not_point():
    body = Body()
    s = body.joints[11]
    body.arm_to("left", s + [0.0, -0.04, -0.54])
    person = body.person()
    (arm,) = person.pose.arms
    assert not arm.extended and not arm.candidate
    assert point_reading(person, [_target(1, [1.0, -0.3, -1.0])], 15.0) is None
    lift_arm(arm, body.depth(), CAM, body.x - 0.05)
    assert arm.posture_3d is False  # straight down in 3-D too


def test_a_hand_resting_on_a_knee_does_not_point():
    """Seated, the hand on the knee in front of the hip: along the torso in the image and in
    3-D only ~35° from straight down, the hand ~0.4 m below the shoulder."""
    body = Body(shoulder_z=-0.1, hip_drop=0.5)
    s = body.joints[11]
    knee = s + np.array([-0.28, -0.02, -0.42])
    body.arm_to("left", knee)
    person = body.person()
    (arm,) = person.pose.arms
    assert not arm.extended and not arm.candidate
    assert point_reading(person, [_target(1, [1.0, -0.3, -1.2])], 15.0) is None
    lift_arm(arm, body.depth(), CAM, body.x - 0.05)
    assert arm.posture_3d is False


def test_a_wrist_below_the_hip_is_low():
    body = Body(hip_drop=0.45)
    s = body.joints[11]
    body.arm_to("left", s + np.array([-0.25, -0.3, -0.62]))  # out to the side and down past the hip
    pts, vis = body.landmarks()
    arm = read_arm("left", pts, vis)
    assert arm.low and not arm.candidate and not arm_points(arm)


def test_an_arm_resting_on_a_table_does_not_point_in_3d():
    """Seated at a table 0.45 m below the shoulder, the arm reaching out on the table top: a
    straight arm away from the body in the image, but the hand lies on the table."""
    body = Body(shoulder_z=-0.1)
    s = body.joints[11]
    on_table = s + np.array([-0.3, -0.4, -0.45])
    body.arm_to("left", on_table, s + 0.5 * (on_table - s))
    person = body.person()
    (arm,) = person.pose.arms
    assert arm.extended  # the image alone cannot tell
    lift_arm(arm, body.depth(), CAM, body.x - 0.05)
    assert arm.posture_3d is False and not arm_points(arm)
    assert point_reading(person, [_target(1, s + 2 * (on_table - s))], 15.0) is None


def test_foreshortened_arm_towards_the_camera_points_at_the_right_target_with_depth():
    """Pointing at a cup on the table between the person and the camera: the arm is short in
    the image (not 'extended'), its 2-D ray is meaningless, and the object whose 2-D point
    lies on that ray stands behind the person; in 3-D the ray hits the cup."""
    body = Body(x=2.0)
    cup = np.array([0.9, -0.25, -0.4])
    body.point("left", cup)
    person = body.person()
    (arm,) = person.pose.arms
    assert not arm.extended and arm.foreshortened and arm.candidate
    shoulder_px, wrist_px = arm.shoulder, arm.wrist
    behind_px = shoulder_px + 3.0 * (wrist_px - shoulder_px)  # on the arm's 2-D ray, 3.2 m away
    z = 3.2
    behind = CAM.backproject(behind_px[0], behind_px[1], z)
    targets = [_target(1, cup), _target(2, behind), _target(3, [1.0, 0.4, -0.4])]
    assert point_reading(person, targets, 15.0) is None  # no depth: the image cannot tell
    lifted = FrameAnalysis(0, 0, 640, 480, [person])
    assert lift_arms(lifted, body.depth(), CAM) == 1
    assert arm.posture_3d is True
    ray = arm.ray_cam
    assert abs(ray[2]) > 0.8  # mostly along the camera axis
    reading = point_reading(person, targets, 15.0)
    assert reading is not None and reading.in_3d and reading.target.mark == 1 and reading.angle_deg < 8.0


def test_a_hand_on_the_table_plane_rests_and_a_box_in_front_of_the_hand_is_no_hand():
    """Behind a table the pose model guesses hidden arms onto the table top or onto a box in
    front: a hand on the table's plane rests (no point); a 'hand' far nearer than its elbow
    is something in front of the arm, so the arm keeps no 3-D reading."""
    from services.perception.models.objects import Plane

    body = Body(x=2.0)
    cup = np.array([0.9, -0.25, -0.4])
    body.point("left", cup)
    person = body.person()
    (arm,) = person.pose.arms
    depth = body.depth()
    table = Plane(np.array([0.0, 0.0, 1.0]), float(body.joints[15][2]) - 0.03, 1000)  # 3 cm under the hand
    lift_arm(arm, depth, CAM, body.x - 0.05, table)
    assert arm.posture_3d is False and point_reading(person, [_target(1, cup)], 15.0) is None
    lift_arm(arm, depth, CAM, body.x - 0.05, Plane(np.array([0.0, 0.0, 1.0]), -1.0, 1000))  # a low table
    assert arm.posture_3d is True

    body = Body(x=2.0)
    body.arm_to("left", body.joints[11] + [0.0, -0.1, -0.3], body.joints[11] + [0.0, -0.05, -0.15])  # bent down
    pts, vis = body.landmarks()
    arm = read_arm("left", pts, vis)
    depth = body.depth()
    u, v = (int(c) for c in arm.wrist)
    depth[v - 20 : v + 20, u - 20 : u + 20] = 1.4  # a box between the hand and the camera, 0.6 m in front
    lift_arm(arm, depth, CAM, body.x - 0.05)
    assert arm.hand_cam is None and arm.posture_3d is None


def test_invalid_depth_at_the_hand_falls_back_to_the_image():
    body = Body()
    lamp = np.array([2.0, -1.5, 0.1])
    body.point("left", lamp)
    person = body.person()
    (arm,) = person.pose.arms
    depth = body.depth()
    u, v = (int(c) for c in arm.wrist)
    depth[v - 30 : v + 30, u - 30 : u + 30] = np.nan  # a hole in the depth at the hand
    lift_arm(arm, depth, CAM, body.x - 0.05)
    assert arm.hand_cam is None and arm.posture_3d is None
    reading = point_reading(person, [_target(1, lamp)], 15.0)
    assert reading is not None and not reading.in_3d and reading.target.mark == 1


def test_two_arms_out_to_the_sides_are_balancing_not_pointing():
    body = Body()
    body.point("left", [2.0, -1.5, 0.0])
    body.point("right", [2.0, 1.5, 0.0])
    pts, vis = body.landmarks()
    arms = [read_arm("left", pts, vis), read_arm("right", pts, vis)]
    assert all(a.extended for a in arms)
    person = PersonObs("P1", FaceDetection(body.face_box(), 0.9), None, BodyPose(pts, vis, arms))
    assert point_reading(person, [_target(1, [2.0, -1.5, 0.0])], 15.0) is None
    arms[0].hand = _hand(pointing=True)  # unless one hand shows the pointing shape
    arms[0].hand.index_tip = arms[0].wrist + 30.0 * arms[0].direction
    reading = point_reading(person, [_target(1, [2.0, -1.5, 0.0])], 15.0)
    assert reading is not None and reading.arm is arms[0] and reading.target.mark == 1


# --------------------------------------------------------------------------- hand shape


def _finger(base: np.ndarray, direction: np.ndarray, curl_deg: float, bone: float = 0.025) -> list[np.ndarray]:
    """MCP, PIP, DIP, TIP of a finger bending ``curl_deg`` at each of its two inner joints (towards the palm, -z)."""
    pts = [base]
    d = direction / np.linalg.norm(direction)
    for _ in range(3):
        pts.append(pts[-1] + bone * d)
        a = math.radians(curl_deg)
        d = np.array([d[0], d[1] * math.cos(a) - d[2] * math.sin(a), d[1] * math.sin(a) + d[2] * math.cos(a)])
    return pts


def _hand_world(curls: tuple[float, float, float, float]) -> np.ndarray:
    """21 hand landmarks (m): wrist at the origin, fingers along +y, bent by ``curls`` (deg per joint)."""
    pts = np.zeros((21, 3))
    pts[1:5] = [[-0.02, 0.02 + 0.01 * k, 0.0] for k in range(4)]  # thumb, roughly
    for f, (x, curl) in enumerate(zip((-0.02, 0.0, 0.02, 0.04), curls)):
        pts[5 + 4 * f : 9 + 4 * f] = _finger(np.array([x, 0.08, 0.0]), np.array([0.0, 1.0, 0.0]), curl)
    return pts


def _hand(pointing: bool = False, open_: bool = False) -> HandShape:
    curls = (0.0, 0.0, 0.0, 0.0) if open_ else (5.0, 80.0, 80.0, 80.0) if pointing else (80.0, 80.0, 80.0, 80.0)
    world = _hand_world(curls)
    return read_hand(world[:, :2] * 1000.0 + 300.0, world)


def test_finger_states_tell_a_pointing_hand_from_an_open_hand_and_a_fist():
    assert _hand(pointing=True).pointing and not _hand(pointing=True).open
    assert _hand(open_=True).open and not _hand(open_=True).pointing
    fist = _hand()
    assert not fist.pointing and not fist.open and not any(fist.extended)
    extended, curled = finger_states(_hand_world((5.0, 80.0, 80.0, 5.0)))  # index and pinky out
    assert extended == (True, False, False, True) and curled == (False, True, True, False)
    world = _hand_world((5.0, 5.0, 80.0, 80.0))  # index and middle out, a 'V': not a point
    assert not read_hand(world[:, :2] * 1000.0, world).pointing
    np.testing.assert_allclose(_hand(pointing=True).index_direction, [0.0, 1.0], atol=0.05)


def test_an_open_hand_vetoes_and_a_pointing_hand_gives_the_fingertip():
    body = Body()
    lamp = np.array([2.0, -1.5, 0.1])
    body.point("left", lamp)
    person = body.person()
    (arm,) = person.pose.arms
    arm.hand = _hand(open_=True)  # reaching or presenting with an open palm
    assert not arm_points(arm) and point_reading(person, [_target(1, lamp)], 15.0) is None
    arm.hand = _hand(pointing=True)
    arm.hand.index_tip = arm.wrist + 40.0 * arm.direction
    np.testing.assert_allclose(arm.tip, arm.hand.index_tip)
    assert point_reading(person, [_target(1, lamp)], 15.0).target.mark == 1


def test_the_hands_model_loads_on_first_use_and_finds_no_hand_on_a_wall():
    model = HAND_MODELS["mediapipe"]()
    assert model._model is None  # nothing loaded at construction
    wall = np.full((480, 640, 3), 180, dtype=np.uint8)
    arm = Arm("left", np.array([300.0, 200.0]), np.array([340.0, 210.0]), np.array([380.0, 220.0]), True, False, 60.0)
    assert model.read(wall, arm, np.zeros((33, 2)), np.zeros(33)) is None
    assert model._model is not None
    model.close()


# --------------------------------------------------------------------------- held for a moment


def _series(pointing_at: set[int], n: int = 10, hz: float = 10.0) -> list[FrameAnalysis]:
    """``n`` samples of one person; in those listed the arm points sideways at the lamp, else it hangs."""
    out = []
    for k in range(n):
        body = Body()
        if k in pointing_at:
            body.point("left", [2.0, -1.5, 0.1])
        else:
            body.arm_to("left", body.joints[11] + [0.0, -0.04, -0.54])
        out.append(FrameAnalysis(int(k * S / hz), k, 640, 480, [body.person()]))
    return out


def _pointing(samples: list[FrameAnalysis], start_ns: int = 0, held: dict | None = None):
    targets = [_target(1, [2.0, -1.5, 0.1]), _target(2, [2.0, 1.5, 0.1])]
    found = find_events(samples, targets, {"P1": 2.0}, (525.0, 525.0, 320.0, 240.0), start_ns, EventSettings(), held)
    return [f for f in found if f.type == "pointing"]


def test_a_single_frame_spike_does_not_fire():
    assert _pointing(_series({4})) == []
    assert _pointing(_series({4, 5})) == []  # two samples: 0.1 s, still no point
    assert _pointing(_series({2, 7})) == []  # two apart


def test_a_point_held_for_three_samples_fires_with_its_target_and_onset():
    (finding,) = _pointing(_series({4, 5, 6}))
    assert finding.target.mark == 1 and finding.onset_s == pytest.approx(0.4)
    (finding,) = _pointing(_series({3, 4, 6, 7}))  # one sample missed in between: still held
    assert finding.target.mark == 1
    assert _pointing(_series({0, 1, 6, 7})) == []  # two short points half a second apart


# --------------------------------------------------------------------------- real photographs


def _letterbox(rgb: np.ndarray, width: int = 640, height: int = 480) -> np.ndarray:
    h, w = rgb.shape[:2]
    s = min(width / w, height / h)
    small = cv2.resize(rgb, (int(w * s), int(h * s)), interpolation=cv2.INTER_AREA)
    out = np.full((height, width, 3), 40, dtype=np.uint8)
    y0, x0 = (height - small.shape[0]) // 2, (width - small.shape[1]) // 2
    out[y0 : y0 + small.shape[0], x0 : x0 + small.shape[1]] = small
    return out


@pytest.fixture(scope="module")
def pipeline():
    p = FramePipeline(ModelSettings(masks="none", objects="none"))
    yield p
    p.close()


@pytest.mark.parametrize("name", PHOTOS)
def test_no_pointing_on_real_photos_of_people_who_do_not_point(name, pipeline):
    rgb = _letterbox(cv2.cvtColor(cv2.imread(str(DATA / name)), cv2.COLOR_BGR2RGB))
    pipeline.reset()
    samples = [pipeline.people(rgb, k * S // 10, k) for k in range(5)]
    assert any(a.people for a in samples), f"nobody found on {name}"
    # candidates all over the frame, with and without depth (the person a flat board at 1.5 m)
    targets = [
        Target(10 + i, f"O{i}", (u, v), None)
        for i, (u, v) in enumerate([(60, 60), (580, 60), (60, 420), (580, 420), (320, 440)])
    ]
    assert [
        f
        for f in find_events(samples, targets, {}, (525.0, 525.0, 320.0, 240.0), 0, EventSettings())
        if f.type == "pointing"
    ] == []
    flat = np.full((480, 640), 1.5, dtype=np.float32)
    for a in samples:
        lift_arms(a, flat, CAM)
        for person in a.people:
            assert point_reading(person, targets, 15.0) is None


def test_hands_run_only_for_arms_that_may_be_pointing(pipeline):
    rgb = _letterbox(cv2.cvtColor(cv2.imread(str(DATA / "astronaut.jpg")), cv2.COLOR_BGR2RGB))
    pipeline.reset()
    result = pipeline.people(rgb, 0, 0)
    assert result.people and "hands" not in result.timings.ms  # no arm that may point: nothing spent


# --------------------------------------------------------------------------- a rendered person who points


@pytest.mark.parametrize(
    ("scenario", "actor", "cycle"), [("h1-001-point-speech", "noah", 5), ("h1-002-point", "bob", 5)]
)
def test_a_rendered_person_pointing_towards_the_camera_is_found_pointing_at_the_target(
    scenario, actor, cycle, pipeline
):
    """The suite's point events (the arm rises from the shoulder towards an object on the table
    between the person and the camera, mostly along the view): the frames of the pointing
    cycle through the real face, pose and hand models, lifted with the rendered depth."""
    from common.frames import depth_to_metres
    from common.scenario import load_scenario
    from simulation.render import RenderSettings, ScenarioRenderer

    suite = Path(__file__).resolve().parents[2] / "simulation" / "suite" / "H1"
    sc = load_scenario(next(suite.glob(f"{scenario}*.yaml")))
    renderer = ScenarioRenderer(sc, settings=RenderSettings(fps=10, seed=0))
    cam = renderer.camera
    event = next(e for e in sc.events if e.action == "point" and e.actor == actor)
    targets = []
    for i, obj in enumerate(sc.objects):
        p = renderer.target_position(obj.id)
        u, v, _ = cam.project(p)
        targets.append(Target(i + 1, obj.id, (float(u), float(v)), tuple(float(c) for c in cam.to_optical(p))))
    head_u = cam.project(np.asarray(sc.person(actor).head))[0]
    pipeline.reset()
    start = int(round(cycle * sc.cycle_s * 10))
    samples = []
    for k in range(start, start + int(round(sc.cycle_s * 10))):
        frame = renderer.frame(k)
        analysis = pipeline.people(frame.color, k * S // 10, k)
        hands = lambda which, a=analysis, rgb=frame.color: pipeline.hands_for(rgb, a, which)  # noqa: E731
        lift_arms(analysis, depth_to_metres(frame.depth, frame.depth_scale), cam, hands)
        samples.append(analysis)
    tracks = {p.track_id for a in samples for p in a.people if abs(_centre_u(p) - head_u) < 40}
    found = find_events(samples, targets, {}, (cam.fx, cam.fy, cam.cx, cam.cy), start * S // 10, EventSettings())
    pointing = [f for f in found if f.type == "pointing" and f.actor in tracks]
    assert pointing and pointing[0].target is not None and pointing[0].target.track_id == event.target
    assert all(f.actor in tracks for f in found if f.type == "pointing")  # nobody else points
    assert any("hands" in a.timings.ms for a in samples)  # the pointing arm's hand was looked at, once in 3-D


def _centre_u(person: PersonObs) -> float:
    box = getattr(person, "head_box", None) or person.face.box
    return (box[0] + box[2]) / 2


def test_a_point_is_held_in_time_at_a_low_sample_rate():
    # a loaded host sampled the window at 4 Hz: two samples 0.25 s apart are a held point
    (finding,) = _pointing(_series({3, 4}, n=6, hz=4.0))
    assert finding.target.mark == 1 and finding.onset_s == pytest.approx(0.75)
    (finding,) = _pointing(_series({1, 3}, n=6, hz=4.0))  # one sample missed in between
    assert finding.target.mark == 1
    assert _pointing(_series({3}, n=6, hz=4.0)) == []  # one frame is no point, however slow the rate
    assert _pointing(_series({0, 5}, n=6, hz=4.0)) == []  # 1.25 s apart: two glimpses, not a hold
    # at the nominal rate a hold still needs three samples
    assert _pointing(_series({4, 5}, n=10, hz=10.0)) == []


def _next_window(pointing_at: set[int], down_at: set[int] = frozenset(), n: int = 10) -> list[FrameAnalysis]:
    """The window after ``_series``'s (from 1 s, 10 Hz): the arm points in ``pointing_at``, hangs in
    ``down_at`` and is not seen (the pose model found no arm) in the other samples."""
    out = []
    for k in range(n):
        body = Body()
        if k in pointing_at:
            body.point("left", [2.0, -1.5, 0.1])
        elif k in down_at:
            body.arm_to("left", body.joints[11] + [0.0, -0.04, -0.54])
        person = body.person()
        if k not in pointing_at | down_at:
            person = PersonObs("P1", person.face, None, BodyPose(person.pose.points, person.pose.visibility, []))
        out.append(FrameAnalysis(S + int(k * S / 10), k, 640, 480, [person]))
    return out


def _held_at_the_end() -> dict[str, HeldPoint]:
    (finding,) = _pointing(_series({6, 7, 8}))
    assert finding.until_s == pytest.approx(0.8) and finding.side == "left"
    return {"P1": HeldPoint(finding.side, finding.target.track_id, round(finding.until_s * S))}


def test_a_point_held_into_the_next_window_goes_on_on_one_sighting():
    held = _held_at_the_end()
    assert _pointing(_next_window({4}), S) == []  # alone, one sighting is no point
    (finding,) = _pointing(_next_window({4}), S, held)
    assert finding.target.mark == 1 and finding.onset_s == 0.0 and finding.until_s == pytest.approx(0.4)


def test_a_carried_point_ends_when_the_arm_is_seen_down_or_too_long_unseen_or_aims_elsewhere():
    held = _held_at_the_end()
    assert _pointing(_next_window({4}, down_at={2}), S, held) == []  # lowered, then a glimpse
    far = {"P1": HeldPoint("left", "O1", round(0.8 * S) - round(1.2 * S))}  # last seen 1.5 s + before
    assert _pointing(_next_window({4}), S, far) == []
    other = {"P1": HeldPoint("left", "O2", round(0.8 * S))}  # it pointed at the other target
    assert _pointing(_next_window({4}), S, other) == []
    right = {"P1": HeldPoint("right", "O1", round(0.8 * S))}  # with the other arm
    assert _pointing(_next_window({4}), S, right) == []
