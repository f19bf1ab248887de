"""The synthetic gaze-shift generator, the CSV format and the recording importers."""

from __future__ import annotations

import math

import numpy as np
import pytest

from common.errors import ConfigError
from common.geometry import aim_eyes, gaze_error, gaze_ray
from common.robot import JOINTS, load_robot
from services.motion.data import COLUMNS, read_csv, split_indices, write_csv
from services.motion.importer import ImportConfig, import_recording
from services.motion.synthetic import generate


@pytest.fixture(scope="module")
def robot():
    return load_robot("head")


@pytest.fixture(scope="module")
def data(robot):
    return generate(robot, 805, seed=0)


def test_generator_is_deterministic_by_seed(robot, data):
    again = generate(robot, 805, seed=0)
    other = generate(robot, 805, seed=1)
    np.testing.assert_array_equal(again.d_head, data.d_head)
    assert again.style == data.style
    assert not np.allclose(other.d_head[:50], data.d_head[:50])


def test_every_pose_respects_the_robot_limits(robot, data):
    start = np.concatenate([data.eye, data.head], axis=1)
    final = start + np.concatenate([data.d_eye, data.d_head], axis=1)
    for i, joint in enumerate(JOINTS):
        lo, hi = robot.limits_rad(joint)
        assert np.all(final[:, i] >= lo - 1e-12) and np.all(final[:, i] <= hi + 1e-12), joint
        assert np.all(start[:, i] >= lo - 1e-12) and np.all(start[:, i] <= hi + 1e-12), joint


def test_eyes_land_on_the_target_from_their_translated_centre(robot, data):
    offset = robot.eye_offset_m
    errors = [
        math.degrees(gaze_error(data.eye[i] + data.d_eye[i], data.head[i] + data.d_head[i], data.target[i], offset))
        for i in range(len(data))
    ]
    assert np.mean(errors) < 1.0 and np.max(errors) < 3.0  # only the 0.5 deg eye noise
    # parallax: aiming from the head centre instead would miss near targets by degrees
    near = np.argmin(np.linalg.norm(data.target, axis=1))
    no_parallax = aim_eyes(data.head[near] + data.d_head[near], data.target[near], (0.0, 0.0, 0.0))
    assert math.degrees(gaze_error(no_parallax, data.head[near] + data.d_head[near], data.target[near], offset)) > 3.0


def test_trials_are_sequential_within_a_subject(data):
    same = [i for i in range(1, len(data)) if data.subject[i] == data.subject[i - 1]]
    assert len(same) > len(data) // 2
    for i in same:
        np.testing.assert_allclose(data.eye[i], data.eye[i - 1] + data.d_eye[i - 1], atol=1e-12)
        np.testing.assert_allclose(data.head[i], data.head[i - 1] + data.d_head[i - 1], atol=1e-12)


def test_styles_order_the_head_contribution(data):
    motor = data.d_eye + data.d_head[:, :2] + data.eye  # ≈ target direction in the start head frame
    shift = motor[:, 0] - data.eye[:, 0]
    big = np.abs(shift) > math.radians(25)
    share = {
        s: np.median(
            data.d_head[big & (np.array(data.base_style) == s), 0] / shift[big & (np.array(data.base_style) == s)]
        )
        for s in ("eye_dominant", "synergistic", "head_dominant", "head_aligned")
    }
    assert share["eye_dominant"] < share["synergistic"] < share["head_dominant"] < share["head_aligned"]
    assert len(set(data.base_style)) == 5


def test_csv_round_trip_is_exact(tmp_path, data):
    path = write_csv(data, tmp_path / "shifts.csv")
    header = path.read_text().splitlines()[0].split(",")
    assert tuple(header[: len(COLUMNS)]) == COLUMNS and header[len(COLUMNS) :] == ["style", "subject"]
    back = read_csv(path)
    np.testing.assert_array_equal(back.target, data.target)
    np.testing.assert_array_equal(back.d_eye, data.d_eye)
    assert back.style == data.style and back.subject == data.subject


def test_bad_csv_is_rejected_with_row_and_column(tmp_path):
    missing = tmp_path / "missing.csv"
    missing.write_text("eye_yaw,eye_pitch\n0,0\n")
    with pytest.raises(ConfigError, match="missing columns"):
        read_csv(missing)
    bad = tmp_path / "bad.csv"
    bad.write_text(",".join(COLUMNS) + "\n" + ",".join(["0"] * 5 + ["x"] + ["0"] * 7) + "\n")
    with pytest.raises(ConfigError, match="row 2, column target_x"):
        read_csv(bad)


def test_split_is_eight_to_two_and_disjoint():
    train, val = split_indices(805, 0.2, seed=0)
    assert len(val) == 161 and len(train) == 644 and not set(train) & set(val)


def test_import_per_shift_rows_in_degrees(tmp_path, data):
    rows = [
        "eye0_yaw,eye0_pitch,head0_yaw,head0_pitch,head0_roll,eye1_yaw,eye1_pitch,head1_yaw,head1_pitch,head1_roll,"
        "target_x,target_y,target_z,subject"
    ]
    for i in range(20):
        e1, h1 = data.eye[i] + data.d_eye[i], data.head[i] + data.d_head[i]
        vals = np.degrees(np.concatenate([data.eye[i], data.head[i], e1, h1]))
        rows.append(
            ",".join(repr(float(v)) for v in vals) + "," + ",".join(repr(float(v)) for v in data.target[i]) + ",p1"
        )
    src = tmp_path / "rec.csv"
    src.write_text("\n".join(rows) + "\n")
    out = import_recording(src, "shifts", ImportConfig(degrees=True))
    np.testing.assert_allclose(out.d_head, data.d_head[:20], atol=1e-12)
    np.testing.assert_allclose(out.target, data.target[:20])
    assert out.subject == ["p1"] * 20


def _min_jerk(a: np.ndarray, b: np.ndarray, n: int) -> np.ndarray:
    s = np.linspace(0.0, 1.0, n)[:, None]
    return a + (b - a) * (10 * s**3 - 15 * s**4 + 6 * s**5)


def test_import_time_series_detects_each_shift(tmp_path, data):
    """Fixations joined by minimum-jerk movements at 100 Hz: the detector recovers the start and end poses."""
    rate, k = 100.0, 4
    eye, head = [data.eye[0]], [data.head[0]]
    for i in range(k):
        e1, h1 = data.eye[i] + data.d_eye[i], data.head[i] + data.d_head[i]
        eye += [data.eye[i]] * 40 + list(_min_jerk(data.eye[i], e1, 30)) + [e1] * 40
        head += [data.head[i]] * 40 + list(_min_jerk(data.head[i], h1, 45)) + [h1] * 25
    n = min(len(eye), len(head))
    lines = ["t,eye_yaw,eye_pitch,head_yaw,head_pitch,head_roll"]
    for j in range(n):
        lines.append(",".join(repr(float(v)) for v in [j / rate, *eye[j], *head[j]]))
    src = tmp_path / "series.csv"
    src.write_text("\n".join(lines) + "\n")
    out = import_recording(src, "timeseries", ImportConfig(assumed_distance_m=1.5))
    big = [i for i in range(k) if math.degrees(np.linalg.norm(data.d_eye[i] + data.d_head[i, :2])) > 5]
    assert len(out) == len(big)
    for j, i in enumerate(big):
        np.testing.assert_allclose(out.d_head[j], data.d_head[i], atol=math.radians(0.5))
        np.testing.assert_allclose(out.eye[j], data.eye[i], atol=math.radians(0.5))
    # no target columns: each target lies 1.5 m along the final gaze ray
    for j in range(len(out)):
        origin, direction = gaze_ray(out.eye[j] + out.d_eye[j], out.head[j] + out.d_head[j], (0.08, 0.0, 0.10))
        np.testing.assert_allclose(out.target[j], origin + 1.5 * direction, atol=1e-9)


def test_unknown_recording_kind_is_a_config_error(tmp_path):
    with pytest.raises(ConfigError, match="unknown recording kind"):
        import_recording(tmp_path / "x.csv", "video", ImportConfig())
