"""`binsight validate`: the whole pipeline on BOP test scenes, with the paper's baselines side by side.

detector -> crops -> keypoint network (onnxruntime) -> rust_core association and fusion -> RANSAC ->
filtered ICP -> confidence; then ours' second pass (binsight/pose/recrop.py): crops around each estimate in
the views its group missed, fused again. Single-view, pose-level fusion and the oracle run on the same
scenes and detections (the oracle on its own ground-truth detections).
Writes REPORT/METHOD_DATASET-SPLIT.csv (ours' poses, BOP results), REPORT/summary.json, REPORT/objects.csv
(each method's outcome and errors per evaluated object) and REPORT/index.html with its figures.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import trimesh
from tqdm import tqdm

import rust_core
from binsight.cad.model_points import eval_points
from binsight.cad.rest import RESTS, principal_axes, rests
from binsight.cad.twins import near_symmetry_twins
from binsight.config.schema import Config
from binsight.config.validate import ValidateConfig
from binsight.evaluate.oracle import oracle_detections
from binsight.evaluate.scoring import Judge, Tally, Truth, objects_csv, score_scene
from binsight.io import atomic
from binsight.io import bop as bop_io
from binsight.io.bop_scene import IDEAL_DEPTH_MISSING, TestScene, load_scene, scene_dirs
from binsight.io.errors import BinsightError
from binsight.pose.fusion import (
    Estimate,
    depth_refined,
    fusion_params,
    multi_view,
    pose_fusion,
    single_view,
)
from binsight.pose.ppf import PpfModel, ppf_estimates, train_model, world_cloud
from binsight.pose.recrop import Surface, recrop_boxes, refine, suppress_duplicates
from binsight.report.report import ERROR_LABELS, LABELS

METHODS = ("single_view", "pose_fusion", "ppf", "ours", "oracle")


@dataclass
class ObjectModel:
    obj_id: int
    diameter: float
    keypoints: np.ndarray
    points: np.ndarray  # evenly spread over the surface, for ADD and the principal axes (binsight/cad/model_points.py)
    index: rust_core.ModelIndex  # dense samples with normals, for ICP
    symmetries: dict | None
    error_type: str
    mesh: trimesh.Trimesh


def load_object(data: Path, obj_id: int, keypoints: np.ndarray | None, error_pref: str) -> ObjectModel:
    info = bop_io.read_models_info(data / "models" / "models_info.json")
    if obj_id not in info:
        raise BinsightError(f"object {obj_id} not in models_info.json", file=data / "models" / "models_info.json")
    ply = data / "models" / f"obj_{obj_id:06d}.ply"
    if not ply.is_file():
        raise BinsightError("model file missing", file=ply)
    mesh = trimesh.load(ply, process=False)
    if keypoints is None:
        kp_path = data / "models" / f"obj_{obj_id:06d}_keypoints.json"
        keypoints = np.asarray(json.loads(kp_path.read_text())["keypoints"])
    pts, fi = trimesh.sample.sample_surface_even(mesh, 20_000, seed=0)
    normals = mesh.face_normals[fi]
    e = info[obj_id]
    sym = None
    if e["symmetries_discrete"] or e["symmetries_continuous"]:
        sym = {
            "symmetries_discrete": [m.reshape(-1).tolist() for m in e["symmetries_discrete"]],
            "symmetries_continuous": [{"axis": s["axis"].tolist(), "offset": s["offset"].tolist()}
                                      for s in e["symmetries_continuous"]],
        }
    error_type = error_pref if error_pref != "auto" else auto_error_type(e)
    return ObjectModel(obj_id, e["diameter"], np.asarray(keypoints, float), eval_points(data, obj_id, mesh),
                       rust_core.ModelIndex(pts, normals), sym, error_type, mesh)


def auto_error_type(info: dict) -> str:
    """ADD for a part without symmetry, ADD minimised over the group for discrete symmetries (ADI
    forgives the gear upside down, its hub on the wrong face), ADI where a continuous symmetry makes
    the group infinite."""
    if info["symmetries_continuous"]:
        return "adi"
    return "add_sym" if info["symmetries_discrete"] else "add"


def subsample(det: dict, max_pixels: int, rng: np.random.Generator) -> dict:
    """A deterministic subset of a detection's voting pixels (all of each kept pixel's votes)."""
    pix = np.asarray(det["pixels"])
    uniq = np.unique(pix)
    if len(uniq) <= max_pixels:
        return det
    keep = np.isin(pix, np.sort(rng.choice(uniq, max_pixels, replace=False)))
    return {**det, **{k: np.asarray(det[k])[keep] for k in ("candidates", "kp_index", "pixels", "points")}}


def network_detections(pred: dict, v: int, max_pixels: int, rng: np.random.Generator) -> list[dict]:
    out = []
    for d in pred["detections"]:
        c = d["candidates"]
        if len(c["kp"]) == 0:
            continue
        crop = d["crop"]
        det = {
            "view": v,
            "score": float(d["score"]),
            "box": d["box"],
            "heatmaps": d["heatmaps"],
            "crop": (crop["x0"], crop["y0"], crop["sx"], crop["sy"]),
            "candidates": c["p"],
            "kp_index": c["kp"],
            "pixels": c["pixel"],
            "points": c["src"],
        }
        out.append(subsample(det, max_pixels, rng))
    return out


@dataclass
class SceneOutcome:
    scene_id: int
    estimates: dict[str, list[Estimate]]
    outcomes: dict[str, list[str]]
    seconds: dict[str, float] = field(default_factory=dict)


@dataclass
class Context:
    """What every method needs, set up once per run."""

    vc: ValidateConfig
    obj: ObjectModel
    predictor: Any  # binsight.infer.predictor.Predictor, or None for the oracle alone
    params: rust_core.PoseParams
    twins: np.ndarray | None  # the part's near-symmetry turns, ICP's extra starts
    surface: Surface
    methods: list[str]
    axes: np.ndarray  # the part's principal axes, for how each part lies
    ppf: PpfModel | None = None  # the point-pair-feature baseline's trained model

    @property
    def judge(self) -> Judge:
        vc, obj = self.vc, self.obj
        return Judge(obj.points, obj.diameter, obj.symmetries, obj.error_type, vc.correct_fraction,
                     vc.coarse_fraction)


@dataclass
class SceneEstimates:
    """Every method's estimates on one scene; single-view's per view, ours' also on its first n views."""

    estimates: dict[str, list[Estimate]] = field(default_factory=dict)
    single_view: dict[int, list[Estimate]] = field(default_factory=dict)
    ours_by_views: dict[int, list[Estimate]] = field(default_factory=dict)
    seconds: dict[str, float] = field(default_factory=dict)


@dataclass
class Totals:
    """Pooled over the run's scenes."""

    tallies: dict[str, Tally]
    curve: dict[int, Tally] = field(default_factory=dict)
    stage: dict[str, float] = field(
        default_factory=lambda: dict.fromkeys(("inference", "ours", "single_view", "pose_fusion", "ppf", "oracle",
                                               "evaluation"), 0.0))
    rows: list[dict] = field(default_factory=list)
    scenes: list[SceneOutcome] = field(default_factory=list)
    n_objects: int = 0


def _views_curve(cfg_curve: list[int], n: int) -> list[int]:
    return sorted({v for v in cfg_curve if v <= n} | {n})


def validate(cfg: Config, data: str | Path, run: str | Path | None, out: str | Path, split: str | None = None,
             views: int | None = None, baselines: bool | None = None, oracle_only: bool = False, log=print) -> dict:
    vc = cfg.validation
    data, out = Path(data), Path(out)
    split = split or vc.split
    n_views = vc.views if views is None else views
    baselines = vc.baselines if baselines is None else baselines
    ctx = _context(vc, data, run, oracle_only, baselines, log)
    dirs = _scene_dirs(data, split, vc)
    out.mkdir(parents=True, exist_ok=True)
    totals = Totals({m: Tally() for m in ctx.methods})
    for sd in tqdm(dirs, desc=f"validate {split}", unit="scene"):
        scene = load_scene(sd, n_views, ideal_depth=vc.depth == "ideal")
        got = estimate_scene(ctx, scene)
        t0 = time.time()
        outcomes = score_estimates(ctx, scene, got, totals)
        got.seconds["evaluation"] = time.time() - t0
        for k, sec in got.seconds.items():
            totals.stage[k] = totals.stage.get(k, 0.0) + sec
        totals.rows += result_rows(scene, got, ctx.obj.obj_id)
        totals.scenes.append(SceneOutcome(scene.scene_id, got.estimates, outcomes, got.seconds))
    summary = _summary(ctx, totals, split, len(dirs), n_views)
    if not oracle_only:
        name = bop_io.dataset_name(data, vc.bop_dataset)
        summary["results_file"] = bop_io.results_filename(vc.bop_method, name, split)
        bop_io.write_results_csv(out / summary["results_file"], totals.rows)
    atomic.write_json(out / "summary.json", summary)
    atomic.write_text(out / "objects.csv", objects_csv(totals.tallies))
    from binsight.report.report import write_report

    write_report(out, summary, totals.tallies, totals.scenes, data, split, n_views, ctx.obj, vc.report_scenes)
    log(format_table(summary))
    log(f"report: {out / 'index.html'}")
    return summary


def _context(vc: ValidateConfig, data: Path, run: str | Path | None, oracle_only: bool, baselines: bool,
             log) -> Context:
    """The predictor (unless the oracle runs alone), the part and the fusion's parameters."""
    predictor, keypoints, obj_id = None, None, 1
    if not oracle_only:
        from binsight.infer.predictor import Predictor

        if run is None:
            raise BinsightError("--run is required unless --oracle-only", field="--run")
        predictor = Predictor(run, threads=vc.threads, det_threshold=vc.det_threshold)
        obj_id = int(predictor.card["obj_id"])
        keypoints = np.asarray(predictor.card["keypoints_mm"], float)
    obj = load_object(data, obj_id, keypoints, vc.error)
    twins = near_symmetry_twins(obj.mesh, obj.diameter, vc.fusion.twin_max_fraction)
    if len(twins):
        log(f"near-symmetry twins: {len(twins)} (180-degree turns within {vc.fusion.twin_max_fraction} x diameter)")
    methods = [m for m in METHODS if (m == "ours" and not oracle_only) or m == "oracle"
               or (baselines and not oracle_only and m in ("single_view", "pose_fusion"))
               or (baselines and not oracle_only and m == "ppf" and vc.ppf.enabled)]
    return Context(vc, obj, predictor, fusion_params(vc.fusion), twins if len(twins) else None,
                   Surface.of(obj.mesh, vc.recrop.surface_points), methods, principal_axes(obj.points),
                   train_model(obj.mesh, vc.ppf, obj.diameter) if "ppf" in methods else None)


def _scene_dirs(data: Path, split: str, vc: ValidateConfig) -> list[Path]:
    dirs = scene_dirs(data, split, vc.max_scenes)
    if vc.depth == "ideal":
        for sd in dirs:
            if not (sd / "depth_gt").is_dir():
                raise BinsightError(IDEAL_DEPTH_MISSING, file=sd / "depth_gt")
    return dirs


def estimate_scene(ctx: Context, scene: TestScene) -> SceneEstimates:
    """Every method of the run on one scene, on the same detections."""
    got = SceneEstimates()
    dets: list[dict] = []
    if ctx.predictor is not None:
        dets = _network_estimates(ctx, scene, got)
    if "single_view" in ctx.methods:
        _baseline_estimates(ctx, scene, dets, got)
    if ctx.ppf is not None:
        _ppf_estimates(ctx, scene, got)
    if "oracle" in ctx.methods:
        t0 = time.time()
        vc, obj = ctx.vc, ctx.obj
        odets = []
        for v in range(len(scene.views)):
            odets += oracle_detections(scene, v, obj.keypoints, obj.obj_id, vc.oracle,
                                       vc.fusion.max_pixels_per_detection, vc.fusion.seed)
        got.estimates["oracle"] = _refined(
            multi_view(scene.cameras(), odets, obj.keypoints, obj.index, obj.symmetries, ctx.params, ctx.twins), scene,
            range(len(scene.views)), ctx)
        got.seconds["oracle"] = time.time() - t0
    return got


def _network_estimates(ctx: Context, scene: TestScene, got: SceneEstimates) -> list[dict]:
    """The network on every view, then ours on all views and on the views curve's first n; returns the
    detections for the baselines."""
    vc, V = ctx.vc, len(scene.views)
    rng = np.random.default_rng([vc.fusion.seed, scene.scene_id])
    t0 = time.time()
    dets: list[dict] = []
    for v, view in enumerate(scene.views):
        pred = ctx.predictor.predict(scene.rgb(v), scene.depth_mm(v), view.K, view.R_w2c, view.t_w2c)
        dets += network_detections(pred, v, vc.fusion.max_pixels_per_detection, rng)
    got.seconds["inference"] = time.time() - t0
    t0 = time.time()
    got.estimates["ours"] = _ours(ctx, scene, V, dets)
    got.seconds["ours"] = time.time() - t0
    for n in _views_curve(vc.views_curve, V):
        got.ours_by_views[n] = got.estimates["ours"] if n == V else _ours(ctx, scene, n, dets)
    return dets


def _baseline_estimates(ctx: Context, scene: TestScene, dets: list[dict], got: SceneEstimates) -> None:
    """Single-view (each view alone) and pose-level fusion of the single-view poses."""
    obj, vc, V = ctx.obj, ctx.vc, len(scene.views)
    t0 = time.time()
    per_view = single_view(scene.cameras(), dets, obj.keypoints, obj.index, obj.symmetries, ctx.params, ctx.twins)
    got.single_view = {v: _refined(e, scene, [v], ctx) for v, e in per_view.items()}
    got.seconds["single_view"] = time.time() - t0
    t0 = time.time()
    got.estimates["pose_fusion"] = _refined(
        pose_fusion(got.single_view, obj.diameter, vc.pose_fusion_radius_fraction), scene, range(V), ctx)
    got.seconds["pose_fusion"] = time.time() - t0 + got.seconds["single_view"]


def _ppf_estimates(ctx: Context, scene: TestScene, got: SceneEstimates) -> None:
    """The point-pair-feature baseline on all views' fused depth, then the refinement every method ends with."""
    pc, V = ctx.vc.ppf, len(scene.views)
    t0 = time.time()
    cams = scene.cameras()
    cloud = world_cloud(cams, [scene.depth_mm(v) for v in range(V)], pc.voxel_mm, pc.floor_mm)
    # Normals face the cameras: their mean centre is the viewpoint.
    eye = np.mean([-np.asarray(v.R_w2c).T @ np.asarray(v.t_w2c).reshape(3) for v in scene.views], axis=0)
    est = suppress_duplicates(ppf_estimates(ctx.ppf, cloud, eye, pc, V), 0.1 * ctx.obj.diameter)
    got.estimates["ppf"] = _refined(est, scene, range(V), ctx)
    got.seconds["ppf"] = time.time() - t0


def score_estimates(ctx: Context, scene: TestScene, got: SceneEstimates, totals: Totals) -> dict[str, list[str]]:
    """Adds the scene to every method's tally; returns each estimate's outcome per multi-view method."""
    vc, obj_id = ctx.vc, ctx.obj.obj_id
    judge, gt_sel = ctx.judge, scene.obj_ids == ctx.obj.obj_id
    R_gt, t_gt = scene.R_m2w[gt_sel], scene.t_m2w[gt_sel]
    evaluated = scene.evaluated(obj_id, vc.min_visib_fract)
    totals.n_objects += int(evaluated.sum())
    gt_places, rest = np.nonzero(gt_sel)[0], rests(R_gt, ctx.axes)
    for n, e in got.ours_by_views.items():
        seen = (scene.visib[:n] >= vc.min_visib_fract).sum(axis=0)
        ev_n = ((scene.obj_ids == obj_id) & (seen * 2 > n))[gt_sel]
        score_scene(totals.curve.setdefault(n, Tally()), _confident(e, vc.min_confidence), Truth(R_gt, t_gt, ev_n),
                    judge)
    for v, e in got.single_view.items():  # single view is scored per view: the objects that view sees well
        ev_v = (scene.visib[v] >= vc.min_visib_fract)[gt_sel]
        where = {"scene_id": scene.scene_id, "im_id": scene.views[v].im_id}
        score_scene(totals.tallies["single_view"], _confident(e, vc.min_confidence),
                    Truth(R_gt, t_gt, ev_v, where, gt_places, rest), judge)
    truth = Truth(R_gt, t_gt, evaluated[gt_sel], {"scene_id": scene.scene_id}, gt_places, rest)
    return {m: score_scene(totals.tallies[m], _confident(got.estimates[m], vc.min_confidence), truth, judge)
            for m in ("ours", "pose_fusion", "ppf", "oracle") if m in got.estimates}


def result_rows(scene: TestScene, got: SceneEstimates, obj_id: int) -> list[dict]:
    """Ours' estimates as BOP results rows, one per estimate and image, in each image's camera frame.
    `time` is per image, as BOP's: the scene's network and ours seconds over its views."""
    took = (got.seconds.get("inference", 0.0) + got.seconds.get("ours", 0.0)) / max(len(scene.views), 1)
    rows = []
    for e in got.estimates.get("ours", []):
        for view in scene.views:
            rows.append({"scene_id": scene.scene_id, "im_id": view.im_id, "obj_id": obj_id, "score": e.confidence,
                         "R": view.R_w2c @ e.R, "t": view.R_w2c @ e.t + view.t_w2c, "time": took})
    return rows


def _summary(ctx: Context, totals: Totals, split: str, n_scenes: int, n_views: int) -> dict:
    vc, obj = ctx.vc, ctx.obj
    return {
        "obj_id": obj.obj_id,
        "diameter_mm": obj.diameter,
        "error": obj.error_type,
        "split": split,
        "scenes": n_scenes,
        "views": n_views or "all",
        "depth": vc.depth,
        "depth_refine": vc.depth_refine.enabled,
        "evaluated_objects": totals.n_objects,
        "methods": {m: totals.tallies[m].summary() for m in ctx.methods},
        "views_curve": {str(n): t.summary()["correct_detection_rate"] for n, t in sorted(totals.curve.items())},
        "seconds": totals.stage,
    }


def _ours(ctx: Context, scene: TestScene, n: int, dets: list[dict]) -> list[Estimate]:
    """Ours on the scene's first n views: keypoint-level fusion, then (if enabled) the re-crop pass and
    the depth refinement."""
    obj = ctx.obj
    cams = scene.cameras()[:n]
    sub = [d for d in dets if d["view"] < n]
    est = multi_view(cams, sub, obj.keypoints, obj.index, obj.symmetries, ctx.params, ctx.twins)
    if ctx.vc.recrop.enabled and est:
        est = _recropped(ctx, scene, n, cams, sub, est)
    return _refined(est, scene, range(n), ctx)


def _refined(est: list[Estimate], scene: TestScene, views, ctx: Context) -> list[Estimate]:
    """The methods' last step: depth refinement on the views the method used."""
    dr, obj = ctx.vc.depth_refine, ctx.obj
    views = list(views)
    grays = [scene.gray(v) for v in views] if dr.enabled and dr.edge_weight > 0 and est else None
    return depth_refined(est, [scene.cameras()[v] for v in views], [scene.depth_mm(v) for v in views], grays,
                         obj.mesh.vertices, obj.mesh.faces, dr, obj.diameter)


def _recropped(ctx: Context, scene: TestScene, n: int, cams: list[dict], sub: list[dict],
               est: list[Estimate]) -> list[Estimate]:
    """The second pass: re-crops where the group has no detection, fused again; duplicates dropped."""
    rc, vc, obj = ctx.vc.recrop, ctx.vc, ctx.obj
    boxes = recrop_boxes(est, scene.views[:n], scene.depth_mm, ctx.surface, rc, obj.diameter)
    rng = np.random.default_rng([vc.fusion.seed, scene.scene_id, n])
    recrops: dict[int, list[dict]] = {}
    for v, owned in sorted(boxes.items()):
        view = scene.views[v]
        pred = ctx.predictor.predict(scene.rgb(v), scene.depth_mm(v), view.K, view.R_w2c, view.t_w2c,
                                     boxes=np.array([b for _, b in owned]))
        # network_detections drops crops that cast no votes, so the estimate travels with each crop.
        for (i, _), d in zip(owned, pred["detections"], strict=True):
            for nd in network_detections({"detections": [d]}, v, vc.fusion.max_pixels_per_detection, rng):
                recrops.setdefault(i, []).append(nd)
    est = refine(cams, sub, est, recrops, obj.keypoints, obj.index, obj.symmetries, ctx.params, ctx.twins)
    return suppress_duplicates(est, rc.duplicate_radius_fraction * obj.diameter)


def _confident(est: list[Estimate], min_conf: float) -> list[Estimate]:
    return [e for e in est if e.confidence >= min_conf]


def format_table(summary: dict) -> str:
    """The paper's Table II layout: one row per object, one column per method."""
    ms = [m for m in METHODS if m in summary["methods"]]
    head = f"{'object':<13}" + "".join(f"{LABELS[m]:>20}" for m in ms)
    line = f"obj {summary['obj_id']:<9}" + "".join(
        f"{100 * summary['methods'][m]['correct_detection_rate']:>19.1f}%" for m in ms)
    def err(m: str, key: str) -> str:
        e = summary["methods"][m][key]["green"]
        return f"{f'({e[0]:.2f}, {e[1]:.2f})' if e else '-':>20}"

    err_line = f"{'mm, deg':<13}" + "".join(err(m, "mean_error") for m in ms)
    err_line += f"\n{'median':<13}" + "".join(err(m, "median_error") for m in ms)
    ap = f"{'AP':<13}" + "".join(f"{summary['methods'][m]['average_precision']:>20.3f}" for m in ms)
    error = ERROR_LABELS.get(summary["error"], summary["error"])
    return (f"correct-detection rate (< {error} 0.1 d), {summary['evaluated_objects']} objects "
            f"in {summary['scenes']} scenes\n{head}\n{line}\n{err_line}\n{ap}{rest_table(summary, ms)}")


def rest_table(summary: dict, ms: list[str]) -> str:
    """Rate and the correct ones' mean (mm, deg) by how the parts lie (binsight/cad/rest.py)."""
    lines = []
    for r in RESTS:
        cells = {m: summary["methods"][m].get("by_rest", {}).get(r) for m in ms}
        if not any(cells.values()):
            continue
        # the row's object count: any multi-view method's (single-view counts views)
        n = next((c["n_gt"] for m, c in cells.items() if c and m != "single_view"), None)

        def cell(c: dict | None) -> str:
            if c is None:
                return f"{'-':>20}"
            e = c["mean_error"]
            txt = f"{100 * c['correct_detection_rate']:.1f}%" + (f" ({e[0]:.2f}, {e[1]:.2f})" if e else "")
            return f"{txt:>20}"

        label = r if n is None else f"{r}, {n}"
        lines.append(f"{label:<13}" + "".join(cell(cells[m]) for m in ms))
    if not lines:
        return ""
    return "\nby how the part lies (rate; mean mm, deg of the correct):\n" + "\n".join(lines)
