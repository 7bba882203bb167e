"""Runs killed with SIGKILL at seeded random moments and run again end as an uninterrupted run does,
with no temporary file left (bench/bench_kill_trials.py runs more trials and commands)."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
from synthetic_bop import make_dataset


def _validate(data, out) -> list[str]:
    return [sys.executable, "-m", "binsight.cli.main", "validate", "--data", str(data), "--oracle-only", "--out",
            str(out), "--set", "validate.min_visib_fract=0.3"]


def _summary(out) -> dict:
    s = json.loads((out / "summary.json").read_text())
    s.pop("seconds")
    return s


def test_validate_killed_at_random_moments_and_rerun_gives_the_uninterrupted_report(tmp_path):
    data = make_dataset(tmp_path / "data", n_scenes=2, n_views=2, size=(320, 256), split="test", n_instances=3, seed=4)
    clean = tmp_path / "clean"
    t0 = time.time()
    subprocess.run(_validate(data, clean), check=True, capture_output=True)
    took = time.time() - t0
    rng = np.random.default_rng(46)
    for trial in range(3):
        out = tmp_path / f"killed{trial}"
        p = subprocess.Popen(_validate(data, out), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        time.sleep(rng.uniform(0.3, 1.0) * took)
        os.kill(p.pid, signal.SIGKILL)
        p.wait()
        subprocess.run(_validate(data, out), check=True, capture_output=True)
        assert _summary(out) == _summary(clean)
        assert sorted(q.name for q in out.iterdir()) == sorted(q.name for q in clean.iterdir())
        assert not [q for q in tmp_path.iterdir() if q.name.startswith(".")]  # no partial report left
