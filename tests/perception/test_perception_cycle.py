"""The per-cycle scene: windows by sensor stamps, candidates, events, bad input, speech."""

from __future__ import annotations

import logging
import shutil
import subprocess

import cv2
import numpy as np
import pytest

from common.codec import decode, encode
from common.messages import AudioChunk, ColorFrame, SceneObservation
from services.perception.cycle import CycleBuilder
from services.perception.events import EventSettings, Target, along_ray, find_events
from services.perception.models.base import Arm, BodyPose, FaceDetection, FaceLandmarks
from services.perception.models.pipeline import FrameAnalysis, PersonObs
from services.perception.settings import Settings as PerceptionSettings

from .frames import color_frame, depth_frame

S = 1_000_000_000
T0 = 5 * S
FPS = 10


def _settings(**kw) -> PerceptionSettings:
    settings = PerceptionSettings(**kw)
    settings.speech.enabled = False
    return settings


@pytest.fixture(scope="module")
def empty_table():
    from services.perception.samples import render_sample

    return render_sample(person=False)


def feed(builder, rgb, depth_raw, start_frame, n_frames, **over):
    scenes = []
    for i in range(start_frame, start_frame + n_frames):
        stamp = T0 + i * S // FPS
        if depth_raw is not None:
            builder.add_depth(depth_frame(depth_raw, i, stamp))
        scenes += builder.add_color(over.get("frame", color_frame)(rgb, i, stamp))
    return scenes


def test_scenes_per_window_with_candidates(sample):
    builder = CycleBuilder(_settings(), camera=sample.camera)
    scenes = feed(builder, sample.rgb, sample.depth_raw, 0, 31)  # 3.1 s: windows 0 and 1 close
    builder.close()
    assert [s.cycle for s in scenes] == [0, 1]
    for scene in scenes:
        assert scene.window_end_ns - scene.window_start_ns == int(1.5 * S)
        people = [c for c in scene.candidates if c.category == "person"]
        objects = [c for c in scene.candidates if c.category == "object"]
        assert len(people) == 1 and len(objects) == 3
        assert sorted(c.mark for c in scene.candidates) == [1, 2, 3, 4]
        person = people[0]
        assert person.depth_valid and person.point_3d is not None
        assert person.point_2d == pytest.approx(
            ((person.face_box[0] + person.face_box[2]) / 2, (person.face_box[1] + person.face_box[3]) / 2)
        )
        # the face is 1.3 m from the camera along its axis
        assert 1.25 < np.linalg.norm(np.subtract(person.point_3d, sample.camera.T_base_cam[:3, 3])) < 1.45
        for obj in objects:
            assert obj.point_2d == pytest.approx(((obj.box[0] + obj.box[2]) / 2, (obj.box[1] + obj.box[3]) / 2))
            assert obj.depth_valid and obj.point_3d[2] > -0.31  # on or above the table top
        image = cv2.imdecode(np.frombuffer(scene.image, np.uint8), cv2.IMREAD_COLOR)
        assert image.shape == (480, 640, 3) and (scene.image_width, scene.image_height) == (640, 480)
        for c in scene.candidates:
            assert f"[{c.mark}]" in scene.description
        assert scene.timings_ms["frames_sampled"] >= 10 and scene.timings_ms["close"] > 0
        assert decode(encode(scene), SceneObservation) == scene
    # ids and marks stay from one cycle to the next
    assert [(c.track_id, c.mark) for c in scenes[0].candidates] == [(c.track_id, c.mark) for c in scenes[1].candidates]
    assert scenes[0].events == [] and scenes[1].events == []  # a still photo: nobody enters, points, waves


def test_entered_then_left(sample, empty_table):
    settings = _settings()
    settings.models.person_max_age_s = 0.5
    builder = CycleBuilder(settings, camera=sample.camera)
    scenes = feed(builder, empty_table.rgb, empty_table.depth_raw, 0, 15)  # cycle 0: empty table
    scenes += feed(builder, sample.rgb, sample.depth_raw, 15, 15)  # cycle 1: the astronaut arrives
    scenes += feed(builder, empty_table.rgb, empty_table.depth_raw, 30, 16)  # cycle 2: she is gone
    builder.close()
    assert [s.cycle for s in scenes] == [0, 1, 2]
    assert not any(c.category == "person" for c in scenes[0].candidates)
    (entered,) = [e for e in scenes[1].events if e.type == "entered"]
    person = next(c for c in scenes[1].candidates if c.category == "person")
    assert entered.actor == person.track_id and entered.actor_mark == person.mark
    assert 0.0 <= entered.onset_s < 0.3
    (left,) = [e for e in scenes[2].events if e.type == "left"]
    assert left.actor == person.track_id and left.actor_mark is None
    assert f"Track {person.track_id} left the scene." in scenes[2].description
    assert not any(c.category == "person" for c in scenes[2].candidates)


def _garbage_frames(rgb, i, stamp):
    kinds = [
        ColorFrame(index=i, stamp_ns=stamp, width=640, height=480, encoding="jpeg", data=b"\xff\xd8 not a jpeg"),
        ColorFrame(index=i, stamp_ns=stamp, width=640, height=480, encoding="rgb8", data=b"\x00" * 1000),
        ColorFrame(index=i, stamp_ns=stamp, width=640, height=480, encoding="png", data=b""),
        color_frame(cv2.resize(rgb, (320, 240)), i, stamp).model_copy(update={"width": 640, "height": 480}),
    ]
    return kinds[i % len(kinds)]


def test_depth_decimated_for_a_narrow_link_gives_the_same_anchors(sample):
    from common.frames import decimate_depth

    scenes = {}
    for factor in (1, 2):
        builder = CycleBuilder(_settings(), camera=sample.camera)
        scenes[factor] = feed(builder, sample.rgb, decimate_depth(sample.depth_raw, factor), 0, 16)
        builder.close()
    full, half = (sorted(scenes[f][0].candidates, key=lambda c: c.mark) for f in (1, 2))
    assert [c.category for c in half] == [c.category for c in full]
    for a, b in zip(full, half, strict=True):
        assert b.depth_valid and np.linalg.norm(np.subtract(a.point_3d, b.point_3d)) < 0.03


def test_corrupt_frames_and_mismatched_depth_do_not_stop_the_cycle(sample, caplog):
    builder = CycleBuilder(_settings(), camera=sample.camera)
    small_depth = cv2.resize(sample.depth_raw, (300, 240), interpolation=cv2.INTER_NEAREST)  # no integer factor
    with caplog.at_level(logging.WARNING):
        scenes = feed(builder, sample.rgb, small_depth, 0, 10, frame=_garbage_frames)  # every frame is bad
        scenes += feed(builder, sample.rgb, small_depth, 10, 11)  # good colour, depth of the wrong size
        scenes += feed(builder, sample.rgb, sample.depth_raw, 21, 12)  # all good again
    builder.close()
    messages = " ".join(r.getMessage() for r in caplog.records)
    assert "does not decode" in messages and "needs 921600" in messages and "is empty" in messages
    assert "holds a 320x240 image" in messages  # refused before it is decoded
    assert "depth frame" in messages and "300x240" in messages
    assert [s.cycle for s in scenes] == [0, 1]
    assert scenes[0].timings_ms["frames_bad"] >= 10
    person = next(c for c in scenes[0].candidates if c.category == "person")
    assert not person.depth_valid and person.point_3d is None  # depth did not fit: flagged, not zero
    assert "no depth" in scenes[0].description
    assert all(c.depth_valid for c in scenes[1].candidates)


def test_a_window_of_tiny_frames_does_not_shrink_the_camera(sample):
    """A window whose frames are all 1x1 (valid, hostile) is analysed at that size; the camera that
    later frames are checked against stays CameraInfo's, so the next full-size frames still count."""
    builder = CycleBuilder(_settings(), camera=sample.camera)
    tiny = np.zeros((1, 1, 3), np.uint8)
    scenes = feed(builder, tiny, None, 0, 16)  # window 0: one pixel per frame
    scenes += feed(builder, sample.rgb, sample.depth_raw, 16, 32)
    builder.close()
    assert builder.camera.width == sample.camera.width and builder.camera.height == sample.camera.height
    assert [s.cycle for s in scenes][-2:] == [1, 2]
    assert any(c.category == "person" for c in scenes[-1].candidates)


def test_clock_stops_without_frames_and_restarts(sample):
    builder = CycleBuilder(_settings(), camera=sample.camera)
    scenes = feed(builder, sample.rgb, None, 0, 5)
    assert builder.deadline_ns() == T0 + int(1.55 * S)
    assert builder.tick(T0 + int(1.5 * S)) == []  # within the grace period
    scenes += builder.tick(T0 + int(1.56 * S))
    scenes += builder.tick(T0 + 10 * S)  # an empty window: nothing, and the clock stops
    assert builder.deadline_ns() is None
    scenes += feed(builder, sample.rgb, None, 100, 16)  # frames resume 10 s later
    builder.close()
    assert [s.cycle for s in scenes] == [0, 1]
    assert scenes[1].window_start_ns == T0 + 10 * S


def _person(track, box, facing=None, arms=()):
    face = FaceDetection(box, 0.9)
    lm = None
    if facing is not None:
        f = np.asarray(facing, float) / np.linalg.norm(facing)
        lm = FaceLandmarks(np.zeros((468, 3)), box, 0.1, f, 0.0, 0.0)
    pose = BodyPose(np.zeros((33, 2)), np.ones(33), list(arms)) if arms else None
    return PersonObs(track, face, lm, pose)


def test_find_events_looking_and_pointing():
    fx = fy = 500.0
    cx, cy = 320.0, 240.0
    # a cup 1 m ahead, low on the right; the person 1.5 m away on the left faces it
    cup = Target(2, "O1", (420.0, 340.0), (0.2, 0.2, 1.0))
    other = Target(3, "O2", (100.0, 300.0), (-0.5, 0.1, 1.2))
    face_box = (170.0, 140.0, 220.0, 190.0)  # centre (195, 165): at 1.5 m -> (-0.375, -0.225, 1.5)
    origin = np.array([-0.375, -0.225, 1.5])
    facing = np.array(cup.point_cam) - origin
    arm = Arm("right", np.array([200.0, 250.0]), np.array([280.0, 290.0]), np.array([340.0, 310.0]), True, False, 60.0)
    samples = [
        FrameAnalysis(T0 + k * S // 10, k, 640, 480, [_person("P1", face_box, facing, [arm])]) for k in range(10)
    ]
    findings = find_events(samples, [cup, other], {"P1": 1.5}, (fx, fy, cx, cy), T0, EventSettings())
    by_type = {f.type: f for f in findings}
    assert by_type["looking"].target.mark == 2 and by_type["looking"].confidence == 1.0
    assert by_type["pointing"].target.mark == 2
    assert "waving" not in by_type
    # facing the camera instead: looking at nobody marked
    samples = [FrameAnalysis(T0, 0, 640, 480, [_person("P1", face_box, -origin)])]
    assert find_events(samples, [cup, other], {"P1": 1.5}, (fx, fy, cx, cy), T0, EventSettings()) == []


def test_find_events_waving():
    def raised(x):
        return Arm("left", np.array([300.0, 300.0]), np.array([320.0, 240.0]), np.array([x, 180.0]), False, True, 80.0)

    xs = [300, 350, 300, 350, 300, 350]
    samples = [
        FrameAnalysis(T0 + k * S // 10, k, 640, 480, [_person("P1", (280.0, 100.0, 330.0, 150.0), arms=[raised(x)])])
        for k, x in enumerate(xs)
    ]
    findings = find_events(samples, [], {}, (500.0, 500.0, 320.0, 240.0), T0, EventSettings())
    assert [f.type for f in findings] == ["waving"]
    still = [
        FrameAnalysis(T0 + k * S // 10, k, 640, 480, [_person("P1", (280.0, 100.0, 330.0, 150.0), arms=[raised(330)])])
        for k in range(6)
    ]
    assert find_events(still, [], {}, (500.0, 500.0, 320.0, 240.0), T0, EventSettings()) == []


@pytest.mark.slow
@pytest.mark.skipif(shutil.which("espeak-ng") is None, reason="espeak-ng is not installed")
def test_transcript_of_spoken_words_joins_a_scene(sample, tmp_path):
    """espeak-ng says 'look at the red cup' during cycle 0; its transcript comes with a scene."""
    from common.audio import read_wav

    wav = tmp_path / "cup.wav"
    subprocess.run(["espeak-ng", "-w", str(wav), "look at the red cup"], check=True)
    pcm, sr = read_wav(wav)
    rng = np.random.default_rng(0)
    audio = np.concatenate([np.zeros(int(0.3 * sr), np.int16), pcm, np.zeros(int(3.5 * sr), np.int16)])
    audio = np.clip(audio + rng.normal(0, 30, len(audio)), -32768, 32767).astype(np.int16)
    settings = PerceptionSettings(sample_hz=5)
    settings.speech.asr_wait_s = 5.0  # the test waits for recognition; the service does not
    settings.speech.vocabulary = ["red cup", "blue box", "green box"]  # what a user lists for their room
    builder = CycleBuilder(settings, camera=sample.camera)
    chunk = sr // 20
    scenes = []
    n_chunks = len(audio) // chunk
    for i in range(45):
        stamp = T0 + i * S // FPS
        for a in range(2 * i, min(2 * i + 2, n_chunks)):
            builder.add_audio(
                AudioChunk(
                    index=a,
                    stamp_ns=T0 + a * S // 20,
                    sample_rate=sr,
                    data=audio[a * chunk : (a + 1) * chunk].tobytes(),
                )
            )
        scenes += builder.add_color(color_frame(sample.rgb, i, stamp))
    builder.close()
    assert [s.cycle for s in scenes] == [0, 1]
    heard = " ".join(s.transcript for s in scenes)
    assert "cup" in heard.split(), heard
    assert any(f'"{s.transcript}"' in s.description for s in scenes if s.transcript)


def _towards(origin, side, deg: float, dist: float = 1.0) -> np.ndarray:
    """The point ``dist`` from ``origin`` in the direction turned ``deg`` from the camera towards ``side``."""
    to_camera = -origin / np.linalg.norm(origin)
    side = side - (side @ to_camera) * to_camera
    side = side / np.linalg.norm(side)
    a = np.radians(deg)
    return origin + dist * (np.cos(a) * to_camera + np.sin(a) * side)


def test_a_look_the_eyes_carry_past_the_head_is_read_on_the_far_target():
    """The head turned 40° from the camera, the gaze 65°: with the eyes' lead (25°) the target is
    the one looked at; without it (the head's facing only) nobody is. A target the head faces
    comes first; the lead never reaches back toward the camera."""
    fx = fy = 500.0
    cx, cy = 320.0, 240.0
    face_box = (170.0, 140.0, 220.0, 190.0)
    origin = np.array([-0.375, -0.225, 1.5])
    side = np.array([1.0, 0.0, 0.0])
    facing_cam = _towards(origin, side, 40.0) - origin
    to_cam = np.column_stack([along_ray(e, origin) for e in np.eye(3)])  # crop frame -> optical frame
    facing = to_cam.T @ facing_cam  # as the face mesh reads it in the face's crop
    far = Target(2, "O1", (420.0, 340.0), tuple(_towards(origin, side, 65.0)))
    faced = Target(3, "O2", (300.0, 300.0), tuple(_towards(origin, side, 41.0, 0.8)))
    back = Target(4, "O3", (250.0, 300.0), tuple(_towards(origin, side, 12.0)))
    samples = [FrameAnalysis(T0 + k * S // 10, k, 640, 480, [_person("P1", face_box, facing)]) for k in range(5)]

    def looked(targets, lead):
        found = find_events(samples, targets, {"P1": 1.5}, (fx, fy, cx, cy), T0, EventSettings(look_eye_lead_deg=lead))
        return [f.target.mark for f in found if f.type == "looking"]

    assert looked([far], 0.0) == [] and looked([far], 25.0) == [2]
    assert looked([far, faced], 25.0) == [3]
    assert looked([back], 25.0) == []
