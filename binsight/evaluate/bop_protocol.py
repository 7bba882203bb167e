"""The BOP protocol's figures (bop_toolkit's eval_bop19_pose.py, localization), computed per image:
every instance at least 10% visible in that image is a target, an image's top `inst_count` estimates
by score are matched, and recall is averaged over BOP's thresholds (MSSD 0.05-0.5 d, MSPD 5-50 px at
a 640-px width) into AR_MSSD and AR_MSPD; beside them the recall at the table's error < 0.1 d.
Errors and matching in rust_core; VSD needs a renderer and is left out."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

import rust_core
from binsight.io import bop as bop_io
from binsight.io.targets import MIN_VISIB_FRACT

MSSD_TH = np.arange(0.05, 0.51, 0.05)  # x diameter
MSPD_TH = np.arange(5.0, 51.0, 5.0)  # px, at an image 640 px wide
ADD_TH = np.array([0.1])  # x diameter, the table's threshold


@dataclass
class BopTally:
    """Matched targets per threshold, pooled over images, for one method."""

    targets: int = 0
    images: int = 0
    hits: dict[str, np.ndarray] = field(default_factory=lambda: {"mssd": np.zeros(len(MSSD_TH), int),
                                                                  "mspd": np.zeros(len(MSPD_TH), int),
                                                                  "add": np.zeros(len(ADD_TH), int)})

    def summary(self) -> dict:
        n = max(self.targets, 1)
        return {"targets": self.targets, "images": self.images,
                "ar_mssd": float(np.mean(self.hits["mssd"] / n)), "ar_mspd": float(np.mean(self.hits["mspd"] / n)),
                "recall_add": float(self.hits["add"][0] / n),
                "recalls": {k: (self.hits[k] / n).tolist() for k in ("mssd", "mspd")}}  # per threshold


@dataclass
class Part:
    """What the errors need of the part."""

    points: np.ndarray
    diameter: float
    symmetries: dict | None
    error_type: str  # the table's: add, add_sym or adi


def _hits(scores: np.ndarray, errors: np.ndarray, thresholds: np.ndarray) -> np.ndarray:
    """Targets matched at each threshold (greedy by score, each target once; bop_toolkit's match_poses)."""
    if errors.size == 0:
        return np.zeros(len(thresholds), int)
    return np.array([(rust_core.match_poses(scores, errors, th) >= 0).sum() for th in thresholds])


def add_image(tally: BopTally, part: Part, R_est: np.ndarray, t_est: np.ndarray, scores: np.ndarray,
              R_gt: np.ndarray, t_gt: np.ndarray, visib: np.ndarray, K: np.ndarray, width: int) -> None:
    """One image: estimates and ground truth of the part in its camera frame, and each instance's visib_fract."""
    target = np.asarray(visib) >= MIN_VISIB_FRACT
    if not target.any():
        return  # not in test_targets_bop19.json: its estimates are not evaluated
    tally.images += 1
    tally.targets += int(target.sum())
    keep = np.argsort(-np.asarray(scores), kind="stable")[: int(target.sum())]
    if keep.size == 0:
        return
    R, t, s = np.asarray(R_est)[keep], np.asarray(t_est)[keep], np.asarray(scores, float)[keep]
    Rg, tg = np.asarray(R_gt)[target], np.asarray(t_gt)[target]
    d, sym = part.diameter, part.symmetries
    mssd = rust_core.error_matrix(R, t, Rg, tg, part.points, sym, "mssd", MSSD_TH[-1] * d)
    tally.hits["mssd"] += _hits(s, mssd / d, MSSD_TH)
    mspd = rust_core.error_matrix(R, t, Rg, tg, part.points, sym, "mspd", MSPD_TH[-1] * width / 640.0, K=K)
    tally.hits["mspd"] += _hits(s, mspd * 640.0 / width, MSPD_TH)
    add = rust_core.error_matrix(R, t, Rg, tg, part.points, sym, part.error_type, ADD_TH[-1] * d)
    tally.hits["add"] += _hits(s, add / d, ADD_TH)


def score_results(root: Path, split: str, rows: list[dict], parts: dict[int, Part]) -> dict[int, dict]:
    """A BOP results file's rows (bop_io.read_results_csv) scored on DATASET/SPLIT, per object id."""
    tallies = {o: BopTally() for o in parts}
    by_image: dict[tuple[int, int, int], list[dict]] = {}
    for r in rows:
        by_image.setdefault((r["scene_id"], r["im_id"], r["obj_id"]), []).append(r)
    cam_file = root / "camera.json"  # optional in BOP: else each scene's first depth image gives the width
    width = bop_io.read_camera(cam_file)["width"] if cam_file.is_file() else None
    for sd in sorted(p for p in (root / split).iterdir() if p.is_dir() and p.name.isdigit()):
        gt, info = bop_io.read_scene_gt(sd / "scene_gt.json"), bop_io.read_scene_gt_info(sd / "scene_gt_info.json")
        cams = bop_io.read_scene_camera(sd / "scene_camera.json")
        w = width or bop_io.read_depth_png(bop_io.depth_path(sd, min(cams)), 1.0).shape[1]
        for im_id, poses in sorted(gt.items()):
            for o, part in parts.items():
                sel = [i for i, g in enumerate(poses) if g["obj_id"] == o]
                est = by_image.get((int(sd.name), im_id, o), [])
                add_image(tallies[o], part, np.array([e["R"] for e in est]).reshape(-1, 3, 3),
                          np.array([e["t"] for e in est]).reshape(-1, 3), np.array([e["score"] for e in est]),
                          np.array([poses[i]["cam_R_m2c"] for i in sel]).reshape(-1, 3, 3),
                          np.array([poses[i]["cam_t_m2c"] for i in sel]).reshape(-1, 3),
                          np.array([info[im_id][i]["visib_fract"] for i in sel]), cams[im_id]["cam_K"], w)
    return {o: t.summary() for o, t in tallies.items()}
