"""The allocator setting every RGS process starts with (common.process.keep_freed_memory)."""

from __future__ import annotations

import json
import os
import platform
import subprocess
import sys

import pytest

pytestmark = pytest.mark.skipif(platform.libc_ver()[0] != "glibc", reason="mallopt is glibc's")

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


def _churn(**env: str) -> dict:
    environ = {k: v for k, v in os.environ.items() if not k.startswith("MALLOC_") and k != "GLIBC_TUNABLES"}
    out = subprocess.run(
        [sys.executable, "-c", CHURN], env={**environ, **env}, capture_output=True, text=True, check=True
    )
    return json.loads(out.stdout)


def test_frames_reuse_freed_memory_instead_of_faulting_in_fresh_pages():
    kept, default = _churn(), _churn(RGS_KEEP_FREED_MEMORY="0")
    assert kept["kept"] and not default["kept"]
    # glibc's defaults give each frame's pages back and fault them in again (about 440 per round)
    assert kept["faults"] < 0.05 * default["faults"], (kept, default)


def test_an_allocator_the_user_tuned_is_left_alone():
    assert not _churn(GLIBC_TUNABLES="glibc.malloc.trim_threshold=131072")["kept"]
    assert not _churn(MALLOC_ARENA_MAX="2")["kept"]
