"""Time per scene by stage of `Estimator.estimate` (what `binsight estimate` runs), at 1, 2, 4, 8 and
16 views of the same scenes: the kept bracket network on 16-view scenes of its preset.

    .venv/bin/python bench/bench_estimate.py [--run RUN] [--scenes 2] [--seed 2000] [--views 1 2 4 8 16]
                                             [--method ours] [--out out/bench_estimate] [--repeats 1]

Stages: reading the images, detector, crops, keypoint network, candidates (the network's votes to
3D), fusion (rust_core.estimate_poses: association, RANSAC, ICP, confidence), re-crop pass,
refinement, and the rest (per-keypoint uncertainties, sorting). The goal (issue 44): <= 2 s per
8-view, 15-part scene end to end on 2 cores, and 16 views <= 1.8x the 8-view time.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from kept import kept_run

from binsight.config.schema import load_config
from binsight.estimate.estimator import Estimator
from binsight.io.bop_scene import load_capture, scene_dirs
from binsight.render.generate import generate

REPO = Path(__file__).resolve().parents[1]
STAGES = ("read images", "detector", "crops", "keypoint network", "candidates", "fusion", "re-crop", "refinement")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--run", help="an exported run (default: bench/networks/bracket_84, exported into OUT/run)")
    ap.add_argument("--config", default=str(REPO / "configs" / "bench_paper.yaml"))
    ap.add_argument("--scenes", type=int, default=2)
    ap.add_argument("--seed", type=int, default=2000)
    ap.add_argument("--views", type=int, nargs="+", default=[1, 2, 4, 8, 16])
    ap.add_argument("--method", default="ours", choices=["ours", "single_view", "pose_fusion"])
    ap.add_argument("--out", default="out/bench_estimate")
    ap.add_argument("--set", dest="sets", action="append", default=[])
    ap.add_argument("--repeats", type=int, default=1,
                    help="time each view count this often and keep each stage's least (a noisy machine)")
    args = ap.parse_args()
    out = Path(args.out)
    run = kept_run(args.run, out)
    cfg = load_config(args.config, ["generate.stereo.keep_ir=false", f"generate.seed={args.seed}",
                                    f"generate.scenes={args.scenes}", f"generate.view_plan.views={max(args.views)}",
                                    *args.sets])
    data = out / "data"
    generate(cfg, data, "test")
    est = Estimator.from_run(run, cfg.validation, data, log=lambda *_: None)
    dirs = scene_dirs(data, "test", args.scenes)
    rows = []
    for n in args.views:
        total, per = float("inf"), {}
        for _ in range(args.repeats):
            est.seconds.clear()
            t0, found = time.perf_counter(), 0
            for sd in dirs:
                found += len(est.estimate(load_capture(sd, n), args.method))
            total = min(total, (time.perf_counter() - t0) / len(dirs))
            per = {k: min(per.get(k, float("inf")), v / len(dirs)) for k, v in est.seconds.items()}
        rows.append((n, total, per, found / len(dirs)))
    print(f"\n{args.method}: seconds per scene by stage ({len(dirs)} scenes at seed {args.seed}, {run})")
    print(f"{'views':>5}" + "".join(f"{s:>11.11}" for s in STAGES) + f"{'rest':>8}{'total':>8}{'found':>7}")
    for n, total, per, found in rows:
        rest = total - sum(per.values())
        print(f"{n:>5}" + "".join(f"{per.get(s, 0.0):>11.2f}" for s in STAGES) + f"{rest:>8.2f}{total:>8.2f}"
              f"{found:>7.1f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
