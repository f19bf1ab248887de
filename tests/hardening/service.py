"""One real service process (``rgs run NAME``) on a real router, its log in a file, and a tester
node beside it: the common part of the hardening tests' process helpers."""

from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

from common.bus import open_node, wait_for_service
from common.config import BusConfig


class ServiceProcess:
    """``rgs run name --connect endpoint *flags`` logging to ``log_path``, and ``self.node``, a
    tester on the same router; ``up(timeout_s)`` waits for the service's liveliness token."""

    def __init__(self, name: str, endpoint: str, log_path: Path, flags: list[str], env: dict[str, str] | None = None):
        self.name = name
        self.log_path = log_path
        self._log = log_path.open("w")
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "services", "run", name, "--connect", endpoint, "--log-level", "INFO", *flags],
            stdout=self._log,
            stderr=subprocess.STDOUT,
            text=True,
            env=dict(os.environ, **(env or {})),
        )
        self._stack = open_node(BusConfig(connect=[endpoint]), "tester")
        self.node = self._stack.__enter__()

    def up(self, timeout_s: float) -> None:
        assert wait_for_service(self.node.session, self.node.keys, self.name, timeout_s=timeout_s), self.log()

    def wait_log(self, text: str, count: int = 1, timeout_s: float = 10.0) -> None:
        """Block until the log holds ``count`` lines with ``text``."""
        deadline = time.monotonic() + timeout_s
        while self.log().count(text) < count:
            assert time.monotonic() < deadline, self.log()[-3000:]
            time.sleep(0.02)

    def log(self) -> str:
        self._log.flush()
        return self.log_path.read_text()

    def close(self) -> str:
        """Stop the tester and the service (SIGTERM, then SIGKILL after 15 s); the whole log."""
        self._stack.__exit__(None, None, None)
        self.proc.terminate()
        try:
            self.proc.wait(timeout=15)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
        self._log.close()
        return self.log_path.read_text()
