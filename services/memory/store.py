"""The memory service's logic without Zenoh: a MemoryBuffer kept on disk by a Journal."""

from __future__ import annotations

import logging
import threading
from pathlib import Path

from common.history import MemoryBuffer
from common.messages import GazeTarget, InteractionHistory, Message, SceneObservation
from services.memory.journal import Journal, JournalError, Replay, read_journal
from services.memory.settings import Settings

log = logging.getLogger(__name__)


class MemoryStore:
    """Thread-safe buffer + journal: what the memory node calls from Zenoh callbacks."""

    def __init__(self, settings: Settings | None = None):
        self.settings = settings or Settings()
        self.buffer = self._new_buffer()
        self.journal = Journal(self.settings.log_path, self.settings.compact_every) if self.settings.log_path else None
        self._lock = threading.Lock()
        self.resumed = 0
        self.outliers = 0  # journal records left out on resume: cycles far from the rest, stamps from the future
        if self.journal is not None:
            self._resume()

    def _new_buffer(self) -> MemoryBuffer:
        s = self.settings
        return MemoryBuffer(
            s.k,
            max_cycle_jump=s.max_cycle_jump,
            min_cycle_s=s.min_cycle_s,
            max_ahead_s=s.max_stamp_ahead_s,
            max_behind_s=s.max_stamp_behind_s,
        )

    def _resume(self) -> None:
        records = [m for m in self.journal.load() if isinstance(m, (SceneObservation, GazeTarget))]
        kept = plausible_records(records, self.buffer)
        self.outliers = len(records) - len(kept)
        if self.outliers:
            log.warning(
                "%s: left out %d of %d records whose cycles lie far from the rest or whose stamps are in the future",
                self.journal.path,
                self.outliers,
                len(records),
            )
        for message in kept:
            if self.buffer.add(message):
                self.resumed += 1
        if self.resumed:
            log.info("resumed %d records from %s (last cycle %s)", self.resumed, self.journal.path, self.buffer.newest)
        if self.outliers or self.journal.replay.skipped:
            self.journal.compact(self._for_log(m) for m in self.buffer.records())

    def add(self, message: Message) -> bool:
        """Store a scene or target; append it to the log when the buffer took it."""
        with self._lock:
            if not self.buffer.add(message):
                return False
            if self.journal is not None:
                self.journal.append(self._for_log(message))
                if self.journal.due():
                    self.journal.compact(self._for_log(m) for m in self.buffer.records())
            return True

    def _for_log(self, message: Message) -> Message:
        if isinstance(message, SceneObservation) and not self.settings.log_images and message.image is not None:
            return message.model_copy(update={"image": None})
        return message

    def history(self, before: int | None = None, images: bool = False) -> InteractionHistory:
        with self._lock:
            return self.buffer.history(before, images)

    def close(self) -> None:
        with self._lock:
            if self.journal is not None:
                self.journal.close()


def plausible_records(records: list[Message], buffer: MemoryBuffer) -> list[Message]:
    """The records of a journal that belong together, in their order: stamps not ahead of the
    clock, and the largest group of cycles without a gap wider than the buffer's cycle jump
    (ties: the lower cycles), so an outlier anywhere in the log (first, middle or last) is left
    out instead of pushing the rest out of the window."""
    limit = buffer.clock_ns() + buffer.max_ahead_s * 1e9 if buffer.max_ahead_s is not None else None
    timely = [m for m in records if limit is None or m.stamp_ns <= limit]
    cycles = sorted({m.cycle for m in timely})
    if not cycles:
        return []
    groups: list[list[int]] = [[cycles[0]]]
    for c in cycles[1:]:
        if c - groups[-1][-1] > buffer.max_cycle_jump:
            groups.append([])
        groups[-1].append(c)
    count = {c: 0 for c in cycles}
    for m in timely:
        count[m.cycle] += 1
    best = max(groups, key=lambda g: (sum(count[c] for c in g), -g[0]))
    lo, hi = best[0], best[-1]
    return [m for m in timely if lo <= m.cycle <= hi]


def parse_query(parameters: str) -> tuple[int | None, bool]:
    """``before`` (int) and ``images`` (bool) from a selector's parameters (``images=1;before=12``)."""
    before: int | None = None
    images = False
    for part in str(parameters).replace("&", ";").split(";"):
        name, _, value = part.partition("=")
        name = name.strip()
        if name == "images":
            images = value.strip().lower() not in ("0", "false", "no", "") if value else True
        elif name == "before" and value.strip().lstrip("-").isdigit():
            before = int(value)
    return before, images


def dump_log(path: str | Path) -> Replay:
    """Every readable record of a memory log and what was skipped; JournalError (one line) when
    the path is missing, a directory or not a memory log."""
    p = Path(path)
    if not p.exists():
        raise JournalError(f"memory log {p} does not exist")
    return read_journal(p)
