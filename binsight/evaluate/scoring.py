"""Scoring estimates against the ground truth, bop_toolkit style (errors and matching in rust_core):
correct-detection rate at correct_fraction x diameter, the paper's green / yellow / red split,
mean errors of the correct detections, and the pooled precision-recall curve."""

from __future__ import annotations

from dataclasses import dataclass, field
from itertools import pairwise
from typing import Any

import numpy as np
from scipy.optimize import isotonic_regression

import rust_core
from binsight.cad.rest import RESTS
from binsight.pose.fusion import Estimate


@dataclass
class Tally:
    """Pooled over scenes (or views, for single-view) for one method."""

    n_gt: int = 0
    outcome: dict[str, int] = field(default_factory=lambda: {"green": 0, "yellow": 0, "red": 0})
    errors: dict[str, list[tuple[float, float]]] = field(default_factory=lambda: {"green": [], "yellow": [], "red": []})
    scores: list[float] = field(default_factory=list)  # of estimates not matched to an ignored ground truth
    tp: list[bool] = field(default_factory=list)
    uncertainty: dict[str, list[float]] = field(default_factory=lambda: {"green": [], "yellow": [], "red": []})
    # One row per evaluated ground truth (see OBJECT_COLUMNS), for who wants to see which parts fail.
    objects: list[dict] = field(default_factory=list)

    def summary(self) -> dict:
        n = max(self.n_gt, 1)
        pr = rust_core.precision_recall(self.scores, self.tp, self.n_gt) if self.scores and self.n_gt else None
        out = {
            "n_gt": self.n_gt,
            "correct_detection_rate": self.outcome["green"] / n,
            "share": {k: v / n for k, v in self.outcome.items()},
            "mean_error": {k: (list(np.mean(v, axis=0)) if v else None) for k, v in self.errors.items()},
            # The mean of the correct ones is the paper's figure; 0.1 d still counts a part turned tens
            # of degrees about its long axis as correct, and one such moves the mean by tenths of a mm.
            "median_error": {k: (list(np.median(v, axis=0)) if v else None) for k, v in self.errors.items()},
            "average_precision": float(pr["average_precision"]) if pr else 0.0,
            "n_estimates": len(self.scores),
        }
        if pr:
            out["pr"] = {"precision": pr["precision"].tolist(), "recall": pr["recall"].tolist(),
                         "thresholds": pr["thresholds"].tolist()}
            out["precision_at_recall"] = precision_at_recall(pr["precision"], pr["recall"])
        split = self.by_rest()
        if split:
            out["by_rest"] = split
        return out

    def by_rest(self) -> dict:
        """Correct-detection rate and the correct ones' mean and median (mm, deg) for each way the
        evaluated parts lie (binsight/cad/rest.py), from the per-object rows that carry a rest."""
        out = {}
        for r in RESTS:
            rows = [o for o in self.objects if o.get("rest") == r]
            if not rows:
                continue
            green = [(o["te_mm"], o["re_deg"]) for o in rows if o["outcome"] == "green"]
            out[r] = {"n_gt": len(rows), "correct_detection_rate": len(green) / len(rows),
                      "mean_error": list(np.mean(green, axis=0)) if green else None,
                      "median_error": list(np.median(green, axis=0)) if green else None}
        return out


# objects.csv: the estimate matched to each evaluated ground truth (green), else the closest one
# (yellow / red; errors empty when the method gave none). gt_index: the object's place in scene_gt;
# rest: how it lies (binsight/cad/rest.py).
OBJECT_COLUMNS = ("method", "scene_id", "im_id", "gt_index", "rest", "outcome", "te_mm", "re_deg", "confidence",
                  "uncertainty")


def objects_csv(tallies: dict[str, Tally]) -> str:
    """The per-object rows of every method's tally as CSV text (im_id only for single-view)."""
    def cell(v) -> str:
        if v is None or (isinstance(v, float) and not np.isfinite(v)):
            return ""
        return f"{v:.6g}" if isinstance(v, float) else str(v)

    lines = [",".join(OBJECT_COLUMNS)]
    for method, t in tallies.items():
        for row in t.objects:
            lines.append(",".join(cell({**row, "method": method}.get(c)) for c in OBJECT_COLUMNS))
    return "\n".join(lines) + "\n"


def precision_at_recall(precision: np.ndarray, recall: np.ndarray, levels=(0.1, 0.25, 0.5, 0.75, 0.8, 0.9)) -> dict:
    """Best precision reachable at each recall level (interpolated, as in average precision)."""
    out = {}
    for r in levels:
        ok = recall >= r - 1e-12
        out[f"{r:g}"] = float(precision[ok].max()) if ok.any() else None
    return out


@dataclass(frozen=True)
class Judge:
    """How estimates of one part are judged: its surface points and symmetries, and the error bounds."""

    model_points: np.ndarray
    diameter: float
    symmetries: Any  # rust_core's symmetry spec, or None
    error_type: str  # "add", "add_sym" or "adi"
    correct_fraction: float  # of the diameter: green
    coarse_fraction: float  # below this: yellow; above: red


@dataclass(frozen=True)
class Truth:
    """The ground truth of one scene (or one view) that estimates are judged against."""

    R: np.ndarray  # (G, 3, 3) model -> world
    t: np.ndarray  # (G, 3)
    evaluated: np.ndarray  # (G,) bool: counted in the rate
    where: dict | None = None  # e.g. {"scene_id": 3}: each evaluated object also adds a row to tally.objects
    gt_index: np.ndarray | None = None  # the rows' places in scene_gt (default: the same)
    rest: list[str] | None = None  # how each lies (binsight/cad/rest.py)

    def row(self, g: int) -> dict:
        r = {**(self.where or {}), "gt_index": int(self.gt_index[g]) if self.gt_index is not None else int(g)}
        return {**r, "rest": self.rest[g]} if self.rest is not None else r


def score_scene(tally: Tally, estimates: list[Estimate], truth: Truth, judge: Judge) -> list[str]:
    """Adds one scene (or one view) to the tally. Returns the outcome of each estimate
    ('green', 'yellow', 'red' or 'ignored') for drawing."""
    n_eval = int(truth.evaluated.sum())
    tally.n_gt += n_eval
    outcomes = ["red"] * len(estimates)
    if not estimates:
        tally.outcome["red"] += n_eval
        if truth.where is not None:
            tally.objects += [{**truth.row(g), "outcome": "red"} for g in np.nonzero(truth.evaluated)[0]]
        return outcomes
    if len(truth.R) == 0:
        for e in estimates:
            tally.scores.append(e.confidence)
            tally.tp.append(False)
            tally.uncertainty["red"].append(e.uncertainty)
        return outcomes
    R_est = np.array([e.R for e in estimates])
    t_est = np.array([e.t for e in estimates])
    scores = np.array([e.confidence for e in estimates])
    ev = rust_core.evaluate_scene(R_est, t_est, scores, truth.R, truth.t, judge.model_points, judge.diameter,
                                  judge.symmetries, judge.error_type, judge.correct_fraction)
    _tally_estimates(tally, outcomes, scores, ev["errors"], ev["matches"], truth, judge)
    _tally_truth(tally, estimates, R_est, t_est, ev["errors"], ev["matches"], truth, judge)
    return outcomes


def _tally_estimates(tally: Tally, outcomes: list[str], scores: np.ndarray, errors: np.ndarray, matches: np.ndarray,
                     truth: Truth, judge: Judge) -> None:
    """Each estimate's outcome and its point on the precision-recall curve."""
    for i, g in enumerate(matches):
        if g >= 0 and not truth.evaluated[g]:
            outcomes[i] = "ignored"  # an estimate of an object outside the evaluated set: not counted
            continue
        tally.scores.append(float(scores[i]))
        tally.tp.append(bool(g >= 0))
        if g >= 0:
            outcomes[i] = "green"
        elif errors[i].min() < judge.coarse_fraction * judge.diameter:
            outcomes[i] = "yellow"


def _tally_truth(tally: Tally, estimates: list[Estimate], R_est: np.ndarray, t_est: np.ndarray, errors: np.ndarray,
                 matches: np.ndarray, truth: Truth, judge: Judge) -> None:
    """Each evaluated object's outcome: its match (green), else the closest estimate (yellow / red)."""
    matched_gt = {int(g) for i, g in enumerate(matches) if g >= 0 and truth.evaluated[g]}
    for g in np.nonzero(truth.evaluated)[0]:
        if g in matched_gt:
            i = int(np.nonzero(matches == g)[0][0])
            kind = "green"
        else:
            i = int(np.argmin(errors[:, g]))
            kind = "yellow" if errors[i, g] < judge.coarse_fraction * judge.diameter else "red"
        tally.outcome[kind] += 1
        pe = rust_core.pose_errors(R_est[i], t_est[i], truth.R[g], truth.t[g], judge.model_points, judge.symmetries)
        tally.errors[kind].append((pe["te_sym"], pe["re_sym"]))
        tally.uncertainty[kind].append(estimates[i].uncertainty)
        if truth.where is not None:
            tally.objects.append({**truth.row(g), "outcome": kind, "te_mm": float(pe["te_sym"]),
                                  "re_deg": float(pe["re_sym"]), "confidence": float(estimates[i].confidence),
                                  "uncertainty": float(estimates[i].uncertainty)})


def operating_point(pr: dict | None, target: float) -> dict | None:
    """The lowest confidence threshold whose accepted estimates keep precision >= `target` (the most
    recall at that precision), from a summary's "pr" curve; None if no threshold reaches it."""
    if not pr:
        return None
    p, r, t = (np.asarray(pr[k], float) for k in ("precision", "recall", "thresholds"))
    ok = np.nonzero(p >= target)[0]
    if not len(ok):
        return None
    i = ok[np.argmax(r[ok])]
    return {"threshold": float(t[i]), "precision": float(p[i]), "recall": float(r[i])}


def calibration(scores: list[float], tp: list[bool]) -> dict | None:
    """P(correct | confidence) from pooled estimates and their outcomes: the monotone fit of the outcomes
    (isotonic regression), one knot per step at its mean confidence; None under two estimates."""
    if len(scores) < 2:
        return None
    order = np.argsort(scores, kind="stable")
    s, y = np.asarray(scores, float)[order], np.asarray(tp, float)[order]
    fit = isotonic_regression(y).x
    edges = np.r_[0, np.nonzero(np.diff(fit))[0] + 1, len(fit)]
    return {"confidence": [float(s[a:b].mean()) for a, b in pairwise(edges)],
            "probability": [float(fit[a]) for a in edges[:-1]], "estimates": len(s)}

