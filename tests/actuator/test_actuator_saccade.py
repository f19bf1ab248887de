"""Saccades on the human main sequence: the planned profile, and eye movements executed by the
controller on the servo simulator (real protocol bytes on a pty, one fake clock)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from common.robot import load_robot
from services.actuator.trajectory import (
    SaccadeShape,
    TrajectorySettings,
    plan_shift,
    saccade_duration,
    saccade_shape,
)
from services.behaviour_eval import main_sequence


def _eye_only(amplitude_deg: float, settings: TrajectorySettings | None = None):
    return plan_shift(
        load_robot("head"),
        np.zeros(2),
        np.zeros(3),
        np.radians([amplitude_deg, 0.0]),
        np.zeros(3),
        None,
        settings,
        vor=False,
    )


def _speed(plan, step: float = 1e-4) -> tuple[np.ndarray, np.ndarray]:
    t = np.arange(0.0, plan.eye_duration + step, step)
    pos = np.degrees([plan.eye_at(float(x))[0] for x in t])
    return t, np.abs(np.gradient(pos, t))


@pytest.mark.parametrize("amplitude", [3.0, 10.0, 20.0, 30.0])
def test_planned_saccade_moves_faster_than_30_deg_s_for_the_main_sequence_duration(amplitude):
    t, speed = _speed(_eye_only(amplitude))
    above = t[speed > 30.0]
    assert above[-1] - above[0] == pytest.approx(saccade_duration(amplitude), abs=1e-3)


def test_peak_velocity_grows_with_amplitude_and_saturates_near_500_deg_s():
    peaks = [_speed(_eye_only(a))[1].max() for a in (2.0, 5.0, 10.0, 20.0, 30.0)]
    assert all(b > a for a, b in zip(peaks, peaks[1:]))
    assert 450.0 <= peaks[-1] <= 505.0 and peaks[-1] - peaks[-2] < 0.1 * peaks[-1]


def test_velocity_profile_accelerates_faster_than_it_decelerates():
    for amplitude in (5.0, 15.0, 30.0):
        plan = _eye_only(amplitude)
        assert isinstance(plan.eye_shape, SaccadeShape) and plan.eye_shape.peak_accel > 1.3 * plan.eye_shape.peak_decel
        t, speed = _speed(plan)
        reached = t[np.argmax(speed >= 0.98 * speed.max())]
        assert reached < 0.45 * plan.eye_duration
        assert plan.eye_at(0.5 * plan.eye_duration)[0] > 0.52 * math.radians(amplitude)  # more than half way
    symmetric = saccade_shape(15.0, 0.054, TrajectorySettings(saccade_profile="min_jerk"))
    assert symmetric(0.5) == pytest.approx(0.5)


def test_executed_saccades_follow_the_main_sequence():
    result = main_sequence("main_sequence", amplitudes=(5.0, 10.0, 20.0, 30.0), rate_hz=1000.0)
    assert 2.0 <= result["slope_ms_per_deg"] <= 3.0, result
    assert 20.0 <= result["intercept_ms"] <= 30.0, result
    assert result["peak_velocity_deg_s"] <= 520.0
    assert result["half_time_share"] > 0.52  # executed, the profile is still skewed
    executed = [s["amplitude_deg"] for s in result["saccades"]]
    assert executed == pytest.approx([5.0, 10.0, 20.0, 30.0], abs=0.3)


@pytest.mark.slow
def test_the_symmetric_profile_of_earlier_versions_misses_the_main_sequence():
    result = main_sequence("min_jerk", amplitudes=(5.0, 10.0, 20.0, 30.0), rate_hz=1000.0)
    assert result["intercept_ms"] < 20.0 and result["half_time_share"] < 0.51
