"""Timing helpers of the benchmarks: a row of results, a median wall time, and a ratio of two jobs
measured back to back (so that machine drift cancels). Every room's ``bench.py`` uses these."""

from __future__ import annotations

import statistics
import time
from dataclasses import dataclass
from typing import Callable


@dataclass
class Row:
    name: str
    value: float
    unit: str
    note: str = ""


def median_time(fn: Callable[[], object], repeats: int = 5, warmup: int = 1) -> float:
    """Median wall time of ``fn()`` in seconds over ``repeats`` calls after ``warmup`` calls."""
    for _ in range(warmup):
        fn()
    samples = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        samples.append(time.perf_counter() - t)
    return statistics.median(samples)


def paired_ratio(fn_a: Callable[[], object], fn_b: Callable[[], object], repeats: int = 5) -> tuple[float, float, float]:
    """Run A and B in turn ``repeats`` times; return (median A s, median B s, median of A/B pair ratios)."""
    fn_a()
    fn_b()
    ta, tb, ratios = [], [], []
    for _ in range(repeats):
        t = time.perf_counter()
        fn_a()
        a = time.perf_counter() - t
        t = time.perf_counter()
        fn_b()
        b = time.perf_counter() - t
        ta.append(a)
        tb.append(b)
        ratios.append(a / b)
    return statistics.median(ta), statistics.median(tb), statistics.median(ratios)
