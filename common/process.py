"""Processes: the allocator and BLAS settings every RGS process starts with; what /proc says a process used;
the launcher's and the demo's child processes (start one, stop them all)."""

from __future__ import annotations

import ctypes
import logging
import os
import subprocess
import sys
import threading
from pathlib import Path

from common.errors import RgsError

log = logging.getLogger(__name__)

# glibc's mallopt parameters (malloc.h)
M_TRIM_THRESHOLD, M_MMAP_THRESHOLD = -1, -3
TRIM_THRESHOLD_BYTES = 8 << 20  # free memory an arena keeps at its top: a dozen 640×480 depth frames
MMAP_THRESHOLD_BYTES = 4 << 20  # blocks below this come from the heap, not a fresh mapping each
KEEP_FREED_MEMORY_ENV = "RGS_KEEP_FREED_MEMORY"


def keep_freed_memory() -> bool:
    """Let glibc's allocator keep freed memory for the next frame instead of returning it at once.

    By default glibc gives a freed block of a few hundred kB back to the kernel (a fresh mapping,
    or trimming the arena's top), so a process that passes 600 kB depth frames at 15 fps faults in
    thousands of zeroed pages a second: 1–2 % of a core in the kernel, for the copies alone. Fixed
    thresholds keep up to TRIM_THRESHOLD_BYTES per arena instead. Skipped where the user tuned the
    allocator (GLIBC_TUNABLES, MALLOC_*_), with ``RGS_KEEP_FREED_MEMORY=0`` (glibc's defaults, the
    baseline of ``rgs bench recorder``), or where the C library has no mallopt (not glibc).
    """
    if os.environ.get(KEEP_FREED_MEMORY_ENV) == "0":
        return False
    if "glibc.malloc" in os.environ.get("GLIBC_TUNABLES", "") or any(k.startswith("MALLOC_") for k in os.environ):
        return False
    try:
        mallopt = ctypes.CDLL(None).mallopt
    except (OSError, AttributeError):
        return False
    mallopt.argtypes, mallopt.restype = [ctypes.c_int, ctypes.c_int], ctypes.c_int
    kept = bool(mallopt(M_TRIM_THRESHOLD, TRIM_THRESHOLD_BYTES)) and bool(
        mallopt(M_MMAP_THRESHOLD, MMAP_THRESHOLD_BYTES)
    )
    log.debug("allocator keeps freed memory: %s", kept)
    return kept


BLAS_THREADS_ENV = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")


def configure_process() -> None:
    """What every RGS process sets before its work: the allocator, the BLAS threads."""
    keep_freed_memory()
    limit_blas_threads()


def limit_blas_threads() -> bool:
    """One BLAS thread per process (numpy's and scipy's OpenBLAS) unless the user chose a number.

    OpenBLAS starts a thread per core and after each call lets them spin on sched_yield for a
    while; the small products of RGS (poses, rays, 3-D points) gain nothing from them, and on 2
    cores each process's spinning thread takes the core the others need (perception's took about
    9 % of one). Set in the environment, which each OpenBLAS reads as it loads (and the children
    inherit), and at run time for one already loaded. Skipped where OPENBLAS_NUM_THREADS,
    OMP_NUM_THREADS or MKL_NUM_THREADS is set.
    """
    if any(os.environ.get(k) for k in BLAS_THREADS_ENV):
        return False
    os.environ["OPENBLAS_NUM_THREADS"] = "1"
    if "numpy" in sys.modules:
        from threadpoolctl import threadpool_limits

        threadpool_limits(limits=1, user_api="blas")
    return True


def _stat(pid: int) -> list[str] | None:
    """The fields of /proc/<pid>/stat after the command name (None where there is no such process)."""
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except (OSError, IndexError):
        return None


def cpu_seconds(pid: int) -> float | None:
    """CPU time (user + system) a process has used so far, from /proc (None where there is none)."""
    fields = _stat(pid)
    return None if fields is None else (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def minor_faults(pid: int) -> int | None:
    """Page faults a process has taken so far without reading from disk, from /proc."""
    fields = _stat(pid)
    return None if fields is None else int(fields[7])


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
