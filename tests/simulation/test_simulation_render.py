"""The scenario renderer on real pixels: depth consistent with positions, determinism,
presence, mouth motion, pointing and head turns that the real models read, and audio where
the speak events are."""

from __future__ import annotations

import numpy as np
import pytest

from common.geometry import transform_points
from services.perception.audio import VoiceActivityDetector
from simulation.render import RenderSettings, ScenarioRenderer
from tests.capture.conftest import needs_espeak

FPS = 10.0


@pytest.fixture(scope="module")
def renderer(scene):
    return ScenarioRenderer(scene, settings=RenderSettings(fps=FPS, seed=1))


@pytest.fixture(scope="module")
def clean(scene):
    """No sensor noise: pixel comparisons see only what the scene changes."""
    return ScenarioRenderer(
        scene, settings=RenderSettings(fps=FPS, seed=1, color_noise=0, depth_noise_m=0, depth_holes=0)
    )


def at(r: ScenarioRenderer, t: float):
    return r.frame(int(round(t * FPS)))


def backprojected(r: ScenarioRenderer, frame, mask: np.ndarray) -> np.ndarray:
    """Base-frame points of the valid depth pixels under ``mask``."""
    cam = r.camera
    v, u = np.nonzero(mask & (frame.depth > 0))
    z = frame.depth[v, u] * frame.depth_scale
    pts = np.stack([(u - cam.cx) * z / cam.fx, (v - cam.cy) * z / cam.fy, z], axis=-1)
    return transform_points(cam.T_base_cam, pts)


def test_frames_are_640x480_rgb_and_uint16(renderer) -> None:
    f = at(renderer, 0.5)
    assert f.color.shape == (480, 640, 3) and f.color.dtype == np.uint8
    assert f.depth.shape == (480, 640) and f.depth.dtype == np.uint16
    assert 0.005 < float(np.mean(f.depth == 0)) < 0.03  # the configured ~1% holes


@pytest.mark.parametrize("t", [0.5, 3.5])
def test_object_pixels_backproject_to_their_positions(renderer, scene, t: float) -> None:
    f = at(renderer, t)
    for obj in scene.objects:
        mask = f.labels == f.label_ids.index(obj.id)
        assert mask.sum() > 200, obj.id
        anchor = np.median(backprojected(renderer, f, mask), axis=0)
        assert np.linalg.norm(anchor - np.asarray(obj.position)) <= 0.02, (obj.id, anchor, obj.position)


def test_face_depth_backprojects_to_the_head(renderer, scene) -> None:
    f = at(renderer, 0.5)
    person = scene.person("alice")
    u, v, _ = renderer.camera.project(np.asarray(person.head))
    window = np.zeros(f.depth.shape, bool)
    window[int(v) - 6 : int(v) + 7, int(u) - 6 : int(u) + 7] = True
    anchor = np.median(backprojected(renderer, f, window & (f.labels == f.label_ids.index("alice"))), axis=0)
    assert np.linalg.norm(anchor - np.asarray(person.head)) <= 0.02


def test_table_pixels_lie_on_the_table_plane(renderer) -> None:
    f = at(renderer, 0.5)
    pts = backprojected(renderer, f, f.labels == 1)
    assert len(pts) > 10000
    assert abs(float(np.median(pts[:, 2])) - renderer.table_z) < 0.005


def test_same_seed_same_bytes_other_seed_other_noise(scene, renderer) -> None:
    again = ScenarioRenderer(scene, settings=RenderSettings(fps=FPS, seed=1))
    a, b = renderer.frame(7), again.frame(7)
    assert np.array_equal(a.color, b.color) and np.array_equal(a.depth, b.depth)
    other = ScenarioRenderer(scene, settings=RenderSettings(fps=FPS, seed=2)).frame(7)
    assert np.array_equal(a.labels, other.labels)
    assert not np.array_equal(a.depth, other.depth)


def test_people_appear_and_leave_with_the_scenario(renderer, scene) -> None:
    bob = renderer.label_ids.index("bob")
    for t in (0.5, 1.5, 5.0, 5.5):
        assert not np.any(at(renderer, t).labels == bob), t
    for t in (2.9, 3.3, 4.0):
        assert np.sum(at(renderer, t).labels == bob) > 2000, t
    entering = np.sum(at(renderer, 2.1).labels == bob)  # still walking in from the side
    assert entering < np.sum(at(renderer, 3.0).labels == bob)
    assert np.sum(at(renderer, 4.7).labels == bob) < np.sum(at(renderer, 4.0).labels == bob)  # walking out


def _mouth_box(r: ScenarioRenderer, pid: str) -> tuple[slice, slice]:
    u, v, _ = r.camera.project(np.asarray(r.scenario.person(pid).head))
    v_mouth = v + 26.5 * 0.00101 * r.camera.fy / (1.2 - r.camera_position[0])
    return slice(int(v_mouth) - 8, int(v_mouth) + 12), slice(int(u) - 14, int(u) + 14)


@needs_espeak
def test_mouth_moves_only_while_speaking(clean) -> None:
    span = clean.speech[0]
    box = _mouth_box(clean, "alice")
    rest = at(clean, 0.5).color[box].astype(float)
    times = np.arange(span.start_s, span.end_s, 1 / FPS)
    change_speaking = max(np.abs(at(clean, t).color[box] - rest).mean() for t in times)
    change_quiet = np.abs(at(clean, 0.9).color[box] - rest).mean()
    assert change_speaking > 10.0
    assert change_quiet < 0.5


@needs_espeak
def test_audio_has_speech_exactly_where_speak_events_are(renderer) -> None:
    segments = VoiceActivityDetector().segments(renderer.audio, 16000)
    spans = renderer.speech
    assert len(spans) == 1 and len(segments) == 1, segments
    (start, end), span = segments[0], spans[0]
    assert abs(start - span.start_s) < 0.15 and end <= span.end_s + 0.3
    assert span.start_s == pytest.approx(1.0 + renderer.settings.speech_onset_s)
    assert len(renderer.audio) == 6 * 16000


def test_pointing_arm_reaches_towards_the_target(clean) -> None:
    alice = clean.label_ids.index("alice")
    before, during = at(clean, 2.5).labels == alice, at(clean, 3.5).labels == alice
    arm = during & ~before
    assert arm.sum() > 500
    cup_u = clean.camera.project(np.asarray(clean.scenario.obj("cup").position))[0]
    head_u = clean.camera.project(np.asarray(clean.scenario.person("alice").head))[0]
    vs, us = np.nonzero(arm)
    assert (us.mean() - head_u) * (cup_u - head_u) > 0  # the arm lies on the cup's side


def _mesh_facing(frame, renderer, pid):
    """Facing direction (optical frame, corrected for the viewing ray) read by the real face
    mesh on a close-up of the person's face, and the face's optical-frame position."""
    from common.geometry import invert_transform, transform_points
    from services.perception.events import along_ray
    from services.perception.models.landmarks import MediapipeFaceMesh

    head = transform_points(
        invert_transform(renderer.camera.T_base_cam), np.asarray(renderer.scenario.person(pid).head)
    )
    u, v, _ = renderer.camera.project(np.asarray(renderer.scenario.person(pid).head))
    half = 0.09 * renderer.camera.fx / head[2]  # a face box ~18 cm across
    mesh = MediapipeFaceMesh()
    try:
        lm = mesh.landmarks(frame.color, pid, (u - half, v - half, u + half, v + half))
    finally:
        mesh.close()
    assert lm is not None, "the face mesh finds no face"
    return along_ray(lm.facing_cam, head), head


def _angle(a, b) -> float:
    return float(np.degrees(np.arccos(np.clip(np.dot(a, b) / np.linalg.norm(a) / np.linalg.norm(b), -1, 1))))


def test_looking_turns_the_head_so_a_face_mesh_reads_the_target(clean, scene) -> None:
    """The real face mesh reads a rendered head turn: at rest alice faces the camera; looking
    at the book (within the renderer's 50° limit) it reads her facing the book within 12°;
    looking at bob (beside her, ~95° away) it reads her turned towards him by the 50° limit."""
    from common.geometry import invert_transform, transform_points
    from simulation.render import ScenarioRenderer

    to_cam = invert_transform(clean.camera.T_base_cam)
    rest, head = _mesh_facing(at(clean, 0.5), clean, "alice")
    assert _angle(rest, -head) < 10.0
    bob = transform_points(to_cam, np.asarray(scene.person("bob").head))
    turned, _ = _mesh_facing(at(clean, 4.5), clean, "alice")
    assert _angle(rest, bob - head) - _angle(turned, bob - head) > 35.0
    data = scene.model_dump()
    data["events"] = [{"cycle": 1, "actor": "alice", "action": "look", "target": "book"}]
    at_book = ScenarioRenderer(type(scene).model_validate(data), settings=clean.settings)
    book = transform_points(to_cam, np.asarray(scene.obj("book").position))
    looking, _ = _mesh_facing(at(at_book, 1.5), at_book, "alice")
    assert _angle(looking, book - head) < 12.0 < _angle(rest, book - head)
    alice = clean.label_ids.index("alice")
    assert np.array_equal(at(clean, 0.5).labels == alice, at(clean, 0.9).labels == alice)  # the body does not turn


def test_pointing_arm_is_an_arm_to_the_pose_model(clean) -> None:
    """The drawn arm (sleeve photo texture, hand with an index finger) is read by mediapipe
    Pose as a straight arm whose shoulder→wrist ray passes the cup."""
    from services.perception.events import _angle as angle2
    from services.perception.models.faces import MediapipeFaceDetector
    from services.perception.models.pose import MediapipePose

    frame = at(clean, 3.5)
    faces = MediapipeFaceDetector(model_selection=1).detect(frame.color)
    u_alice = clean.camera.project(np.asarray(clean.scenario.person("alice").head))[0]
    face = min(faces, key=lambda f: abs((f.box[0] + f.box[2]) / 2 - u_alice))
    pose = MediapipePose()
    try:
        body = pose.estimate(frame.color, "alice", face.box, [f.box for f in faces if f is not face])
    finally:
        pose.close()
    assert body is not None
    arms = [a for a in body.arms if a.extended]
    assert arms, body.arms
    cup = clean.camera.project(np.asarray(clean.scenario.obj("cup").position))[:2]
    assert min(angle2(a.direction, cup - a.shoulder) for a in arms) < 15.0


def test_waving_raises_an_arm_that_swings(clean) -> None:
    bob = clean.label_ids.index("bob")
    a, b = at(clean, 2.8).labels == bob, at(clean, 2.9).labels == bob
    still = at(clean, 3.5).labels == bob
    raised = a & ~still
    assert raised.sum() > 500  # an arm that is not there when bob is not waving
    u_head, v_head, _ = clean.camera.project(np.asarray(clean.scenario.person("bob").head))
    rows = np.nonzero(raised)[0]
    assert rows.min() < v_head  # the hand is up at head height
    assert 0 < rows.min() and np.nonzero(raised)[1].max() < clean.camera.width - 1  # and inside the image
    assert np.sum(a ^ b) > 200  # and it moves between frames


@needs_espeak
def test_espeak_renders_are_cached_on_disk(say, monkeypatch) -> None:
    from simulation.render import voice as speech

    first = say("the cache keeps this sentence")
    speech._MEMORY.clear()
    monkeypatch.setattr(
        speech.subprocess, "run", lambda *a, **k: (_ for _ in ()).throw(AssertionError("espeak called"))
    )
    assert np.array_equal(say("the cache keeps this sentence"), first)  # read from the cache folder
