"""binsight.render.heap: with the fixed mmap threshold a freed image no longer sends later images into the
fragmenting heap (glibc; the check runs in fresh processes, the setting is process-wide)."""

from __future__ import annotations

import platform
import subprocess
import sys

PROBE = """
import sys
import numpy as np
if sys.argv[1] == "fixed":
    from binsight.render.heap import fix_mmap_threshold
    assert fix_mmap_threshold()
big = np.ones(2_600_000 // 8)  # a float64 640x512 depth image: mmapped at glibc's start threshold
del big                         # freeing it raises the dynamic threshold to its size
img = np.ones(1_000_000 // 8)   # the next RGB-sized image
ptr = img.ctypes.data
for line in open("/proc/self/maps"):
    if line.rstrip().endswith("[heap]"):
        lo, hi = (int(x, 16) for x in line.split()[0].split("-"))
        print("heap" if lo <= ptr < hi else "own mapping")
        break
else:
    print("own mapping")
"""


def _where(mode: str) -> str:
    r = subprocess.run([sys.executable, "-c", PROBE, mode], capture_output=True, text=True, check=True)
    return r.stdout.strip()


def test_fixed_threshold_keeps_images_out_of_the_heap_after_a_larger_one_was_freed():
    if platform.libc_ver()[0] != "glibc":
        # Elsewhere the setting does not exist: the call must say so rather than pretend.
        probe = "from binsight.render.heap import fix_mmap_threshold as f; print(f())"
        r = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, check=True)
        assert r.stdout.strip() == "False"
        return
    assert _where("default") == "heap"  # the fragmentation the setting prevents
    assert _where("fixed") == "own mapping"
