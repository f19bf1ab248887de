"""What every RGS process sets as it starts (common.process): the allocator, the BLAS threads."""

from __future__ import annotations

import json
import os
import platform
import subprocess
import sys

import pytest

glibc = pytest.mark.skipif(platform.libc_ver()[0] != "glibc", reason="mallopt is glibc's")

# three 600 kB frames alive at once, freed, again, on a thread of its own (an arena of its own):
# the page faults that took, and whether the setting was applied
CHURN = """
import json, resource, threading
from common.process import keep_freed_memory
kept = keep_freed_memory()
def churn(n):
    for _ in range(n):
        frames = [b"\\x01" * 600_000 for _ in range(3)]
        del frames
def faults(n):
    before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
    thread = threading.Thread(target=churn, args=(n,))
    thread.start()
    thread.join()
    return resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before
faults(5)
print(json.dumps({"kept": kept, "faults": faults(100)}))
"""


def _run(code: str, **env: str) -> dict:
    """The JSON ``code`` prints last, run in a fresh interpreter with ``env`` over an environment
    cleared of every allocator and BLAS setting."""
    tuned = ("MALLOC_", "GLIBC_TUNABLES", "OPENBLAS_", "OMP_", "MKL_")
    environ = {k: v for k, v in os.environ.items() if not k.startswith(tuned)}
    out = subprocess.run(
        [sys.executable, "-c", code], env={**environ, **env}, capture_output=True, text=True, check=True
    )
    return json.loads(out.stdout.splitlines()[-1])


def _churn(**env: str) -> dict:
    return _run(CHURN, **env)


@glibc
def test_frames_reuse_freed_memory_instead_of_faulting_in_fresh_pages():
    kept, default = _churn(), _churn(RGS_KEEP_FREED_MEMORY="0")
    assert kept["kept"] and not default["kept"]
    # glibc's defaults give each frame's pages back and fault them in again (about 440 per round)
    assert kept["faults"] < 0.05 * default["faults"], (kept, default)


@glibc
def test_an_allocator_the_user_tuned_is_left_alone():
    assert not _churn(GLIBC_TUNABLES="glibc.malloc.trim_threshold=131072")["kept"]
    assert not _churn(MALLOC_ARENA_MAX="2")["kept"]


# the BLAS threads of every OpenBLAS loaded, numpy imported before or after the setting
BLAS = """
import json, sys
if {numpy_first}:
    import numpy
from common.process import limit_blas_threads
applied = limit_blas_threads()
import numpy, scipy.linalg, threadpoolctl
print(json.dumps({{"applied": applied, "threads": [i["num_threads"] for i in threadpoolctl.threadpool_info()
                                                  if i["user_api"] == "blas"]}}))
"""


@pytest.mark.parametrize("numpy_first", [False, True])
def test_every_blas_library_runs_one_thread(numpy_first):
    got = _run(BLAS.format(numpy_first=numpy_first))
    assert got["applied"] and got["threads"] and set(got["threads"]) == {1}, got


def test_blas_threads_the_user_chose_are_kept():
    got = _run(BLAS.format(numpy_first=False), OPENBLAS_NUM_THREADS="2")
    assert not got["applied"] and set(got["threads"]) == {2}, got
