"""How accurate can ICP be on a dataset's depth? The geometry's floor under any network.

    .venv/bin/python bench/bench_depth_floor.py --data out/bench_paper/bracket/data [--scenes 4] [--set k=v]
        [--offset MM DEG ...] [--draws K] [--below PIXELS] [--sensor-only]

For every evaluated object of the test scenes (the validation's rule), starting *at the true pose*
(and, with --offset, from K starts that far off it: a random shift of MM and a turn of DEG about a
random axis, seeded per object, the same for every --set), on the sensor depth (depth/) and on the
ideal depth (depth_gt/):
- "cloud ICP": the cloud of its ground-truth visible-mask pixels in all views, aligned by the
  pipeline's ICP;
- "depth refinement": the validation's last step (rust_core.refine_depth, validate.depth_refine)
  on all views' depth and, unless `--set validate.depth_refine.edge_weight=0`, their RGB edges.
Where each ends is the error that perfect detections, masks and keypoints would still get from that
step on that sensor: the mean translation / rotation error of correct detections (issue 7's 0.5 mm
/ 2 deg) is bounded by it, whatever the network. From an offset, where it ends says whether the
step brings a fusion's typical error home or moves a near-right pose away: split by how much depth
agrees with the true pose (the refinement's pixels from there), since the parts the stereo barely
sees are where it cannot tell.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

import rust_core
from binsight.cad.symmetry import rotation
from binsight.config.schema import load_config
from binsight.estimate.part import load_object
from binsight.io import bop as bop_io
from binsight.io.bop_scene import load_scene, scene_dirs
from binsight.pose.fusion import depth_refine_params, fusion_params, refine_views


def object_cloud(scene, g: int, depth_of) -> np.ndarray:
    """World points of ground truth g's visible pixels with valid depth, all views."""
    out = [rust_core.depth_to_cloud(depth_of(scene, v), view.K, view.R_w2c, view.t_w2c,
                                    mask=scene.mask_visib(v, g))["points"]
           for v, view in enumerate(scene.views)]
    return np.concatenate(out) if out else np.zeros((0, 3))


def offset_starts(R: np.ndarray, t: np.ndarray, centre: np.ndarray, mm: float, deg: float, draws: int,
                  seed: list[int]) -> list[tuple[np.ndarray, np.ndarray]]:
    """`draws` poses MM from (R, t) and turned DEG about a random axis through the part's centre."""
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(draws):
        a, d = rng.normal(size=3), rng.normal(size=3)
        Ra = rotation(a, np.radians(deg))
        c = R @ centre + t  # the centre stays put under the turn; then the shift
        out.append((Ra @ R, Ra @ (t - c) + c + mm * d / np.linalg.norm(d)))
    return out


BUCKETS = ((0, 1000, "< 1000 px"), (1000, 5000, "1000-5000 px"), (5000, 10**9, ">= 5000 px"))


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--data", required=True)
    ap.add_argument("--config", default=None)
    ap.add_argument("--scenes", type=int, default=0, help="0 = all test scenes")
    ap.add_argument("--set", dest="sets", action="append", default=[], help="config override, k=v")
    ap.add_argument("--offset", nargs=2, type=float, action="append", default=[], metavar=("MM", "DEG"),
                    help="also start this far off the truth (repeatable)")
    ap.add_argument("--draws", type=int, default=4, help="starts per object and offset")
    ap.add_argument("--sensor-only", action="store_true", help="skip the ideal depth")
    ap.add_argument("--below", type=int, default=10**9,
                    help="offset starts only for parts seen by fewer depth pixels than this")
    args = ap.parse_args()
    vc = load_config(args.config, args.sets).validation
    obj = load_object(Path(args.data), 1, None, vc.error)
    f = fusion_params(vc.fusion)
    icp = {k: getattr(f, k) for k in ("max_corr_dist", "max_points", "coarse_points")}
    sources = {
        "sensor depth": lambda sc, v: sc.depth_mm(v),
        "ideal depth": lambda sc, v: bop_io.read_exr(bop_io.depth_gt_path(sc.dir, sc.views[v].im_id)),
    }
    if args.sensor_only:
        del sources["ideal depth"]
    centre = np.asarray(obj.mesh.vertices).mean(axis=0)
    offsets = [tuple(o) for o in args.offset]
    # per offset and depth-agreement bucket: (te, re, correct at 0.1 d)
    moved: dict[tuple, list[tuple[float, float, bool]]] = {}
    refine = depth_refine_params(vc.depth_refine)
    mesh = (np.asarray(obj.mesh.vertices), np.asarray(obj.mesh.faces))
    steps = ("cloud ICP", "depth refinement")
    rows: dict[tuple[str, str], list[tuple[float, float]]] = {(s, d): [] for s in steps for d in sources}
    for sd in scene_dirs(args.data, vc.split, args.scenes):
        sc = load_scene(sd, None)
        evaluated = np.flatnonzero(sc.evaluated(obj.obj_id, vc.min_visib_fract))
        truths = [(sc.R_m2w[g], sc.t_m2w[g]) for g in evaluated]
        for name, depth_of in sources.items():
            views = refine_views(sc.cameras(), [depth_of(sc, v) for v in range(len(sc.views))],
                                 [sc.gray(v) for v in range(len(sc.views))])
            refined = rust_core.refine_depth(views, *mesh, truths, refine)
            if name == "sensor depth" and offsets:
                # How well the stereo sees each part: the plain refinement's pixels from the truth (the
                # same whatever the search settings).
                no_search = depth_refine_params(vc.depth_refine.model_copy(update={"search_steps": 0}))
                plain = rust_core.refine_depth(views, *mesh, truths, no_search)
                seen = {int(g): r["pixels"] if r["success"] else 0 for g, r in zip(evaluated, plain, strict=True)}
                chosen = [int(g) for g in evaluated if seen[int(g)] < args.below]
                for mm, deg in offsets:
                    starts = [s for g in chosen for s in offset_starts(
                        sc.R_m2w[g], sc.t_m2w[g], centre, mm, deg, args.draws, [sc.scene_id, g])]
                    ends = rust_core.refine_depth(views, *mesh, starts, refine) if starts else []
                    for i, end in enumerate(ends):
                        g = chosen[i // args.draws]
                        e = rust_core.pose_errors(end["R"], end["t"], sc.R_m2w[g], sc.t_m2w[g], obj.points,
                                                  obj.symmetries)
                        err = e[obj.error_type]
                        bucket = next(b for lo, hi, b in BUCKETS if lo <= seen[g] < hi)
                        moved.setdefault((mm, deg, bucket), []).append(
                            (e["te_sym"], e["re_sym"], err < vc.correct_fraction * obj.diameter))
            for g, ref in zip(evaluated, refined, strict=True):
                ends = {"depth refinement": (ref["R"], ref["t"])}
                cloud = object_cloud(sc, int(g), depth_of)
                if len(cloud) >= 10:
                    r = obj.index.icp(cloud, sc.R_m2w[g], sc.t_m2w[g], **icp)
                    ends["cloud ICP"] = (r["R"], r["t"])
                for step, (R, t) in ends.items():
                    # The validation's "mm, deg": symmetry-aware translation and rotation errors.
                    e = rust_core.pose_errors(R, t, sc.R_m2w[g], sc.t_m2w[g], obj.points, obj.symmetries)
                    rows[(step, name)].append((e["te_sym"], e["re_sym"]))
    print(f"From the true pose, {args.data}")
    print(f"{'step':<18}{'depth':<14}{'objects':>8}{'te mean':>9}{'te med':>8}{'re mean':>9}{'re med':>8}   (mm, deg)")
    for (step, name), r in rows.items():
        a = np.asarray(r)
        if len(a):
            print(f"{step:<18}{name:<14}{len(a):>8}{a[:, 0].mean():>9.2f}{np.median(a[:, 0]):>8.2f}"
                  f"{a[:, 1].mean():>9.2f}{np.median(a[:, 1]):>8.2f}")
    if offsets and not moved:
        print(f"\nNo offset starts: no evaluated part is seen by fewer than {args.below} depth pixels")
    if moved:
        print(f"\nFrom starts off the truth, depth refinement on the sensor depth, {args.draws} starts per object;"
              " objects split by the depth pixels agreeing at the true pose (refined there without the turn search)")
        print(f"{'start (mm, deg)':<17}{'seen by':<14}{'starts':>7}{'correct':>9}{'te mean':>9}{'te med':>8}"
              f"{'re mean':>9}{'re med':>8}{'te >2mm':>9}")
        for mm, deg in offsets:
            groups = {b: moved.get((mm, deg, b), []) for *_, b in BUCKETS}
            groups["all"] = [r for v in groups.values() for r in v]
            for bucket, ends in groups.items():
                if ends:
                    a = np.asarray(ends, float)
                    print(f"{f'{mm:g}, {deg:g}':<17}{bucket:<14}{len(a):>7}{100 * a[:, 2].mean():>8.1f}%"
                          f"{a[:, 0].mean():>9.2f}{np.median(a[:, 0]):>8.2f}{a[:, 1].mean():>9.2f}"
                          f"{np.median(a[:, 1]):>8.2f}{int((a[:, 0] > 2).sum()):>9}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
