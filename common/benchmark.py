"""Timing for the ``rgs bench`` commands: call a function repeatedly, report median and p99."""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import numpy as np


def summary(ms: list[float]) -> dict[str, float]:
    """Median and p99 of times in milliseconds, and how many."""
    return {"median_ms": round(float(np.median(ms)), 3), "p99_ms": round(float(np.percentile(ms, 99)), 3), "n": len(ms)}


def timed(fn: Callable[[], Any], n: int) -> dict[str, float]:
    """``fn`` called ``n`` times: median and p99 wall time in milliseconds, and ``n``."""
    ms = []
    for _ in range(n):
        t = time.perf_counter()
        fn()
        ms.append((time.perf_counter() - t) * 1000)
    return summary(ms)
