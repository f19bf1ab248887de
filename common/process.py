"""Child processes of the launcher and the demo: start one, stop them all."""

from __future__ import annotations

import subprocess
import sys
import threading

from common.errors import RgsError


def start_child(cmd: list[str], wait_for: str | None) -> subprocess.Popen[str]:
    """Start a child; with ``wait_for``, block until its first stdout line has that text."""
    if wait_for is None:
        return subprocess.Popen(cmd, text=True)  # inherits stdout; text only types it
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, text=True)
    stdout = proc.stdout
    if stdout is None:  # never with stdout=PIPE; narrows the type
        raise RgsError(f"{cmd[3]}: no stdout pipe")
    first = stdout.readline()
    sys.stdout.write(first)
    threading.Thread(target=lambda: [sys.stdout.write(line) for line in stdout], daemon=True).start()
    if wait_for not in first:
        raise RgsError(f"{cmd[3]} did not start: {first.strip() or 'no output'}")
    return proc


def stop_all(procs: dict[str, subprocess.Popen[str]]) -> None:
    """SIGTERM every child (last started first), then wait; kill what does not stop in 10 s."""
    for proc in reversed(list(procs.values())):
        if proc.poll() is None:
            proc.terminate()
    for proc in procs.values():
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
