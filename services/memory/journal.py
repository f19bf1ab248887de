"""Append-only on-disk log of the memory, so a restarted memory service resumes its history.

File format: the header ``RGSJRNL1`` (magic and version), then records
``sync (4 bytes f5 52 47 1e) | length (uint32 BE) | crc32 (uint32 BE) | payload`` where the CRC
covers the length and the payload, and the payload is one message in the RGS wire codec
(msgpack, see ``common.codec``). A damaged record (bit flip, torn write, power cut) fails its
CRC and is skipped: the reader looks for the next sync marker and keeps every whole record
after it; the replay reports how many byte ranges it skipped and where. A file that is neither
this format nor the earlier one (frames without header or sync marker, still read) is refused,
never truncated. When the log is opened for writing after damage or in the earlier format, the
damaged file is kept beside it (``<name>.damaged``) and the log is rewritten with what was read.
The log is compacted (rewritten atomically with only what the buffer holds) every
``compact_every`` appends, so it stays small.
"""

from __future__ import annotations

import logging
import os
import shutil
import struct
import zlib
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path

from common.codec import decode, encode
from common.errors import ConfigError, DecodeError
from common.messages import Message

log = logging.getLogger(__name__)
MAGIC = b"RGSJRNL1"
SYNC = b"\xf5RG\x1e"
RECORD = struct.Struct(">4sII")  # sync, length, crc32(length + payload)
LEGACY = struct.Struct(">II")  # the earlier format: length, crc32(payload)
MAX_FRAME = 64 * 1024 * 1024


class JournalError(ConfigError):
    """A memory log path that is not a memory log (or cannot be read)."""


@dataclass
class Replay:
    """What a log held: its messages and the byte ranges that could not be read."""

    messages: list[Message] = field(default_factory=list)
    skipped: list[tuple[int, int]] = field(default_factory=list)  # (offset, bytes)
    legacy: bool = False
    exists: bool = False

    def describe(self, path: Path) -> str:
        ranges = ", ".join(f"{n} bytes at offset {o}" for o, n in self.skipped[:10])
        more = f" and {len(self.skipped) - 10} more" if len(self.skipped) > 10 else ""
        return (
            f"{path}: skipped {len(self.skipped)} damaged range(s) ({ranges}{more}); kept {len(self.messages)} records"
        )


def _crc(length: int, payload: bytes) -> int:
    return zlib.crc32(payload, zlib.crc32(struct.pack(">I", length)))


def frame(message: Message) -> bytes:
    payload = encode(message)
    return RECORD.pack(SYNC, len(payload), _crc(len(payload), payload)) + payload


def _decode(payload: bytes, path: Path) -> Message | None:
    try:
        return decode(payload, None, str(path))
    except DecodeError as exc:
        log.warning("%s: a record with a good checksum did not decode: %s", path, exc)
        return None


def _legacy_start(data: bytes) -> bool:
    """Whether ``data`` begins with a whole, decodable frame of the earlier format."""
    if len(data) < LEGACY.size:
        return False
    length, crc = LEGACY.unpack_from(data, 0)
    payload = data[LEGACY.size : LEGACY.size + length]
    if length > MAX_FRAME or len(payload) != length or zlib.crc32(payload) != crc:
        return False
    try:
        decode(payload, None, "journal")
    except DecodeError:
        return False
    return True


def _read_legacy(data: bytes, path: Path, out: Replay) -> None:
    pos = 0
    while pos + LEGACY.size <= len(data):
        length, crc = LEGACY.unpack_from(data, pos)
        start, end = pos + LEGACY.size, pos + LEGACY.size + length
        if length > MAX_FRAME or end > len(data) or zlib.crc32(data[start:end]) != crc:
            break  # the earlier format has no sync marker: nothing after a bad frame can be found
        message = _decode(data[start:end], path)
        if message is not None:
            out.messages.append(message)
        pos = end
    if pos < len(data):
        out.skipped.append((pos, len(data) - pos))


def _read_records(data: bytes, path: Path, out: Replay) -> None:
    pos = len(MAGIC)
    while pos < len(data):
        if data.startswith(SYNC, pos) and pos + RECORD.size <= len(data):
            _, length, crc = RECORD.unpack_from(data, pos)
            start, end = pos + RECORD.size, pos + RECORD.size + length
            if length <= MAX_FRAME and end <= len(data) and _crc(length, data[start:end]) == crc:
                message = _decode(data[start:end], path)
                if message is not None:
                    out.messages.append(message)
                else:
                    out.skipped.append((pos, end - pos))
                pos = end
                continue
        nxt = data.find(SYNC, pos + 1)  # resynchronise on the next record
        end = nxt if nxt != -1 else len(data)
        out.skipped.append((pos, end - pos))
        pos = end


def read_journal(path: str | Path) -> Replay:
    """Every readable record of the log at ``path`` (missing: empty); JournalError when the path
    is not a memory log."""
    path = Path(path)
    out = Replay()
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        return out
    except IsADirectoryError:
        raise JournalError(f"memory log {path} is a directory, not a log file") from None
    except OSError as exc:
        raise JournalError(f"memory log {path} cannot be read: {exc.strerror or exc}") from None
    out.exists = True
    if not data:
        return out
    if data.startswith(MAGIC):
        _read_records(data, path, out)
    elif _legacy_start(data):
        out.legacy = True
        _read_legacy(data, path, out)
    else:
        raise JournalError(f"{path} is not a memory log (no {MAGIC.decode()} header); refusing to use or overwrite it")
    if out.skipped:
        log.warning("%s", out.describe(path))
    return out


def read_frames(path: Path) -> tuple[list[Message], int]:
    """Messages of a log and how many damaged byte ranges were skipped."""
    replay = read_journal(path)
    return replay.messages, len(replay.skipped)


class Journal:
    """An append-only message log at ``path``."""

    def __init__(self, path: str | Path, compact_every: int = 200):
        self.path = Path(path)
        self.compact_every = compact_every
        self._appends = 0
        self._file = None
        self.replay = Replay()

    def load(self) -> list[Message]:
        """Read the log and open it for appending; a damaged or earlier-format log is kept as
        ``<name>.damaged`` and rewritten with the records read. Not a log: JournalError."""
        self.replay = read_journal(self.path)
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise JournalError(f"memory log folder {self.path.parent} cannot be made: {exc.strerror or exc}") from None
        if self.replay.skipped or self.replay.legacy or not self.replay.exists or self.path.stat().st_size == 0:
            if self.replay.skipped or self.replay.legacy:
                backup = self.path.with_name(self.path.name + ".damaged")
                shutil.copyfile(self.path, backup)
                log.warning("%s: kept the damaged log as %s and rewrote it", self.path, backup)
            self.compact(self.replay.messages)
        else:
            self._file = open(self.path, "ab")
        return self.replay.messages

    def append(self, message: Message) -> None:
        if self._file is None:
            self.load()
        self._file.write(frame(message))
        self._file.flush()
        self._appends += 1

    def due(self) -> bool:
        return self._appends >= self.compact_every

    def compact(self, messages: Iterable[Message]) -> None:
        """Rewrite the log with ``messages`` only (atomic replace)."""
        tmp = self.path.with_suffix(self.path.suffix + ".tmp")
        try:
            with open(tmp, "wb") as f:
                f.write(MAGIC)
                for message in messages:
                    f.write(frame(message))
                f.flush()
                os.fsync(f.fileno())
            if self._file is not None:
                self._file.close()
            os.replace(tmp, self.path)
        except OSError as exc:
            raise JournalError(f"memory log {self.path} cannot be written: {exc.strerror or exc}") from None
        self._file = open(self.path, "ab")
        self._appends = 0

    def close(self) -> None:
        if self._file is not None:
            self._file.close()
            self._file = None

    def __iter__(self) -> Iterator[Message]:
        return iter(read_journal(self.path).messages)
