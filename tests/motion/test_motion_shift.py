"""MotionGenerator: the in-process API the service and the demo use (shipped checkpoint)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from common.errors import RejectedInput
from common.geometry import gaze_error
from common.robot import JOINTS, load_robot
from services.motion.model import load_default
from services.motion.shift import MotionGenerator, ShiftSettings
from services.motion.synthetic import generate


@pytest.fixture(scope="module")
def robot():
    return load_robot("head")


@pytest.fixture(scope="module")
def checkpoint():
    return load_default()


@pytest.fixture(scope="module")
def conditions(robot):
    d = generate(robot, 60, seed=11)
    return [(d.eye[i], d.head[i], d.target[i]) for i in range(len(d))]


def test_increments_compose_to_final_poses_inside_the_limits(checkpoint, robot, conditions):
    gen = MotionGenerator.from_checkpoint(checkpoint, robot, ShiftSettings(seed=0, refine_eyes=False))
    for eye, head, target in conditions:
        s = gen.shift(eye, head, target)
        start = np.array(s.eye_start.as_tuple() + s.head_start.as_tuple())
        final = np.array(s.eye_final.as_tuple() + s.head_final.as_tuple())
        delta = np.array(s.d_eye.as_tuple() + s.d_head.as_tuple())
        np.testing.assert_allclose(start + delta, final, atol=1e-12)
        for i, joint in enumerate(JOINTS):
            lo, hi = robot.limits_rad(joint)
            assert lo - 1e-12 <= final[i] <= hi + 1e-12
        k = checkpoint.model.vq.codes
        assert len(s.code_probs) == k and math.isclose(sum(s.code_probs), 1.0, abs_tol=1e-6)
        assert 0 <= s.code < k and not s.refined and s.latency_s > 0


def test_refinement_puts_the_gaze_on_the_target(checkpoint, robot, conditions):
    raw = MotionGenerator.from_checkpoint(checkpoint, robot, ShiftSettings(mode="argmax", refine_eyes=False))
    refined = MotionGenerator.from_checkpoint(checkpoint, robot, ShiftSettings(mode="argmax", refine_eyes=True))

    def err(s):
        return math.degrees(
            gaze_error(s.eye_final.as_tuple(), s.head_final.as_tuple(), s.target_point, robot.eye_offset_m)
        )

    raw_err = [err(raw.shift(*c)) for c in conditions]
    fine = [refined.shift(*c) for c in conditions]
    assert max(err(s) for s in fine) < 0.01  # deg; exact (< 1e-6) unless a joint ends at its limit
    assert np.mean(raw_err) > 0.1  # the decoder alone is not exact: refinement does something
    for c, s in zip(conditions, fine):  # the head keeps the decoded motion unless the eyes could not reach
        r = raw.shift(*c)
        if "eye_yaw" not in s.clamped and abs(s.eye_final.yaw) < math.radians(34):
            assert s.head_final.yaw == pytest.approx(r.head_final.yaw, abs=math.radians(5))


def test_argmax_mode_is_deterministic_and_sampling_is_seeded(checkpoint, robot, conditions):
    eye, head, target = conditions[0]
    a = MotionGenerator.from_checkpoint(checkpoint, robot, ShiftSettings(mode="argmax"))
    codes = {a.shift(eye, head, target).code for _ in range(20)}
    assert codes == {int(np.argmax(a.shift(eye, head, target).code_probs))}
    s1 = MotionGenerator.from_checkpoint(checkpoint, robot, ShiftSettings(seed=4))
    s2 = MotionGenerator.from_checkpoint(checkpoint, robot, ShiftSettings(seed=4))
    assert [s1.shift(eye, head, target).code for _ in range(30)] == [
        s2.shift(eye, head, target).code for _ in range(30)
    ]


def test_sampled_codes_follow_the_prior(checkpoint, robot):
    gen = MotionGenerator.from_checkpoint(checkpoint, robot, ShiftSettings(seed=1))
    eye, head, target = (0.0, 0.0), (0.0, 0.087, 0.0), (1.0, 1.0, 0.1)
    probs = np.array(gen.shift(eye, head, target).code_probs)
    counts = np.bincount([gen.shift(eye, head, target).code for _ in range(4000)], minlength=len(probs))
    np.testing.assert_allclose(counts / counts.sum(), probs, atol=0.03)
    cold = MotionGenerator.from_checkpoint(checkpoint, robot, ShiftSettings(seed=1, temperature=0.01))
    assert {cold.shift(eye, head, target).code for _ in range(50)} == {int(np.argmax(probs))}


@pytest.mark.parametrize(
    "target, reason",
    [
        ((float("nan"), 0.0, 1.0), "NaN"),
        ((0.05, 0.02, 0.03), "inside the head"),
        ((-1.0, 0.1, 0.0), "behind the head"),
        ((0.2, 0.0, 3.0), "out of reach"),
    ],
)
def test_bad_targets_are_rejected_with_a_reason(checkpoint, robot, target, reason):
    gen = MotionGenerator.from_checkpoint(checkpoint, robot)
    with pytest.raises(RejectedInput, match=reason):
        gen.shift((0.0, 0.0), (0.0, 0.0, 0.0), target)
    with pytest.raises(RejectedInput, match="NaN"):
        gen.shift((0.0, float("nan")), (0.0, 0.0, 0.0), (1.0, 0.0, 0.0))


def test_codes_differ_in_head_use_for_one_condition(checkpoint, robot):
    """Diversity: the codes the prior gives weight to decode to clearly different head motions."""
    gen = MotionGenerator.from_checkpoint(checkpoint, robot)
    probs, ys = gen.all_codes((0.0, 0.0), (0.0, 0.087, 0.0), (1.0, 1.0, 0.1))
    likely = probs > 0.05
    assert likely.sum() >= 2
    assert np.degrees(np.ptp(ys[likely, 2])) > 10.0  # head yaw increments span more than 10 deg
