"""Benchmark timing: medians over repeats, after warm-up, with wall-clock time."""
from __future__ import annotations

import statistics
import time
from typing import Callable


def median_time(fn: Callable[[], object], repeats: int = 20, warmup: int = 3,
                clock: Callable[[], float] = time.perf_counter) -> float:
    """Median wall time of ``fn()`` in seconds (``clock()`` in s; tests pass a fake one)."""
    for _ in range(warmup):
        fn()
    times = []
    for _ in range(repeats):
        t0 = clock()
        fn()
        times.append(clock() - t0)
    return statistics.median(times)


def interleaved_medians(fns: dict[str, Callable[[], object]], repeats: int = 20, warmup: int = 3,
                        clock: Callable[[], float] = time.perf_counter) -> dict[str, float]:
    """Median wall times (s) of several functions timed round-robin, so machine noise hits all alike."""
    for fn in fns.values():
        for _ in range(warmup):
            fn()
    times: dict[str, list[float]] = {k: [] for k in fns}
    for _ in range(repeats):
        for k, fn in fns.items():
            t0 = clock()
            fn()
            times[k].append(clock() - t0)
    return {k: statistics.median(v) for k, v in times.items()}
