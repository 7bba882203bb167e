"""Fuzzing of rust_core's entry points (issue 46): each libFuzzer target in rust_core/fuzz for a time box,
growing its committed corpus rust_core/fuzz/corpus/TARGET, and a table of executions, coverage (edges),
features, corpus size and crashes. Needs the nightly toolchain and cargo-fuzz (`make fuzz-deps`).

    .venv/bin/python bench/bench_fuzz.py [--seconds 240] [--targets geometry metrics ...]

A crash leaves its input under rust_core/fuzz/artifacts/TARGET; once fixed, copy it into the corpus, where
`cargo test --features fuzzing` (make test) replays it on stable. Coverage plateaus when `cov` stops
growing over the last half of the time box (the column `late` gives the edges found in it).
"""

from __future__ import annotations

import argparse
import re
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
FUZZ = REPO / "rust_core" / "fuzz"
TARGETS = ["geometry", "rasterize", "metrics", "icp", "pipeline", "refine"]
PROGRESS = re.compile(r"^#(\d+)\s+\w+\s+cov: (\d+) ft: (\d+) corp: (\d+)/")


def fuzz(target: str, seconds: int) -> dict:
    """Runs one target; its executions, coverage then and halfway, and whether it crashed."""
    (FUZZ / "corpus" / target).mkdir(parents=True, exist_ok=True)
    cmd = ["cargo", "+nightly", "fuzz", "run", target, "--", f"-max_total_time={seconds}",
           "-rss_limit_mb=2048", "-timeout=20", "-print_final_stats=1"]
    proc = subprocess.run(cmd, cwd=FUZZ.parent, capture_output=True, text=True)
    rows = [tuple(map(int, m.groups())) for m in map(PROGRESS.match, proc.stderr.splitlines()) if m]
    execs = re.search(r"stat::number_of_executed_units:\s*(\d+)", proc.stderr)
    last = rows[-1] if rows else (0, 0, 0, 0)
    half = next((r for r in rows if r[0] >= last[0] / 2), last)
    return {"target": target, "executions": int(execs.group(1)) if execs else last[0], "cov": last[1],
            "late": last[1] - half[1], "ft": last[2], "corpus": last[3],
            "crash": "deadly signal" in proc.stderr or "panicked" in proc.stderr, "rc": proc.returncode}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seconds", type=int, default=240)
    ap.add_argument("--targets", nargs="+", default=TARGETS, choices=TARGETS)
    args = ap.parse_args()
    results = []
    for t in args.targets:
        results.append(fuzz(t, args.seconds))
        r = results[-1]
        print(f"{t}: {r['executions']} executions, cov {r['cov']}, {'CRASH' if r['crash'] else 'no crash'}",
              flush=True)
    print(f"\n{'target':<12}{'executions':>12}{'cov':>7}{'late':>6}{'ft':>7}{'corpus':>8}  crash")
    for r in results:
        print(f"{r['target']:<12}{r['executions']:>12}{r['cov']:>7}{r['late']:>6}{r['ft']:>7}{r['corpus']:>8}  "
              f"{'yes' if r['crash'] else 'no'}")
    return 1 if any(r["crash"] for r in results) else 0


if __name__ == "__main__":
    sys.exit(main())
