"""The generating process's heap over long runs.

glibc raises its mmap threshold each time a large block (an image) is freed, up to 32 MiB, so later
images come from the heap instead of their own mappings and the heap fragments: over 30 default-preset
scenes the process grew from 160 to 196 MB (peaks 217) although it holds nothing from scene to scene.
A fixed threshold keeps every image in its own mapping, returned when freed: 146 -> 153 MB over 30
scenes (bench/bench_generate.py, idle machine), for 0.09 CPU-s more per view (0.33 -> 0.42 in the
parent: fresh pages for each image). It is a process-wide allocator setting, so only the
`binsight generate` command and its benchmark make it; library callers (the demo, which trains in the
same process afterwards) keep glibc's default.
"""

from __future__ import annotations

import ctypes
import ctypes.util

M_MMAP_THRESHOLD = -3  # glibc's mallopt parameter number (malloc.h)


def fix_mmap_threshold(nbytes: int = 128 * 1024) -> bool:
    """Blocks of `nbytes` or more get their own mapping from now on. False where libc is not glibc."""
    name = ctypes.util.find_library("c")
    if name is None:
        return False
    try:
        mallopt = ctypes.CDLL(name).mallopt
    except (OSError, AttributeError):
        return False
    return bool(mallopt(M_MMAP_THRESHOLD, nbytes))
