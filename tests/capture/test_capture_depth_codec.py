"""Depth on the wire: raw16 and lossless png16, decimation, and the receiver's resize back to colour."""

from __future__ import annotations

import numpy as np
import pytest

from common.errors import RejectedInput
from common.frames import decimate_depth, decode_depth, depth_at_color_size
from services.capture.base import RgbdFrame
from services.capture.core import depth_message


def _depth(h: int = 48, w: int = 64, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    depth = rng.integers(300, 9000, (h, w)).astype(np.uint16)
    depth[rng.random((h, w)) < 0.1] = 0  # holes, as a real sensor has
    return depth


def _frame(depth: np.ndarray) -> RgbdFrame:
    return RgbdFrame(3, 0.0, np.zeros((*depth.shape, 3), np.uint8), depth)


@pytest.mark.parametrize("encoding", ["raw16", "png16"])
def test_depth_round_trips_exactly(encoding):
    depth = _depth()
    message = depth_message(_frame(depth), 0, 0.001, encoding)
    assert message.encoding == encoding
    assert np.array_equal(decode_depth(message), depth)


def test_png16_is_smaller_than_raw_on_smooth_depth():
    yy, xx = np.mgrid[0:480, 0:640]
    depth = (1500 + 2 * yy + xx // 4).astype(np.uint16)  # a floor plane
    raw, png = (len(depth_message(_frame(depth), 0, 0.001, e).data) for e in ("raw16", "png16"))
    assert png < raw / 4


def test_decimation_takes_a_measured_value_of_each_block_and_ignores_holes():
    depth = np.array([[0, 0, 10, 20], [0, 7, 30, 40]], np.uint16)
    out = decimate_depth(depth, 2)
    assert out.tolist() == [[7, 20]]  # the only valid value; the lower median of 10, 20, 30, 40
    assert decimate_depth(np.zeros((4, 4), np.uint16), 2).tolist() == [[0, 0], [0, 0]]


def test_decimated_depth_comes_back_at_colour_size():
    depth = _depth(48, 64)
    message = depth_message(_frame(depth), 0, 0.001, "png16", decimation=2)
    assert (message.width, message.height) == (32, 24)
    full = depth_at_color_size(decode_depth(message), 64, 48)
    assert full.shape == (48, 64)
    assert np.array_equal(full[::2, ::2], decimate_depth(depth, 2))


def test_odd_sizes_keep_their_cut_border_invalid():
    depth = _depth(49, 65)
    small = decimate_depth(depth, 2)
    assert small.shape == (24, 32)
    full = depth_at_color_size(small, 65, 49)
    assert full.shape == (49, 65) and not full[48].any() and not full[:, 64].any()


@pytest.mark.parametrize("size", [(40, 30), (64, 47), (20, 24)])
def test_depth_of_any_other_size_is_refused(size):
    with pytest.raises(RejectedInput, match="not an integer decimation"):
        depth_at_color_size(_depth(24, 32), *size)


def test_corrupt_png16_is_refused_with_the_frame_index():
    message = depth_message(_frame(_depth()), 0, 0.001, "png16")
    bad = message.model_copy(update={"data": message.data[:40]})
    with pytest.raises(RejectedInput, match="depth frame 3"):
        decode_depth(bad)
    eight_bit = message.model_copy(update={"width": 32})
    with pytest.raises(RejectedInput, match="header says"):
        decode_depth(eight_bit)
