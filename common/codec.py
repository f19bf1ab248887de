"""The one codec of RGS: msgpack maps that carry ``kind`` and ``schema`` at top level.

A foreign client needs only a msgpack library: unpack, read ``kind``, and the JSON Schema
exported by ``rgs schema`` tells the rest. The Zenoh encoding of every sample is
``application/msgpack;rgs.<Kind>/<schema>``.
"""

from __future__ import annotations

import struct
from typing import Any, TypeVar

import msgpack
import pydantic

from common.errors import DecodeError, describe_validation
from common.messages import BY_KIND, Message, kind_of, to_plain

M = TypeVar("M", bound=Message)
MIME = "application/msgpack"


# A bytes field this large is written into the wire bytes once, behind its msgpack bin header,
# instead of being copied into msgpack's buffer and out again (an image is copied once, not twice).
BIG_BYTES = 128 * 1024


def encode(message: Message) -> bytes:
    """Serialise a message to its wire bytes (the same bytes ``msgpack.packb`` gives)."""
    return pack_map(to_plain(message))


def pack_map(plain: dict[str, Any]) -> bytes:
    """``msgpack.packb(plain, use_bin_type=True)``, with each large top-level bytes value copied once."""
    if not any(isinstance(v, bytes) and len(v) >= BIG_BYTES for v in plain.values()):
        data: bytes = msgpack.packb(plain, use_bin_type=True)
        return data
    parts: list[bytes] = [_map_header(len(plain))]
    run: dict[str, Any] = {}  # small items in a row, packed in one call without their map header
    for key, value in plain.items():
        if isinstance(value, bytes) and len(value) >= BIG_BYTES:
            if run:
                parts.append(msgpack.packb(run, use_bin_type=True)[len(_map_header(len(run))) :])
                run = {}
            parts += (msgpack.packb(key, use_bin_type=True), _bin_header(len(value)), value)
        else:
            run[key] = value
    if run:
        parts.append(msgpack.packb(run, use_bin_type=True)[len(_map_header(len(run))) :])
    return b"".join(parts)


def _map_header(size: int) -> bytes:
    """The msgpack fixmap / map 16 / map 32 header of ``size`` entries."""
    if size <= 15:
        return bytes([0x80 | size])
    if size <= 0xFFFF:
        return struct.pack(">BH", 0xDE, size)
    return struct.pack(">BI", 0xDF, size)


def _bin_header(size: int) -> bytes:
    """The msgpack bin 16 / bin 32 header of ``size`` bytes (``size`` >= BIG_BYTES > 255)."""
    if size <= 0xFFFF:
        return struct.pack(">BH", 0xC5, size)
    if size <= 0xFFFFFFFF:
        return struct.pack(">BI", 0xC6, size)
    raise ValueError(f"bytes of {size} are too long for msgpack")


def encoding_of(message: Message | type[Message]) -> str:
    """The Zenoh encoding string naming codec, kind and schema version."""
    cls = message if isinstance(message, type) else type(message)
    return f"{MIME};rgs.{kind_of(cls)}/{cls.SCHEMA}"


def unpack(payload: bytes | bytearray | memoryview) -> dict[str, Any]:
    """Unpack a payload to its top-level map, or raise DecodeError."""
    try:
        data = msgpack.unpackb(payload, raw=False, strict_map_key=True)  # any bytes-like, not copied
    except Exception as exc:  # msgpack raises several unrelated types
        raise DecodeError(f"not msgpack ({type(exc).__name__}: {exc})") from None
    if not isinstance(data, dict):
        raise DecodeError(f"payload is a msgpack {type(data).__name__}, not a map")
    return data


def from_plain(data: dict[str, Any], expected: type[M] | None = None, key: str | None = None) -> M:
    """Validate an unpacked map as the message its ``kind`` names (and ``expected``, if given)."""
    kind = data.get("kind")
    if not isinstance(kind, str):
        raise DecodeError("map has no string field 'kind'", key)
    cls = BY_KIND.get(kind)
    if cls is None:
        raise DecodeError(f"unknown kind {kind!r}", key)
    if expected is not None and cls is not expected:
        raise DecodeError(f"expected {kind_of(expected)}, got {kind}", key)
    if "schema" not in data:
        raise DecodeError(f"{kind} has no field 'schema'", key)
    try:
        return cls.model_validate(data)  # type: ignore[return-value]
    except pydantic.ValidationError as exc:
        raise DecodeError(f"invalid {kind}: {describe_validation(exc, limit=5)}", key) from None


def decode(payload: bytes | bytearray | memoryview, expected: type[M] | None = None, key: str | None = None) -> M:
    """Decode wire bytes to a validated message; raise DecodeError naming what is wrong."""
    try:
        data = unpack(payload)
    except DecodeError as exc:
        raise DecodeError(str(exc), key) from None
    return from_plain(data, expected, key)
