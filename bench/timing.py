"""Timing helper shared by the benchmarks."""

import statistics
import time


def timed(fn, repeats):
    """(last result, median wall time in ms) of `repeats` calls of fn()."""
    out, ts = None, []
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn()
        ts.append((time.perf_counter() - t0) * 1e3)
    return out, statistics.median(ts)
