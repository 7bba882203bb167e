"""`binsight validate`: the whole pipeline on BOP test scenes, with the paper's baselines side by side.

The Estimator (binsight/estimate/estimator.py) on each scene, then scoring against the ground truth:
ours, single-view and pose-level fusion on the same detections, PPF on the fused depth, and the oracle
on its own ground-truth detections.
Writes REPORT/METHOD_DATASET-SPLIT.csv (ours' poses, BOP results), REPORT/summary.json, REPORT/objects.csv
(each method's outcome and errors per evaluated object) and REPORT/index.html with its figures.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
from tqdm import tqdm

from binsight.cad.rest import RESTS, principal_axes, rests
from binsight.config.schema import Config
from binsight.config.validate import ValidateConfig
from binsight.estimate.calibration import calibrated
from binsight.estimate.estimator import Detections, Estimator
from binsight.estimate.part import ObjectModel, load_object
from binsight.evaluate import bop_protocol
from binsight.evaluate.oracle import oracle_detections
from binsight.evaluate.scoring import Judge, Tally, Truth, calibration, objects_csv, operating_point, score_scene
from binsight.io import atomic
from binsight.io import bop as bop_io
from binsight.io.bop_scene import IDEAL_DEPTH_MISSING, TestScene, load_scene, scene_dirs
from binsight.io.errors import BinsightError
from binsight.pose.fusion import Estimate, multi_view
from binsight.pose.ppf import PpfModel, ppf_estimates, train_model, world_cloud
from binsight.pose.recrop import suppress_duplicates
from binsight.report.report import ERROR_LABELS, LABELS
from binsight.validate import resume
from binsight.validate.camera_error import believed_views

METHODS = ("single_view", "pose_fusion", "ppf", "ours", "oracle")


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
    est: Estimator  # its predictor is None for the oracle alone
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
    bop: dict[str, bop_protocol.BopTally] = field(default_factory=dict)  # BOP's per-image protocol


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
    _single_view_without_poses(ctx, dirs, log)
    _no_oracle_without_masks(ctx, dirs, log)
    atomic.check_replaceable(out, "summary.json")  # before the long run, not after it
    totals = Totals({m: Tally() for m in ctx.methods})
    known = set(bop_io.read_models_info(data / "models" / "models_info.json"))
    cache = resume.cache_dir(out)
    key = resume.run_key({"validate": vc.model_dump(mode="json"), "split": split, "views": n_views,
                          "baselines": baselines, "oracle_only": oracle_only, "data": str(data.resolve())},
                         None if run is None else Path(run))
    for sd in tqdm(dirs, desc=f"validate {split}", unit="scene"):
        scene = load_scene(sd, n_views, ideal_depth=vc.depth == "ideal", require_pose="ours" in ctx.methods)
        if unknown := sorted(set(scene.obj_ids.tolist()) - known):
            raise BinsightError(f"object {unknown[0]} is not in models/models_info.json", file=sd / "scene_gt.json",
                                field=f"{scene.views[0].im_id}.obj_id")
        seen = replace(scene, views=believed_views(scene.views, vc.camera_error, scene.scene_id))
        got = _estimated(ctx, scene, seen, cache, resume.scene_key(key, sd))
        t0 = time.time()
        outcomes = score_estimates(ctx, scene, got, totals)
        bop_figures(ctx, scene, seen, got, totals.bop)
        got.seconds["evaluation"] = time.time() - t0
        for k, sec in got.seconds.items():
            totals.stage[k] = totals.stage.get(k, 0.0) + sec
        totals.rows += result_rows(seen, got, ctx.obj.obj_id)
        totals.scenes.append(SceneOutcome(scene.scene_id, got.estimates, outcomes, got.seconds))
    summary = _summary(ctx, totals, split, len(dirs), n_views)
    if "ours" in ctx.methods:
        summary["thresholds"] = thresholds(summary["methods"]["ours"], vc, data, split, len(dirs))
        summary["calibration"] = calibration(totals.tallies["ours"].scores, totals.tallies["ours"].tp)
        if vc.write_thresholds:
            write_thresholds(Path(run), summary["thresholds"], summary["calibration"])
    from binsight.report.report import write_report

    with atomic.staged_dir(out, mine="summary.json") as tmp:  # the whole report or none of it (disk full)
        if not oracle_only:
            name = bop_io.dataset_name(data, vc.bop_dataset)
            summary["results_file"] = bop_io.results_filename(vc.bop_method, name, split)
            cal = summary.get("calibration")
            bop_io.write_results_csv(tmp / summary["results_file"],
                                     [{**r, "score": calibrated(r["score"], cal)} for r in totals.rows])
        atomic.write_json(tmp / "summary.json", summary)
        atomic.write_text(tmp / "objects.csv", objects_csv(totals.tallies))
        write_report(tmp, summary, totals.tallies, totals.scenes, data, split, n_views, ctx.obj, vc.report_scenes)
    resume.remove(cache)
    log(format_table(summary))
    log(f"report: {out / 'index.html'}")
    return summary


def _estimated(ctx: Context, scene: TestScene, seen: TestScene, cache: Path, key: str) -> SceneEstimates:
    """The scene's estimates as a killed run of the same validation left them, or estimated now and kept."""
    parts = resume.load(cache, scene.scene_id, key)
    if parts is not None:
        return SceneEstimates(**parts)
    got = estimate_scene(ctx, scene, seen)
    resume.save(cache, scene.scene_id, key, {"estimates": got.estimates, "single_view": got.single_view,
                                             "ours_by_views": got.ours_by_views, "seconds": got.seconds})
    return got


def thresholds(ours: dict, vc: ValidateConfig, data: Path, split: str, n_scenes: int) -> dict:
    """Ours' accept and review thresholds on these scenes (precision >= validate.accept_precision and
    review_precision); an unreachable target gives no accept (None) or review at min_confidence."""
    accept = operating_point(ours.get("pr"), vc.accept_precision)
    review = operating_point(ours.get("pr"), vc.review_precision)
    return {"accept": accept["threshold"] if accept else None,
            "review": review["threshold"] if review else vc.min_confidence,
            "accept_precision": vc.accept_precision, "review_precision": vc.review_precision,
            "at_accept": accept, "at_review": review,
            "from": {"data": str(data.resolve()), "split": split, "scenes": n_scenes, "objects": ours["n_gt"]}}


def write_thresholds(run: Path, th: dict, cal: dict | None = None) -> None:
    """The thresholds and the confidence's calibration into RUN/model_card.json, which `binsight estimate` reads."""
    card_path = run / "model_card.json"
    atomic.remove_stale(run, card_path.name)  # the card a killed validation was writing
    card = json.loads(card_path.read_text())
    card["thresholds"], card["calibration"] = th, cal
    atomic.write_json(card_path, card)


def _context(vc: ValidateConfig, data: Path, run: str | Path | None, oracle_only: bool, baselines: bool,
             log) -> Context:
    """The Estimator (without networks if the oracle runs alone), the part and the methods."""
    if oracle_only:
        obj = load_object(data, 1, None, vc.error)
        est = Estimator(None, obj, vc, log)
    else:
        if run is None:
            raise BinsightError("--run is required unless --oracle-only", field="--run")
        est = Estimator.from_run(run, vc, data, log)
        obj = est.obj
    methods = [m for m in METHODS if (m == "ours" and not oracle_only) or m == "oracle"
               or (baselines and not oracle_only and m in ("single_view", "pose_fusion"))
               or (baselines and not oracle_only and m == "ppf" and vc.ppf.enabled)]
    return Context(vc, obj, est, methods, principal_axes(obj.points),
                   train_model(obj.mesh, vc.ppf, obj.diameter) if "ppf" in methods else None)


def _single_view_without_poses(ctx: Context, dirs: list[Path], log) -> None:
    """A dataset without cam_R_w2c/cam_t_w2c (optional in BOP) has no world frame the views share: only
    single-view runs on it, which is said; the oracle alone is refused."""
    for sd in dirs:
        cams = bop_io.read_scene_camera(sd / "scene_camera.json")
        im_id = next((i for i, c in sorted(cams.items()) if "cam_R_w2c" not in c), None)
        if im_id is None:
            continue
        if ctx.est.predictor is None:
            raise BinsightError("the oracle fuses views and needs cam_R_w2c/cam_t_w2c on every image",
                                file=sd / "scene_camera.json", field=f"{im_id}.cam_R_w2c")
        log(f"{sd / 'scene_camera.json'}: image {im_id} has no cam_R_w2c/cam_t_w2c; the multi-view methods need "
            "the camera poses, so only single-view runs")
        ctx.methods, ctx.ppf = ["single_view"], None  # PPF fuses the views' clouds too
        return


def _no_oracle_without_masks(ctx: Context, dirs: list[Path], log) -> None:
    """The oracle crops each part by its ground-truth mask; masks are optional in BOP, so a dataset
    without mask_visib/ is validated without the oracle, which is said (and refused if it is all)."""
    missing = next((sd / "mask_visib" for sd in dirs if not (sd / "mask_visib").is_dir()), None)
    if missing is None or "oracle" not in ctx.methods:
        return
    if ctx.est.predictor is None:
        raise BinsightError("the oracle needs the ground-truth masks (mask_visib/)", file=missing)
    log(f"{missing}: no ground-truth masks, so no oracle (the other methods do not read them)")
    ctx.methods = [m for m in ctx.methods if m != "oracle"]


def _scene_dirs(data: Path, split: str, vc: ValidateConfig) -> list[Path]:
    dirs = scene_dirs(data, split, vc.max_scenes)
    if vc.depth == "ideal":
        for sd in dirs:
            if not (sd / "depth_gt").is_dir():
                raise BinsightError(IDEAL_DEPTH_MISSING, file=sd / "depth_gt")
    return dirs


def estimate_scene(ctx: Context, scene: TestScene, seen: TestScene | None = None) -> SceneEstimates:
    """Every method of the run on one scene, on the same detections; the methods see `seen` (the scene
    with the camera poses a robot would report), the oracle the scene itself."""
    oracle_scene, scene = scene, seen or scene
    got = SceneEstimates()
    est, vc = ctx.est, ctx.vc
    dets = Detections()
    if est.predictor is not None:
        dets = est.detect(scene)
        got.seconds["inference"] = dets.seconds
    if "ours" in ctx.methods:
        t0 = time.time()
        got.estimates["ours"] = est.ours(scene, dets)
        got.seconds["ours"] = time.time() - t0
        V = len(scene.views)
        for n in _views_curve(vc.views_curve, V):
            got.ours_by_views[n] = got.estimates["ours"] if n == V else est.ours(scene, dets, n)
    if "single_view" in ctx.methods:
        t0 = time.time()
        got.single_view = est.single_view(scene, dets)
        got.seconds["single_view"] = time.time() - t0
    if "pose_fusion" in ctx.methods:
        t0 = time.time()
        got.estimates["pose_fusion"] = est.pose_fusion(scene, got.single_view)
        got.seconds["pose_fusion"] = time.time() - t0 + got.seconds["single_view"]
    if ctx.ppf is not None:
        _ppf_estimates(ctx, scene, got)
    if "oracle" in ctx.methods:
        t0 = time.time()
        obj = ctx.obj
        odets = []
        for v in range(len(oracle_scene.views)):
            odets += oracle_detections(oracle_scene, v, obj.keypoints, obj.obj_id, vc.oracle,
                                       vc.fusion.max_pixels_per_detection, vc.fusion.seed)
        got.estimates["oracle"] = est.refined(
            multi_view(oracle_scene.cameras(), odets, obj.keypoints, obj.index, obj.symmetries, est.params, est.twins),
            oracle_scene, range(len(oracle_scene.views)))
        got.seconds["oracle"] = time.time() - t0
    return got


def _ppf_estimates(ctx: Context, scene: TestScene, got: SceneEstimates) -> None:
    """The point-pair-feature baseline on all views' fused depth, then the refinement every method ends with."""
    pc, V = ctx.vc.ppf, len(scene.views)
    t0 = time.time()
    cams = scene.cameras()
    cloud = world_cloud(cams, [scene.depth_mm(v) for v in range(V)], pc.voxel_mm, pc.floor_mm)
    # Normals face the cameras: their mean centre is the viewpoint.
    eye = np.mean([-np.asarray(v.R_w2c).T @ np.asarray(v.t_w2c).reshape(3) for v in scene.views], axis=0)
    est = suppress_duplicates(ppf_estimates(ctx.ppf, cloud, eye, pc, V), 0.1 * ctx.obj.diameter)
    got.estimates["ppf"] = ctx.est.refined(est, scene, range(V))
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
        R_v, t_v = scene.truth_in_view(v)
        score_scene(totals.tallies["single_view"], _confident(e, vc.min_confidence),
                    Truth(R_v[gt_sel], t_v[gt_sel], ev_v, where, gt_places, rest), judge)
    truth = Truth(R_gt, t_gt, evaluated[gt_sel], {"scene_id": scene.scene_id}, gt_places, rest)
    return {m: score_scene(totals.tallies[m], _confident(got.estimates[m], vc.min_confidence), truth, judge)
            for m in ("ours", "pose_fusion", "ppf", "oracle") if m in got.estimates}


def bop_figures(ctx: Context, scene: TestScene, seen: TestScene, got: SceneEstimates,
                tallies: dict[str, bop_protocol.BopTally]) -> None:
    """Every method's estimates scored per image as BOP's protocol does, each in the camera frame the
    method believed (as the results CSV has them) against the image's ground truth."""
    obj = ctx.obj
    part = bop_protocol.Part(obj.points, obj.diameter, obj.symmetries, obj.error_type)
    sel = scene.obj_ids == obj.obj_id
    views = range(len(scene.views))
    per_view = {m: dict.fromkeys(views, e) for m, e in got.estimates.items()}
    if "single_view" in ctx.methods:  # every image, also one where it found nothing
        per_view["single_view"] = {v: got.single_view.get(v, []) for v in views}
    for m, views in per_view.items():
        tally = tallies.setdefault(m, bop_protocol.BopTally())
        for v, est in views.items():
            view = seen.views[v]
            R = np.array([view.R_w2c @ e.R for e in est]).reshape(-1, 3, 3)
            t = np.array([view.R_w2c @ e.t + view.t_w2c for e in est]).reshape(-1, 3)
            bop_protocol.add_image(tally, part, R, t, np.array([e.confidence for e in est]), scene.R_m2c[v][sel],
                                   scene.t_m2c[v][sel], scene.visib[v][sel], view.K, scene.width)


def result_rows(scene: TestScene, got: SceneEstimates, obj_id: int) -> list[dict]:
    """Ours' estimates as BOP results rows, one per estimate and image, in each image's camera frame;
    without ours (views without camera poses), each view's single-view estimates on its image.
    `time` is per image, as BOP's: the scene's network and method seconds over its views."""
    method = "ours" if "ours" in got.estimates else "single_view"
    took = (got.seconds.get("inference", 0.0) + got.seconds.get(method, 0.0)) / max(len(scene.views), 1)
    per_view = ({v: got.estimates["ours"] for v in range(len(scene.views))} if method == "ours"
                else got.single_view)
    rows = []
    for v, view in enumerate(scene.views):
        for e in per_view.get(v, []):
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
        "camera_error": vc.camera_error.model_dump() if vc.camera_error.active else None,
        "evaluated_objects": totals.n_objects,
        "methods": {m: totals.tallies[m].summary() for m in ctx.methods},
        "bop": {m: totals.bop[m].summary() for m in ctx.methods if m in totals.bop},
        "views_curve": {str(n): t.summary()["correct_detection_rate"] for n, t in sorted(totals.curve.items())},
        "seconds": totals.stage,
    }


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
            f"in {summary['scenes']} scenes\n{head}\n{line}\n{err_line}\n{ap}{rest_table(summary, ms)}"
            f"{threshold_line(summary.get('thresholds'))}{bop_line(summary)}")


def bop_line(summary: dict) -> str:
    """BOP's per-image protocol beside the table (binsight/evaluate/bop_protocol.py)."""
    bop = summary.get("bop") or {}
    if not bop:
        return ""
    cells = [f"{LABELS[m]} {b['ar_mssd']:.3f}/{b['ar_mspd']:.3f}/{100 * b['recall_add']:.1f}%"
             for m in METHODS if (b := bop.get(m))]
    n = next(iter(bop.values()))
    return (f"\nBOP protocol ({n['targets']} targets >= 10% visible in {n['images']} images), AR_MSSD/AR_MSPD/recall "
            "at 0.1 d: " + "; ".join(cells))


def threshold_line(th: dict | None) -> str:
    """Where ours' accept and review classes begin, and what they kept on these scenes."""
    if not th:
        return ""
    def part(name: str) -> str:
        at = th[f"at_{name}"]
        if at is None:
            return f"{name}: precision {th[f'{name}_precision']:.2f} not reached"
        return (f"{name} at confidence >= {at['threshold']:.3g} (precision {at['precision']:.3f}, "
                f"recall {at['recall']:.3f})")
    return "\nours' thresholds: " + "; ".join(part(n) for n in ("accept", "review"))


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
