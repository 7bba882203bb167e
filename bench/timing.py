"""Timing helpers shared by the benchmarks.

Untimed warm-up calls first: the first calls at a new problem size pay for page faults and for
glibc raising its mmap threshold, which a pipeline calling the same code per object does not.
Calls of one method run back to back (as in a pipeline: rayon's and OpenMP's threads stay awake),
and each method's block starts after a pause, so that the OpenMP threads Open3D and small_gicp
leave spinning after their last call do not slow whatever is timed next on a 2-core machine.
"""

import statistics
import time


def timed(fn, repeats, warmup=2):
    """(last result, median wall time in ms) of `repeats` calls of fn() after `warmup` calls."""
    for _ in range(warmup):
        fn()
    out, ts = None, []
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn()
        ts.append((time.perf_counter() - t0) * 1e3)
    return out, statistics.median(ts)


def timed_each(fns, repeats, warmup=2, settle_s=0.3):
    """{name: (last result, median wall ms)} of dict `fns`: each timed as `timed` does, after a
    pause of `settle_s`."""
    out = {}
    for name, fn in fns.items():
        time.sleep(settle_s)
        out[name] = timed(fn, repeats, warmup)
    return out
