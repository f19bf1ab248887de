"""Append-only on-disk log of the memory, so a restarted memory service resumes its history.

File format: a sequence of frames ``length (uint32 BE) | crc32 (uint32 BE) | payload`` where
the payload is one message in the RGS wire codec (msgpack, see ``common.codec``). A torn or
corrupt tail (power cut, crash mid-write) is detected by length or CRC, reported, and cut off
when the log is opened for writing; frames before it are kept. The log is compacted (rewritten
atomically with only what the buffer holds) every ``compact_every`` appends, so it stays small.
"""

from __future__ import annotations

import logging
import os
import struct
import zlib
from collections.abc import Iterable, Iterator
from pathlib import Path

from common.codec import decode, encode
from common.errors import DecodeError
from common.messages import Message

log = logging.getLogger(__name__)
HEADER = struct.Struct(">II")
MAX_FRAME = 64 * 1024 * 1024


def read_frames(path: Path) -> tuple[list[Message], int]:
    """Messages of a log and the byte offset after the last good frame."""
    messages: list[Message] = []
    good = 0
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        return messages, 0
    while good + HEADER.size <= len(data):
        length, crc = HEADER.unpack_from(data, good)
        start, end = good + HEADER.size, good + HEADER.size + length
        if length > MAX_FRAME or end > len(data) or zlib.crc32(data[start:end]) != crc:
            break
        try:
            messages.append(decode(data[start:end], None, str(path)))
        except DecodeError as exc:
            log.warning("skipped an undecodable frame in %s: %s", path, exc)
        good = end
    if good < len(data):
        log.warning("%s: ignored a corrupt or torn tail of %d bytes after offset %d", path, len(data) - good, good)
    return messages, good


def frame(message: Message) -> bytes:
    payload = encode(message)
    return HEADER.pack(len(payload), zlib.crc32(payload)) + payload


class Journal:
    """An append-only message log at ``path``."""

    def __init__(self, path: str | Path, compact_every: int = 200):
        self.path = Path(path)
        self.compact_every = compact_every
        self._appends = 0
        self._file = None

    def load(self) -> list[Message]:
        """Read the log (cutting a corrupt tail off) and open it for appending."""
        self.path.parent.mkdir(parents=True, exist_ok=True)
        messages, good = read_frames(self.path)
        if self.path.exists() and self.path.stat().st_size != good:
            with open(self.path, "r+b") as f:
                f.truncate(good)
        self._file = open(self.path, "ab")
        return messages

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
        with open(tmp, "wb") as f:
            for message in messages:
                f.write(frame(message))
            f.flush()
            os.fsync(f.fileno())
        if self._file is not None:
            self._file.close()
        os.replace(tmp, self.path)
        self._file = open(self.path, "ab")
        self._appends = 0

    def close(self) -> None:
        if self._file is not None:
            self._file.close()
            self._file = None

    def __iter__(self) -> Iterator[Message]:
        return iter(read_frames(self.path)[0])
