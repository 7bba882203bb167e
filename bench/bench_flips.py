"""Does the network tell a near-symmetric part's ends apart?

    .venv/bin/python bench/bench_flips.py --data D --run RUN [--report R] [--config C] [--split test]
        [--set k=v]

The bracket looks almost the same turned 180° (binsight/cad/twins.py: its near-symmetry twins); what
tells the ends apart is a small part of its surface (the hole, the unequal legs). For every evaluated
object of the test scenes (the validation's rule) and every view that sees it well (visible fraction
at least `validate.min_visib_fract`) where a detection lies on it:
- "favours": of the keypoints whose projections under the true pose and under its twin lie more than
  8 px apart, whether more of the network's heatmap peaks lie nearer the truth's or the twin's (for
  each twin; the twin that draws most peaks counts);
- how the part lies: which of its principal axes points most nearly up (the world's z, the bin
  floor's normal); for the bracket, 2 is lying flat and 1 standing on its edge, where the hole is seen
  edge-on and only the legs' lengths tell the ends apart.
With `--report` (a `binsight validate` report of the same data and run) the objects are split by
ours' outcome, and each miss is listed with how far its estimate and the estimate's best twin are
turned from the truth: a miss whose twin is near the truth is a flip.
"""

from __future__ import annotations

import argparse
import csv
import json
import sys
from collections import defaultdict
from pathlib import Path

import numpy as np

from binsight.cad.rest import principal_axes, resting_axis
from binsight.cad.twins import near_symmetry_twins
from binsight.config.schema import load_config
from binsight.estimate.part import load_object
from binsight.infer.predictor import Predictor
from binsight.io import bop as bop_io
from binsight.io.bop_scene import load_scene, scene_dirs
from binsight.io.errors import BinsightError
from binsight.train import crops

SEPARATION_PX = 8.0


def project(view, R_m2w: np.ndarray, t_m2w: np.ndarray, pts: np.ndarray) -> np.ndarray:
    """Model points (N, 3) of a part at a world pose → the view's image points (N, 2)."""
    return crops.project(pts, view.R_w2c @ R_m2w, view.R_w2c @ t_m2w + view.t_w2c, view.K)[0]


def heatmap_peaks(det: dict) -> np.ndarray:
    """(K, 2) image points of each keypoint heatmap's maximum."""
    hm = det["heatmaps"]
    k, size, _ = hm.shape
    i, j = np.unravel_index(hm.reshape(k, -1).argmax(1), (size, size))
    c = det["crop"]  # infer.py's square crops: sx == sy
    return crops.CropMap(c["x0"], c["y0"], c["sx"]).to_image(np.stack([j, i], 1))


def favours(peaks: np.ndarray, p_true: np.ndarray, p_twins: list[np.ndarray]) -> str | None:
    """'truth', 'twin' or 'tie' for one detection; None if no twin moves a keypoint far enough."""
    best = None
    for p_twin in p_twins:
        far = np.linalg.norm(p_true - p_twin, axis=1) > SEPARATION_PX
        if not far.any():
            continue
        e_true = np.linalg.norm(peaks - p_true, axis=1)[far]
        e_twin = np.linalg.norm(peaks - p_twin, axis=1)[far]
        n_true, n_twin = int((e_true < e_twin).sum()), int((e_twin < e_true).sum())
        if best is None or n_twin - n_true > best[1] - best[0]:
            best = (n_true, n_twin)
    if best is None:
        return None
    return "truth" if best[0] > best[1] else "twin" if best[1] > best[0] else "tie"


def rot_deg(Ra: np.ndarray, Rb: np.ndarray) -> float:
    return float(np.degrees(np.arccos(np.clip((np.trace(Ra.T @ Rb) - 1) / 2, -1, 1))))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", required=True, type=Path)
    ap.add_argument("--run", required=True, type=Path)
    ap.add_argument("--report", type=Path, help="a binsight validate report of the same data and run")
    ap.add_argument("--split", default=None)
    ap.add_argument("--config", default=None)
    ap.add_argument("--set", action="append", default=[], dest="overrides")
    a = ap.parse_args(argv)
    cfg = load_config(a.config, a.overrides)
    vc = cfg.validation
    pred = Predictor(a.run, threads=vc.threads, det_threshold=vc.det_threshold)
    obj = load_object(a.data, int(pred.card["obj_id"]), np.asarray(pred.card["keypoints_mm"], float), vc.error)
    twins = near_symmetry_twins(obj.mesh, obj.diameter, vc.fusion.twin_max_fraction)
    if not len(twins):
        print(f"no near-symmetry twins within {vc.fusion.twin_max_fraction} x diameter: nothing to confuse")
        return 0
    outcome: dict[tuple[int, int], str] = {}
    if a.report:
        if not (a.report / "objects.csv").is_file():
            print(f"error: {a.report / 'objects.csv'}: missing (--report takes a binsight validate report)",
                  file=sys.stderr)
            return 2
        summary = json.loads((a.report / "summary.json").read_text())
        results = bop_io.read_results_csv(a.report / summary["results_file"])
        for r in csv.DictReader((a.report / "objects.csv").read_text().splitlines()):
            if r["method"] == "ours":
                outcome[(int(r["scene_id"]), int(r["gt_index"]))] = r["outcome"]
    axes = principal_axes(obj.points)
    per_obj: dict[tuple[int, int], dict] = {}
    gt_pose: dict[tuple[int, int], tuple[np.ndarray, np.ndarray]] = {}
    first_view = {}  # scene id -> its first view: the results file's poses are in its camera frame
    for sd in scene_dirs(a.data, a.split or vc.split, vc.max_scenes):
        sc = load_scene(sd, vc.views)
        ev = sc.evaluated(obj.obj_id, vc.min_visib_fract)
        first_view[sc.scene_id] = sc.views[0]
        for v, view in enumerate(sc.views):
            dets = pred.predict(sc.rgb(v), sc.depth_mm(v), view.K, view.R_w2c, view.t_w2c)["detections"]
            centres = np.array([[d["box"][0] + d["box"][2] / 2, d["box"][1] + d["box"][3] / 2] for d in dets])
            for g in np.nonzero(ev)[0]:
                key = (sc.scene_id, int(g))
                gt_pose[key] = (sc.R_m2w[g], sc.t_m2w[g])
                rec = per_obj.setdefault(key, {"truth": 0, "twin": 0, "tie": 0,
                                               "up": resting_axis(sc.R_m2w[g], axes)})
                if not len(dets) or sc.visib[v, g] < vc.min_visib_fract:
                    continue  # the validation's rule: a view counts for an object it sees well
                p_true = project(view, sc.R_m2w[g], sc.t_m2w[g], obj.keypoints)
                near = np.linalg.norm(centres - p_true.mean(0), axis=1)
                j = int(np.argmin(near))
                if near[j] > 0.25 * max(dets[j]["box"][2], dets[j]["box"][3]):
                    continue  # no detection on it in this view
                p_twins = [project(view, sc.R_m2w[g] @ T[:3, :3], sc.t_m2w[g], obj.keypoints) for T in twins]
                f = favours(heatmap_peaks(dets[j]), p_true, p_twins)
                if f:
                    rec[f] += 1
    groups: dict[str, list[dict]] = defaultdict(list)
    for key, rec in per_obj.items():
        groups[outcome.get(key, "all")].append(rec)
    print(f"{len(per_obj)} evaluated objects, {len(twins)} near-symmetry twins; detections whose heatmap peaks "
          "favour the truth / a twin / neither")
    print(f"{'ours':>8} {'objects':>8} {'truth':>6} {'twin':>6} {'tie':>5} {'objects most views twin':>24}")
    for name in ("green", "yellow", "red", "all"):
        recs = groups.get(name)
        if not recs:
            continue
        tw = sum(r["twin"] > r["truth"] for r in recs)
        print(f"{name:>8} {len(recs):>8} {sum(r['truth'] for r in recs):>6} {sum(r['twin'] for r in recs):>6} "
              f"{sum(r['tie'] for r in recs):>5} {tw:>24}")
    print("by how the part lies (principal axis nearest the world's up; 0 = longest):")
    print(f"{'up axis':>8} {'objects':>8} {'ours correct':>13} {'truth':>6} {'twin':>6} {'tie':>5}")
    for ax in range(3):
        recs = [(k, r) for k, r in per_obj.items() if r["up"] == ax]
        if not recs:
            continue
        ok = sum(outcome.get(k) == "green" for k, _ in recs)
        print(f"{ax:>8} {len(recs):>8} {(f'{ok}' if outcome else '-'):>13} {sum(r['truth'] for _, r in recs):>6} "
              f"{sum(r['twin'] for _, r in recs):>6} {sum(r['tie'] for _, r in recs):>5}")
    if a.report:
        print("misses (ours): scene, gt, outcome, detections truth / twin / tie, how far the estimate is "
              "turned from the truth, and its best twin")
        for key in sorted(k for k, o in outcome.items() if o != "green" and k in per_obj):
            rec, (Rg, tg) = per_obj[key], gt_pose[key]
            view = first_view[key[0]]
            cand = [(view.R_w2c.T @ r["R"], view.R_w2c.T @ (r["t"] - view.t_w2c)) for r in results
                    if r["scene_id"] == key[0] and r["im_id"] == view.im_id]
            line = f"  {key[0]:>3} {key[1]:>3} {outcome[key]:>6}  {rec['truth']} / {rec['twin']} / {rec['tie']}"
            if cand:
                R, _ = min(cand, key=lambda c: np.linalg.norm(c[1] - tg))
                line += f"  {rot_deg(R, Rg):5.0f} deg, twin {min(rot_deg(R @ T[:3, :3], Rg) for T in twins):5.0f} deg"
            print(line)
    return 0


if __name__ == "__main__":
    try:
        sys.exit(main())
    except BinsightError as e:
        print(f"error: {e}", file=sys.stderr)
        sys.exit(2)
