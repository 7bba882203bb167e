"""Per-object cost of the whole method (fusion + RANSAC + filtered ICP + score) at 8 and 16 views.

    PYTHONPATH=<dir with rust_core> .venv/bin/python bench/bench_fusion.py [--objects 4] [--pixels 300]

A synthetic bin (tests/synthetic_fusion.py): `--objects` brackets, one detection per object and view,
11 keypoints, `--pixels` voting pixels per detection (30% outlier votes), Gaussian heatmaps on a
2-px grid, `--depth-noise` on the measured points. Times are end to end through the Python
binding (array conversion included), median of `--repeats`; "parse + associate" is the
conversion and association alone.
Goals (issue 6): ≤ 5 ms per object at 8 views; 16-view time ≤ 2.1× the 8-view time.
"""

from __future__ import annotations

import argparse
import os
import sys

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", "tests"))
from synthetic_fusion import add_error, bracket, cameras, detections, fps_keypoints, gt_pose, rot_err_deg
from timing import timed

import rust_core


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--objects", type=int, default=4)
    ap.add_argument("--pixels", type=int, default=300)
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--depth-noise", type=float, default=0.3, help="sigma of the measured points, mm")
    args = ap.parse_args()

    p, n = bracket(13000, seed=0)
    kps = fps_keypoints(p)
    index = rust_core.ModelIndex(p, n)
    params = rust_core.PoseParams(iterations=300, seed=0)  # RANSAC's own 300, as docs/benchmarks.md measured
    poses = [
        gt_pose(0.9 * i, [(i - (args.objects - 1) / 2) * 120.0, 15.0 * (i % 2), 20.0]) for i in range(args.objects)
    ]
    rows = []
    per_obj = {}
    for views in (8, 16):
        cams = cameras(views, np.array([0, 0, 20.0]))
        dets = detections(cams, p, n, kps, poses, seed=views, pixels=args.pixels)
        noise = np.random.default_rng(views)
        for d in dets:
            d["points"] = d["points"] + noise.normal(0, args.depth_noise, d["points"].shape)
            d["heatmaps"] = d["heatmaps"].astype(np.float32)  # as a network would return them
        n_cand = sum(d["candidates"].shape[0] * d["candidates"].shape[1] for d in dets)
        _, ms_parse = timed(lambda cams=cams, dets=dets: rust_core.associate_detections(cams, dets), args.repeats)
        out, ms = timed(
            lambda cams=cams, dets=dets: rust_core.estimate_poses(cams, dets, kps, index, params=params), args.repeats
        )
        errs = [min(add_error(o["R"], o["t"], Rg, tg, p) for o in out) for Rg, tg in poses]
        rerr = [min(rot_err_deg(o["R"], Rg) for o in out) for Rg, _ in poses]
        per_obj[views] = ms / args.objects
        rows.append(
            (
                views,
                len(out),
                n_cand,
                ms_parse,
                ms,
                ms / args.objects,
                max(errs),
                max(rerr),
                min(o["confidence"] for o in out),
            )
        )

    print(
        f"\n{args.objects} objects, {args.pixels} voting pixels per detection, 11 keypoints, median of {args.repeats}"
    )
    heads = ["views", "found", "candidates", "parse+assoc ms", "total ms", "ms/object", "max ADD mm", "max re deg"]
    widths = [5, 5, 10, 14, 9, 9, 10, 10]
    print(" ".join(f"{h:>{w}}" for h, w in zip(heads, widths, strict=True)) + f" {'min conf':>8}")
    for v, f, c, mp, ms, mo, e, r, conf in rows:
        print(f"{v:>5} {f:>5} {c:>10} {mp:>14.2f} {ms:>9.2f} {mo:>9.2f} {e:>10.4f} {r:>10.4f} {conf:>8.3f}")
    print(f"\n8 views: {per_obj[8]:.2f} ms/object (goal <= 5); 16/8 ratio {per_obj[16] / per_obj[8]:.2f} (goal <= 2.1)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
