"""Timing helper shared by the benchmark scripts (run as ``python benchmarks/bench_*.py``, so this
folder is on ``sys.path``)."""
from __future__ import annotations

import time
from typing import Callable


def best(f: Callable[[], object], n: int = 3) -> float:
    """The shortest of ``n`` wall-clock runs of ``f()`` [s] (the least disturbed by a shared machine)."""
    ts = []
    for _ in range(n):
        t = time.perf_counter()
        f()
        ts.append(time.perf_counter() - t)
    return min(ts)
