"""Codec: every message round-trips; malformed payloads are rejected with a clear error."""

from __future__ import annotations

import msgpack
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from common.codec import BIG_BYTES, decode, encode, encoding_of, pack_map, unpack
from common.errors import DecodeError
from common.messages import (
    BY_KIND,
    MESSAGE_TYPES,
    ColorFrame,
    DepthFrame,
    EyePose,
    GazeTarget,
    HeadPose,
    JointState,
    to_plain,
)

from .strategies import for_model


@pytest.mark.parametrize("cls", MESSAGE_TYPES, ids=lambda c: c.__name__)
def test_round_trip_every_message(cls):
    @settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
    @given(for_model(cls))
    def check(message):
        wire = encode(message)
        assert decode(wire, cls) == message
        top = msgpack.unpackb(wire, raw=False)
        assert top["kind"] == cls.model_fields["kind"].default
        assert top["schema"] == cls.SCHEMA

    check()


def test_binary_fields_travel_as_msgpack_bin():
    frame = ColorFrame(index=1, width=2, height=1, encoding="rgb8", data=bytes(range(6)))
    top = msgpack.unpackb(encode(frame), raw=False)
    assert isinstance(top["data"], bytes)


_SIZES = st.sampled_from([0, 1, 255, 256, BIG_BYTES - 1, BIG_BYTES, BIG_BYTES + 1, 65_535, 65_536, 614_400])
_VALUES = st.one_of(
    st.integers(-(2**63), 2**64 - 1),
    st.text(max_size=40),
    st.none(),
    st.lists(st.integers(0, 9), max_size=5),
    _SIZES.map(lambda n: bytes(i % 251 for i in range(n))),
)


@settings(max_examples=60, deadline=None)
@given(st.dictionaries(st.text(min_size=1, max_size=12), _VALUES, max_size=40))
def test_large_bytes_are_packed_exactly_as_msgpack_packs_them(plain):
    """The wire format does not change: an image copied once behind its bin header gives the
    same bytes as msgpack's own packing, for small and large maps and every bin size."""
    assert pack_map(plain) == msgpack.packb(plain, use_bin_type=True)


def test_a_full_depth_frame_encodes_to_the_same_bytes_and_back():
    data = bytes(i % 256 for i in range(640 * 480 * 2))
    frame = DepthFrame(index=3, width=640, height=480, depth_scale=0.001, data=data)
    wire = encode(frame)
    assert wire == msgpack.packb(to_plain(frame), use_bin_type=True)
    assert decode(wire, DepthFrame) == frame
    assert unpack(memoryview(wire))["data"] == data  # any bytes-like payload


def test_joint_state_names_its_shift_cycle_and_old_senders_still_decode():
    state = JointState(eye=EyePose(), head=HeadPose(), mode="shift", cycle=12)
    assert decode(encode(state), JointState).cycle == 12
    old = msgpack.unpackb(encode(state), raw=False)
    del old["cycle"]  # a sender from before the field
    assert decode(msgpack.packb(old, use_bin_type=True), JointState).cycle is None
    with pytest.raises(DecodeError, match="cycle"):
        decode(msgpack.packb({**old, "cycle": -1}, use_bin_type=True), JointState)


def test_encoding_names_codec_and_kind():
    assert encoding_of(GazeTarget) == "application/msgpack;rgs.GazeTarget/1"


def test_every_kind_registered():
    assert set(BY_KIND) == {c.model_fields["kind"].default for c in MESSAGE_TYPES}


@pytest.mark.parametrize(
    "payload, words",
    [
        (b"\xc1garbage", "not msgpack"),
        (msgpack.packb([1, 2, 3]), "not a map"),
        (msgpack.packb({"schema": 1}), "'kind'"),
        (msgpack.packb({"kind": "Nope", "schema": 1}), "unknown kind"),
        (msgpack.packb({"kind": "JointState", "eye": {}, "head": {}}), "'schema'"),
        (msgpack.packb({"kind": "JointState", "schema": 99, "eye": {}, "head": {}}), "schema"),
        (msgpack.packb({"kind": "JointState", "schema": 1, "eye": {"yaw": "x"}, "head": {}}), "eye.yaw"),
        (msgpack.packb({"kind": "JointState", "schema": 1, "eye": {"yaw": float("nan")}, "head": {}}), "eye.yaw"),
        (msgpack.packb({"kind": "JointState", "schema": 1, "eye": {}, "head": {}, "extra": 1}), "extra"),
    ],
)
def test_malformed_payloads_rejected_clearly(payload, words):
    with pytest.raises(DecodeError) as info:
        decode(payload, key="rgs/head/joint/state")
    assert words in str(info.value)
    assert "rgs/head/joint/state" in str(info.value)


def test_wrong_kind_for_topic_rejected():
    wire = encode(JointState(eye=EyePose(), head=HeadPose()))
    with pytest.raises(DecodeError, match="expected GazeTarget"):
        decode(wire, GazeTarget)
