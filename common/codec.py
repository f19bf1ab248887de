"""The one codec of RGS: msgpack maps that carry ``kind`` and ``schema`` at top level.

A foreign client needs only a msgpack library: unpack, read ``kind``, and the JSON Schema
exported by ``rgs schema`` tells the rest. The Zenoh encoding of every sample is
``application/msgpack;rgs.<Kind>/<schema>``.
"""

from __future__ import annotations

from typing import Any, TypeVar

import msgpack
import pydantic

from common.errors import DecodeError, describe_validation
from common.messages import BY_KIND, Message, kind_of, to_plain

M = TypeVar("M", bound=Message)
MIME = "application/msgpack"


def encode(message: Message) -> bytes:
    """Serialise a message to its wire bytes."""
    data: bytes = msgpack.packb(to_plain(message), use_bin_type=True)
    return data


def encoding_of(message: Message | type[Message]) -> str:
    """The Zenoh encoding string naming codec, kind and schema version."""
    cls = message if isinstance(message, type) else type(message)
    return f"{MIME};rgs.{kind_of(cls)}/{cls.SCHEMA}"


def unpack(payload: bytes | bytearray | memoryview) -> dict[str, Any]:
    """Unpack a payload to its top-level map, or raise DecodeError."""
    try:
        data = msgpack.unpackb(bytes(payload), raw=False, strict_map_key=True)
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
