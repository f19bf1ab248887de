"""``rgs`` commands, each in a fresh process forked from one that has already imported the CLI and
torch: the same ``main`` and exit status as ``python -m services``, without paying the imports
once per command."""

from __future__ import annotations

import multiprocessing
import os
import subprocess
import sys
import tempfile
from concurrent.futures import Future, ProcessPoolExecutor


def _run(argv: list[str]) -> subprocess.CompletedProcess:
    """``main(argv)`` with this process's stdout and stderr (file descriptors too) caught."""
    from services.cli import main

    caught = [tempfile.TemporaryFile(), tempfile.TemporaryFile()]
    for fd, f in zip((1, 2), caught):
        os.dup2(f.fileno(), fd)
    sys.stdout = open(1, "w", closefd=False)  # the process ends with the command
    sys.stderr = open(2, "w", closefd=False)
    try:
        code = main(argv)
    except SystemExit as e:  # argparse's errors
        code = e.code if isinstance(e.code, int) else (0 if e.code is None else 1)
    sys.stdout.flush()
    sys.stderr.flush()
    texts = []
    for f in caught:
        f.seek(0)
        texts.append(f.read().decode(errors="replace"))
    return subprocess.CompletedProcess(argv, code, texts[0], texts[1])


class CliProcesses:
    """A pool that runs each submitted command in a process of its own."""

    def __init__(self, workers: int = 2, preload: tuple[str, ...] = ("torch", "services.cli")):
        context = multiprocessing.get_context("forkserver")
        context.set_forkserver_preload(list(preload))
        self._pool = ProcessPoolExecutor(workers, mp_context=context, max_tasks_per_child=1)

    def submit(self, *args: str) -> Future:
        return self._pool.submit(_run, list(args))

    def run(self, *args: str, timeout_s: float = 120.0) -> subprocess.CompletedProcess:
        return self.submit(*args).result(timeout=timeout_s)

    def close(self) -> None:
        self._pool.shutdown(wait=True, cancel_futures=True)
