"""The simulator's end of a pseudo-terminal, an optional stable symlink to it, and a wake-up pipe."""

from __future__ import annotations

import os
import select
import tty
from pathlib import Path


class PtyPort:
    """A raw-mode pty: the simulator serves the master end, a client opens ``path`` (or ``link``).

    ``link`` (optional) is a symlink kept pointing at the current pty, like a udev
    ``/dev/serial/by-id`` name. ``wake`` ends a ``wait_readable`` blocked in another thread.
    """

    def __init__(self, link: str | os.PathLike | None = None):
        self.link = Path(link) if link else None
        self.path = ""
        self._master = self._slave = -1
        self._wake_r = self._wake_w = -1

    def open(self) -> str:
        self._master, self._slave = os.openpty()
        tty.setraw(self._slave)  # no echo, no CR/LF or control-character translation
        self.path = os.ttyname(self._slave)
        self._wake_r, self._wake_w = os.pipe()
        if self.link:
            tmp = self.link.with_name(self.link.name + ".tmp")
            tmp.unlink(missing_ok=True)
            os.symlink(self.path, tmp)
            os.replace(tmp, self.link)
        return self.path

    def wait_readable(self) -> bool:
        """Block until the client has written (True) or ``wake`` was called (False)."""
        ready, _, _ = select.select([self._master, self._wake_r], [], [])
        return self._wake_r not in ready

    def read(self) -> bytes:
        return os.read(self._master, 4096)

    def write(self, data: bytes) -> None:
        """Write all of ``data``; once the pty is closed the rest is dropped."""
        while data:
            try:
                n = os.write(self._master, data)
            except OSError:
                return
            data = data[n:]

    def wake(self) -> None:
        os.write(self._wake_w, b"x")

    def close(self) -> None:
        for fd in (self._master, self._slave, self._wake_r, self._wake_w):
            try:
                os.close(fd)
            except OSError:
                pass
