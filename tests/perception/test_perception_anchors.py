"""3-D anchors against synthetic depth with holes, noise and mixed edge pixels."""

from __future__ import annotations

import numpy as np
import pytest

from common.frames import depth_to_metres
from services.perception.anchors import anchor, box_region, robust_depth
from services.perception.bench import synthetic_patch
from services.perception.samples import default_camera


def test_anchor_error_at_1m_with_10_percent_invalid_depth():
    rng = np.random.default_rng(7)
    camera = default_camera()
    errors = []
    for _ in range(25):
        raw, mask, u, v, truth = synthetic_patch(camera, rng, distance_m=1.0, invalid=0.10, noise_m=0.004)
        assert np.count_nonzero(raw[mask] == 0) > 0.05 * np.count_nonzero(mask)
        a = anchor(depth_to_metres(raw, 0.001), mask, (u, v), camera)
        assert a.valid and a.depth_m is not None
        errors.append(np.linalg.norm(np.asarray(a.point_base) - truth))
    assert max(errors) <= 0.02, f"worst anchor error {max(errors) * 100:.2f} cm"


def test_anchor_uses_the_camera_pose():
    """Independent check: a point straight ahead of a camera tilted down 10 degrees."""
    camera = default_camera()
    depth = np.full((480, 640), 1.0, dtype=np.float32)
    a = anchor(depth, box_region(depth.shape, (310, 230, 331, 251)), (camera.cx, camera.cy), camera)
    t = camera.T_base_cam[:3, 3]
    pitch = np.radians(10)
    expected = t + np.array([np.cos(pitch), 0.0, -np.sin(pitch)]) * 1.0
    np.testing.assert_allclose(a.point_base, expected, atol=1e-6)
    np.testing.assert_allclose(a.point_cam, (0.0, 0.0, 1.0), atol=1e-9)


def test_missing_depth_is_flagged_never_zero():
    camera = default_camera()
    empty = np.full((480, 640), np.nan, dtype=np.float32)
    region = box_region(empty.shape, (100, 100, 140, 140))
    a = anchor(empty, region, (120, 120), camera)
    assert a.point_base is None and not a.valid and a.valid_fraction == 0.0
    assert anchor(None, region, (120, 120), camera).point_base is None
    # 95% holes: too few valid pixels to trust
    sparse = np.full((480, 640), np.nan, dtype=np.float32)
    sparse[100:140:5, 100:140:4] = 1.0
    assert anchor(sparse, region, (120, 120), camera).point_base is None


def test_median_ignores_zero_and_outliers():
    raw = np.full((50, 50), 1000, dtype=np.uint16)
    raw[::3] = 0
    raw[:5] = 4000  # background bleeding in at the top rows
    z, fraction = robust_depth(depth_to_metres(raw, 0.001), np.ones((50, 50), bool))
    assert z == pytest.approx(1.0)
    assert fraction == pytest.approx(np.count_nonzero(raw) / raw.size)


def test_sample_scene_anchors_match_ground_truth(sample):
    """The boxes' anchors lie on the boxes' visible surfaces (ray-cast ground truth)."""
    from services.perception.models.objects import DepthObjectDetector

    depth = depth_to_metres(sample.depth_raw, sample.depth_scale)
    x0, y0, x1, y1 = sample.person_box_px
    person = np.zeros(depth.shape, bool)
    person[y0:y1, x0:x1] = True
    person &= ~(depth < sample.person_depth_m - 0.25)
    for obj in DepthObjectDetector().detect(sample.rgb, depth, sample.camera, person):
        box = next(b for b in sample.boxes if b.label.startswith(obj.colour))
        point = ((obj.box[0] + obj.box[2]) / 2, (obj.box[1] + obj.box[3]) / 2)
        a = anchor(depth, obj.mask, point, sample.camera)
        lo = np.array(box.centre_base) - [box.size_m[0] / 2, box.size_m[1] / 2, 0]
        hi = np.array(box.centre_base) + [box.size_m[0] / 2, box.size_m[1] / 2, box.size_m[2]]
        p = np.asarray(a.point_base)
        assert np.all(p >= lo - 0.02) and np.all(p <= hi + 0.02), (obj.label, p, lo, hi)
