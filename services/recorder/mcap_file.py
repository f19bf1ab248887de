"""Reading an RGS MCAP file back (the ``mcap`` reader): its channels and its raw RGS samples."""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from common.errors import ConfigError
from services.recorder.channels import is_raw_channel


@dataclass(frozen=True)
class RawSample:
    """One recorded bus sample: its key, when the recorder got it (ns) and its wire bytes."""

    key: str
    log_time_ns: int
    payload: bytes


def _reader(handle: Any, path: Path) -> Any:
    from mcap.exceptions import McapError
    from mcap.reader import make_reader

    try:
        return make_reader(handle)
    except (McapError, ValueError, OSError) as exc:
        raise ConfigError(f"{path} is not a readable MCAP file: {exc}") from None


def channels(path: str | Path) -> list[dict[str, Any]]:
    """Every channel of the file: topic, message encoding, schema name and encoding, message count."""
    from mcap.exceptions import McapError

    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"{path}: no such MCAP file")
    with path.open("rb") as f:
        try:
            summary = _reader(f, path).get_summary()
        except (McapError, ValueError) as exc:
            raise ConfigError(f"{path} is not a readable MCAP file: {exc}") from None
    if summary is None:
        raise ConfigError(f"{path} has no summary section (was the recording closed?)")
    counts = summary.statistics.channel_message_counts if summary.statistics else {}
    out = []
    for cid, ch in sorted(summary.channels.items()):
        schema = summary.schemas.get(ch.schema_id)
        out.append(
            {
                "topic": ch.topic,
                "message_encoding": ch.message_encoding,
                "schema": schema.name if schema else "",
                "schema_encoding": schema.encoding if schema else "",
                "messages": int(counts.get(cid, 0)),
            }
        )
    return out


def robot_of(path: str | Path) -> str | None:
    """The robot whose keys (``rgs/<robot>/...``) the recording holds; None when it holds none."""
    for channel in channels(path):
        parts = channel["topic"].split("/")
        if len(parts) > 2 and parts[0] == "rgs":
            return parts[1]
    return None


def raw_samples(path: str | Path, keys: set[str] | None = None) -> Iterator[RawSample]:
    """The raw RGS samples of the file in log-time order (only ``keys`` when given)."""
    from mcap.exceptions import McapError

    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"{path}: no such MCAP file")
    with path.open("rb") as f:
        reader = _reader(f, path)
        try:
            for _schema, channel, message in reader.iter_messages(log_time_order=True):
                if not is_raw_channel(channel.message_encoding):
                    continue
                if keys is not None and channel.topic not in keys:
                    continue
                yield RawSample(channel.topic, int(message.log_time), bytes(message.data))
        except (McapError, ValueError) as exc:
            raise ConfigError(f"{path}: damaged MCAP data ({exc})") from None


def messages(path: str | Path, keys: set[str] | None = None) -> Iterator[tuple[RawSample, Any]]:
    """``raw_samples`` decoded into RGS messages (an undecodable one raises DecodeError)."""
    from common.codec import decode

    for sample in raw_samples(path, keys):
        yield sample, decode(sample.payload, None, sample.key)
