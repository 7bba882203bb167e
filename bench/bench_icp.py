"""Point-to-plane ICP: rust_core against Open3D 0.20 and small_gicp on the same clouds.

    .venv/bin/pip install -e '.[bench]'   # open3d==0.20.0, small-gicp (Open3D needs libusb-1.0-0)
    PYTHONPATH=<dir with rust_core> .venv/bin/python bench/bench_icp.py [--repeats 15] [--iterations 20]

Same model (≈10k points with exact normals), same partial scene (5k / 10k / 30k points, 0.1 mm
noise), same initial pose (6° / 5 mm off), same fixed correspondence distance and the same number
of iterations for all three (convergence tests disabled), timed one after the other after warm-up
calls (bench/timing.py). small_gicp's Gauss-Newton stops by itself, and not always after the same
number of iterations from one call to the next, so the ratios compare time per iteration. Model
indices (kd-trees, small_gicp's normals) are built once outside the timing: rust_core's ModelIndex
is meant to be reused.
Goals (issue 44): rust_core ≤ 0.5× Open3D's time and ≤ 0.6× small_gicp's per iteration. rust_core's
closest-point grid is built on its first search (outside the timing, in the warm-up calls).
"""

from __future__ import annotations

import argparse
import math
import os
import sys

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", "tests"))
from synthetic_fusion import add_error, bracket, rot
from timing import timed_each

import rust_core


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeats", type=int, default=15)
    ap.add_argument("--iterations", type=int, default=20)
    ap.add_argument("--corr", type=float, default=10.0, help="correspondence distance, mm")
    ap.add_argument("--threads", type=int, default=os.cpu_count() or 1)
    args = ap.parse_args()

    model_p, model_n = bracket(13000, seed=0)  # ≈10k points
    d = np.array([0.6, -0.7, 0.8]) / np.linalg.norm([0.6, -0.7, 0.8])
    Rg = rot([0, 0, 1], 1.0) @ rot(np.cross(d, [0, 0, -1.0]), math.acos(-d[2]))
    tg = np.array([10.0, -5.0, 600.0])
    R0 = rot([0.3, -1, 0.2], math.radians(6)) @ Rg
    t0 = tg + np.array([3.0, -3.0, 2.5])
    T0_w2m = np.eye(4)  # source (scene, world) -> target (model) for Open3D / small_gicp
    T0_w2m[:3, :3] = R0.T
    T0_w2m[:3, 3] = -R0.T @ t0

    index = rust_core.ModelIndex(model_p, model_n)
    rows = []
    try:
        import open3d as o3d

        o3d_target = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(model_p))
        o3d_target.normals = o3d.utility.Vector3dVector(model_n)
    except Exception as e:  # optional extra
        print(f"open3d unavailable: {e}")
        o3d = None
    try:
        import small_gicp

        sg_target = small_gicp.PointCloud(model_p)
        sg_tree = small_gicp.KdTree(sg_target, num_threads=args.threads)
        small_gicp.estimate_normals(sg_target, sg_tree, num_neighbors=20, num_threads=args.threads)
    except Exception as e:
        print(f"small_gicp unavailable: {e}")
        small_gicp = None

    rng = np.random.default_rng(3)
    for n_scene in (5000, 10000, 30000):
        sp, sn = bracket(int(n_scene * 2.6), seed=n_scene)
        vis = (sn @ Rg.T)[:, 2] < -0.1
        scene = sp[vis][:n_scene] @ Rg.T + tg
        scene = scene + rng.normal(0, 0.1, scene.shape)
        n = len(scene)

        # small_gicp's Gauss-Newton stops by itself even with zero epsilons; the others then run
        # exactly as many iterations, so all do the same amount of work. One call fixes the count.
        iters = args.iterations
        fns = {}
        if small_gicp is not None:
            sg_src = small_gicp.PointCloud(scene)

            def run_sg(sg_src=sg_src):
                return small_gicp.align(
                    sg_target,
                    sg_src,
                    sg_tree,
                    T0_w2m,
                    registration_type="PLANE_ICP",
                    max_correspondence_distance=args.corr,
                    num_threads=args.threads,
                    max_iterations=args.iterations,
                    rotation_epsilon=0.0,
                    translation_epsilon=0.0,
                )

            run_sg()  # its first call may stop at another iteration count than the rest
            iters = run_sg().iterations
            fns["small_gicp PLANE_ICP"] = run_sg
        fns["rust_core"] = lambda scene=scene, iters=iters: index.icp(
            scene,
            R0,
            t0,
            max_iterations=iters,
            max_corr_dist=args.corr,
            min_corr_dist=args.corr,
            shrink=1.0,
            kernel="l2",
            eps_rotation=0.0,
            eps_translation=0.0,
        )
        fns["rust_core tukey+shrink"] = lambda scene=scene, iters=iters: index.icp(
            scene, R0, t0, max_iterations=iters, max_corr_dist=args.corr, eps_rotation=0.0, eps_translation=0.0
        )
        fns["rust_core defaults"] = lambda scene=scene: index.icp(scene, R0, t0, max_corr_dist=args.corr)
        if o3d is not None:
            src = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(scene))
            est = o3d.pipelines.registration.TransformationEstimationPointToPlane()
            crit = o3d.pipelines.registration.ICPConvergenceCriteria(
                relative_fitness=0.0, relative_rmse=0.0, max_iteration=iters
            )
            fns["open3d 0.20 p2plane"] = lambda src=src, est=est, crit=crit: (
                o3d.pipelines.registration.registration_icp(src, o3d_target, args.corr, T0_w2m, est, crit)
            )
        res = timed_each(fns, args.repeats)
        for name in ("rust_core", "rust_core tukey+shrink", "rust_core defaults"):
            r, ms = res[name]
            rows.append((name, n, r["iterations"], ms, add_error(r["R"], r["t"], Rg, tg, model_p)))
        if "open3d 0.20 p2plane" in res:
            reg, ms = res["open3d 0.20 p2plane"]
            T = np.linalg.inv(reg.transformation)  # model -> world
            rows.append(("open3d 0.20 p2plane", n, iters, ms, add_error(T[:3, :3], T[:3, 3], Rg, tg, model_p)))
        if "small_gicp PLANE_ICP" in res:
            out, ms = res["small_gicp PLANE_ICP"]
            T = np.linalg.inv(out.T_target_source)
            rows.append(
                ("small_gicp PLANE_ICP", n, out.iterations, ms, add_error(T[:3, :3], T[:3, 3], Rg, tg, model_p))
            )

    print(f"\nmodel {len(model_p)} points, {args.threads} threads, corr {args.corr} mm, median of {args.repeats}")
    print(f"{'method':<24} {'points':>7} {'iters':>6} {'ms':>9} {'ms/iter':>8} {'ADD mm':>9}")
    for m, n, it, ms, err in rows:
        print(f"{m:<24} {n:>7} {it:>6} {ms:>9.2f} {ms / max(it, 1):>8.3f} {err:>9.4f}")
    by = {(m, n): ms / max(it, 1) for m, n, it, ms, _ in rows}
    print()
    for n in sorted({r[1] for r in rows}):
        ours = by.get(("rust_core", n))
        for other, goal in (("open3d 0.20 p2plane", 0.5), ("small_gicp PLANE_ICP", 0.6)):
            if ours and (other, n) in by:
                ratio = ours / by[(other, n)]
                print(f"{n:>6} points: rust_core / {other} = {ratio:.2f} per iteration (goal <= {goal})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
