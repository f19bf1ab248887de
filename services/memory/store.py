"""The memory service's logic without Zenoh: a MemoryBuffer kept on disk by a Journal."""

from __future__ import annotations

import logging
import threading
from pathlib import Path

from common.history import MemoryBuffer
from common.messages import GazeTarget, InteractionHistory, Message, SceneObservation
from services.memory.journal import Journal
from services.memory.settings import Settings as MemorySettings

log = logging.getLogger(__name__)


class MemoryStore:
    """Thread-safe buffer + journal: what the memory node calls from Zenoh callbacks."""

    def __init__(self, settings: MemorySettings | None = None):
        self.settings = settings or MemorySettings()
        self.buffer = MemoryBuffer(self.settings.k)
        self.journal = Journal(self.settings.log_path, self.settings.compact_every) if self.settings.log_path else None
        self._lock = threading.Lock()
        self.resumed = 0
        if self.journal is not None:
            self._resume()

    def _resume(self) -> None:
        for message in self.journal.load():
            if isinstance(message, (SceneObservation, GazeTarget)) and self.buffer.add(message):
                self.resumed += 1
        if self.resumed:
            log.info("resumed %d records from %s (last cycle %s)", self.resumed, self.journal.path, self.buffer.newest)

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


def dump_log(path: str | Path) -> list[Message]:
    """All messages of a memory log (a corrupt tail is reported and ignored)."""
    return list(Journal(path))
