"""`binsight estimate`: a run on a captured BOP scene folder (no ground truth) -> OUT/METHOD_DATASET-SPLIT.csv
(BOP results, camera frame), OUT/poses.json (world frame) and OUT/overlay/IM_ID.png per view."""

from __future__ import annotations

import time
from pathlib import Path

import cv2
import numpy as np

from binsight.config.schema import Config
from binsight.estimate.estimator import DECISIONS, Estimator
from binsight.io import atomic
from binsight.io import bop as bop_io
from binsight.io.bop_scene import load_capture
from binsight.io.errors import BinsightError
from binsight.report.overlay import outline_overlay


def estimate_scene_folder(cfg: Config, run: Path, scene: Path, out: Path, data: Path | None = None,
                          method: str = "ours", log=print) -> dict:
    """Estimates the scene at SCENE with RUN; writes OUT's files, all or none; returns poses.json's content.
    DATA: the dataset whose models/ hold the part (None: the scene's own, two folders up)."""
    if not (scene / "scene_camera.json").is_file():
        raise BinsightError("not a BOP scene folder (no scene_camera.json)", file=scene / "scene_camera.json")
    data = scene.resolve().parents[1] if data is None else data
    vc = cfg.validation
    capture = load_capture(scene, vc.views, require_pose=method != "single_view")
    estimator = Estimator.from_run(run, vc, data, log)
    t0 = time.time()
    poses = estimator.estimate(capture, method)  # type: ignore[arg-type]
    seconds = time.time() - t0
    if estimator.thresholds.accept is None:
        log("the run has no calibrated accept threshold (run `binsight validate` on it first): nothing is accepted")
    split = scene.resolve().parent.name
    name = bop_io.dataset_name(data, vc.bop_dataset)
    results = out / bop_io.results_filename(vc.bop_method, name, split)
    rows = [{"scene_id": capture.scene_id, "im_id": view.im_id, "obj_id": p.obj_id, "score": p.probability,
             "R": view.R_w2c @ p.R_m2w, "t": view.R_w2c @ p.t_m2w + view.t_w2c,
             "time": seconds / len(capture.views)} for p in poses for view in capture.views]
    doc = {"scene": str(scene.resolve()), "run": str(Path(run).resolve()), "method": method,
           "frame": "world (scene_camera.json's cam_R_w2c/cam_t_w2c); model -> world, mm" if capture.posed else
           "the camera frame of each estimate's one view (scene_camera.json gives no cam_R_w2c); model -> camera, mm",
           "thresholds": {"accept": estimator.thresholds.accept, "review": estimator.thresholds.review},
           "seconds": seconds, "counts": {d: sum(p.decision == d for p in poses) for d in DECISIONS},
           "estimates": [p.to_json() for p in poses]}
    verts, faces = np.asarray(estimator.obj.mesh.vertices), np.asarray(estimator.obj.mesh.faces)
    drawn = [(p.R_m2w, p.t_m2w, p.decision) for p in poses]
    with atomic.staged_dir(out, mine="poses.json") as tmp:  # all of OUT or nothing, replacing an earlier OUT
        bop_io.write_results_csv(tmp / results.name, rows)
        atomic.write_json(tmp / "poses.json", doc)
        for v, view in enumerate(capture.views):
            img = outline_overlay(capture.rgb(v), view.K, view.R_w2c, view.t_w2c, drawn, verts, faces)
            ok, buf = cv2.imencode(".png", img)
            if not ok:
                raise BinsightError("could not encode the overlay", file=out / "overlay" / f"{view.im_id:06d}.png")
            atomic.write_bytes(tmp / "overlay" / f"{view.im_id:06d}.png", buf.tobytes())
    counts = ", ".join(f"{n} {d}" for d, n in doc["counts"].items())
    log(f"{len(poses)} estimates ({counts}) in {seconds:.1f} s; wrote {results}, {out / 'poses.json'}, "
        f"{out / 'overlay'}/")
    return doc
