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


def percentiles(values: list[float]) -> dict[str, float | int | None]:
    """n, p50, p95 and max of latencies (rounded to 0.1; None where there are none)."""
    if not values:
        return {"n": 0, "p50": None, "p95": None, "max": None}
    a = np.asarray(values, dtype=np.float64)
    return {
        "n": len(values),
        "p50": round(float(np.percentile(a, 50)), 1),
        "p95": round(float(np.percentile(a, 95)), 1),
        "max": round(float(a.max()), 1),
    }
