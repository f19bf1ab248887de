"""Codec: every message round-trips; malformed payloads are rejected with a clear error."""

from __future__ import annotations

import msgpack
import pytest
from hypothesis import HealthCheck, given, settings

from common.codec import decode, encode, encoding_of
from common.errors import DecodeError
from common.messages import BY_KIND, MESSAGE_TYPES, ColorFrame, EyePose, GazeTarget, HeadPose, JointState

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
