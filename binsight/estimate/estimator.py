"""The Estimator: a run's networks and the method on views of one bin, without ground truth.

detector -> crops -> keypoint network (onnxruntime) -> rust_core association and fusion -> RANSAC ->
filtered ICP -> confidence; ours' second pass (binsight/pose/recrop.py) re-crops each estimate in the
views its group missed; every method ends with the depth refinement. Single-view (each view alone) and
pose-level fusion (single-view poses clustered) are the same Estimator with another `method`.
`validate` is this plus scoring, so both run one code path."""

from __future__ import annotations

import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np

import rust_core
from binsight.cad.twins import axis_shifts, axis_turns, near_symmetry_twins
from binsight.config.validate import ValidateConfig
from binsight.estimate.calibration import calibrated
from binsight.estimate.part import ObjectModel, load_run_object
from binsight.io.bop_scene import Capture
from binsight.io.errors import BinsightError
from binsight.pose.fusion import Estimate, depth_refined, fusion_params, multi_view, pose_fusion, single_view
from binsight.pose.recrop import Surface, recrop_boxes, refine, suppress_duplicates

Method = Literal["ours", "single_view", "pose_fusion"]
DECISIONS = ("accept", "review", "reject")


@dataclass(frozen=True)
class Thresholds:
    """Confidence thresholds of the decisions: accept at or above `accept` (None: none accepted, the run
    is not calibrated), review at or above `review`, reject below."""

    accept: float | None
    review: float

    def decide(self, confidence: float) -> str:
        if self.accept is not None and confidence >= self.accept:
            return "accept"
        return "review" if confidence >= self.review else "reject"


@dataclass(frozen=True)
class PoseEstimate:
    """One part found in the bin: its pose in the world frame (model -> world, mm), its confidence and
    decision, U_k at each of its keypoints (-ln of the heatmaps over its group's views, docs/method.md
    7.3; NaN where none of its detections sees it), and the im_ids of the views that support it."""

    obj_id: int
    R_m2w: np.ndarray
    t_m2w: np.ndarray
    confidence: float
    probability: float  # that it is correct, as validation measured it (evaluate/scoring.py calibration)
    decision: str
    keypoint_uncertainty: np.ndarray
    views: list[int]

    def to_json(self) -> dict[str, Any]:
        return {"obj_id": self.obj_id, "R_m2w": self.R_m2w.reshape(-1).tolist(), "t_m2w": self.t_m2w.tolist(),
                "confidence": self.confidence, "probability": self.probability,
                "decision": self.decision,
                "keypoint_uncertainty": [None if np.isnan(u) else float(u) for u in self.keypoint_uncertainty],
                "views": self.views}


@dataclass
class Detections:
    """The networks' output on a capture's views, as rust_core reads it, and the seconds they took."""

    items: list[dict] = field(default_factory=list)
    seconds: float = 0.0


def subsample(det: dict, max_pixels: int, rng: np.random.Generator) -> dict:
    """A deterministic subset of a detection's voting pixels (all of each kept pixel's votes)."""
    pix = np.asarray(det["pixels"])
    uniq = np.unique(pix)
    if len(uniq) <= max_pixels:
        return det
    keep = np.isin(pix, np.sort(rng.choice(uniq, max_pixels, replace=False)))
    return {**det, **{k: np.asarray(det[k])[keep] for k in ("candidates", "kp_index", "pixels", "points")}}


def network_detections(pred: dict, v: int, max_pixels: int, rng: np.random.Generator) -> list[dict]:
    """The predictor's detections on view v that cast votes, as rust_core.estimate_poses reads them."""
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


def card_thresholds(card: dict, vc: ValidateConfig, card_file: Path | None = None) -> Thresholds:
    """The decisions' thresholds a validation wrote into the run's model card; without one, nothing is
    accepted and review starts at validate.min_confidence."""
    t = card.get("thresholds") or {}
    accept, review = t.get("accept"), t.get("review", vc.min_confidence)
    for name, v in (("accept", accept), ("review", review)):
        if v is not None and not (isinstance(v, int | float) and np.isfinite(v) and v >= 0):
            raise BinsightError(f"expected a confidence >= 0, got {v!r}", file=card_file, field=f"thresholds.{name}")
    return Thresholds(accept, float(review))


class Estimator:
    """A run's networks with the method's settings (`validate` of a config) for one part."""

    def __init__(self, predictor: Any, obj: ObjectModel, vc: ValidateConfig, log=print) -> None:
        self.predictor, self.obj, self.vc = predictor, obj, vc
        self.params = fusion_params(vc.fusion)
        twins = near_symmetry_twins(obj.mesh, obj.diameter, vc.fusion.twin_max_fraction)
        if len(twins):
            log(f"near-symmetry twins: {len(twins)} (180-degree turns within {vc.fusion.twin_max_fraction} x diameter)")
        self.twins = twins if len(twins) else None
        dr = vc.depth_refine
        turns = axis_turns(obj.mesh, obj.symmetries, obj.diameter, dr.axis_turn_max_fraction, dr.axis_turns)
        if len(turns):
            log(f"nearly of revolution: each pose also refined from {len(turns)} turns about its axis")
        shifts = axis_shifts(obj.symmetries, obj.diameter, dr.axis_shift_fractions)
        if len(shifts):
            log(f"continuous symmetry: each pose also refined from {len(shifts)} moves along its axis")
        # Both are model-frame moves the refinement starts from (rust_core's `turns`), so they travel as one.
        turns = np.concatenate([turns, shifts]) if len(shifts) else turns
        self.turns = turns if len(turns) else None
        self.surface = Surface.of(obj.mesh, vc.recrop.surface_points)
        run = getattr(predictor, "run", None)
        self.thresholds = (card_thresholds(predictor.card, vc, run and Path(run) / "model_card.json")
                           if predictor is not None else Thresholds(None, 0.0))
        self.calibration = predictor.card.get("calibration") if predictor is not None else None
        # Seconds per stage over every call so far (bench/bench_estimate.py reads and resets it).
        self.seconds: dict[str, float] = {}

    @contextmanager
    def _timed(self, stage: str) -> Iterator[None]:
        t0 = time.perf_counter()
        try:
            yield
        finally:
            self.seconds[stage] = self.seconds.get(stage, 0.0) + time.perf_counter() - t0

    @classmethod
    def from_run(cls, run: str | Path, vc: ValidateConfig, data: str | Path, log=print) -> Estimator:
        """RUN's ONNX files and model card, the part from DATA/models (refused if it is another part)."""
        from binsight.infer.predictor import Predictor

        predictor = Predictor(Path(run), threads=vc.threads, det_threshold=vc.det_threshold)
        obj = load_run_object(Path(data), predictor.card, vc.error, Path(run) / "model_card.json")
        return cls(predictor, obj, vc, log)

    def estimate(self, capture: Capture, method: Method = "ours") -> list[PoseEstimate]:
        """The part's instances seen in `capture`, most confident first."""
        if method != "single_view" and not capture.posed:
            im_id = next(v.im_id for v in capture.views if not v.posed)
            raise BinsightError(f"{method} fuses views and needs every view's camera pose; image {im_id} has none "
                                "(single_view runs without)", field="method")
        dets = self.detect(capture)
        if method == "ours":
            est = self.ours(capture, dets)
        elif method == "single_view":
            est = [e for per_view in self.single_view(capture, dets).values() for e in per_view]
        elif method == "pose_fusion":
            est = self.pose_fusion(capture, self.single_view(capture, dets))
        else:
            raise BinsightError(f"unknown method {method!r}; one of ours, single_view, pose_fusion", field="method")
        return sorted((self.pose_estimate(capture, dets, e) for e in est), key=lambda p: -p.confidence)

    def detect(self, capture: Capture) -> Detections:
        """The networks on every view (the detection's voting pixels subsampled, seeded by the scene)."""
        vc = self.vc
        rng = np.random.default_rng([vc.fusion.seed, capture.scene_id])
        t0 = time.time()
        items: list[dict] = []
        for v, view in enumerate(capture.views):
            with self._timed("read images"):
                rgb, depth = capture.rgb(v), capture.depth_mm(v)
            pred = self.predictor.predict(rgb, depth, view.K, view.R_w2c, view.t_w2c, seconds=self.seconds)
            items += network_detections(pred, v, vc.fusion.max_pixels_per_detection, rng)
        return Detections(items, time.time() - t0)

    def ours(self, capture: Capture, dets: Detections, n: int | None = None) -> list[Estimate]:
        """Ours on the capture's first n views (None: all): keypoint-level fusion, then (if enabled) the
        re-crop pass and the depth refinement."""
        obj = self.obj
        n = len(capture.views) if n is None else n
        cams = capture.cameras()[:n]
        sub = [d for d in dets.items if d["view"] < n]
        with self._timed("fusion"):
            est = multi_view(cams, sub, obj.keypoints, obj.index, obj.symmetries, self.params, self.twins)
        if self.vc.recrop.enabled and est:
            with self._timed("re-crop"):
                est = self._recropped(capture, n, cams, sub, est)
        return self.refined(est, capture, range(n))

    def single_view(self, capture: Capture, dets: Detections) -> dict[int, list[Estimate]]:
        """Each view alone, refined on that view: per view index."""
        obj = self.obj
        with self._timed("fusion"):
            per_view = single_view(capture.cameras(), dets.items, obj.keypoints, obj.index, obj.symmetries,
                                   self.params, self.twins)
        return {v: self.refined(e, capture, [v]) for v, e in per_view.items()}

    def pose_fusion(self, capture: Capture, per_view: dict[int, list[Estimate]]) -> list[Estimate]:
        """The single-view poses clustered in the world frame, refined on all views."""
        fused = pose_fusion(per_view, self.obj.diameter, self.vc.pose_fusion_radius_fraction)
        return self.refined(fused, capture, range(len(capture.views)))

    def refined(self, est: list[Estimate], capture: Capture, views) -> list[Estimate]:
        """Every method's last step: depth refinement on the views the method used."""
        dr, obj = self.vc.depth_refine, self.obj
        views = list(views)
        grays = [capture.gray(v) for v in views] if dr.enabled and dr.edge_weight > 0 and est else None
        cams, depths = [capture.cameras()[v] for v in views], [capture.depth_mm(v) for v in views]
        with self._timed("refinement"):
            return depth_refined(est, cams, depths, grays, obj.mesh.vertices, obj.mesh.faces, dr, obj.diameter,
                                 self.turns)

    def pose_estimate(self, capture: Capture, dets: Detections, e: Estimate) -> PoseEstimate:
        """The public form of an estimate: world pose, decision, per-keypoint uncertainty, view im_ids."""
        kp = self.obj.keypoints
        u = np.full(len(kp), np.nan)
        if e.detections:
            own = [dets.items[i] for i in e.detections]  # only its group's: the binding reads every one it is given
            with self._timed("uncertainty"):
                got = rust_core.keypoint_uncertainty(capture.cameras(), own, np.arange(len(own)), kp @ e.R.T + e.t,
                                                     np.arange(len(kp)))
            u = np.where(np.asarray(got["n_views"]) > 0, np.asarray(got["u"], float), np.nan)
        return PoseEstimate(self.obj.obj_id, e.R, e.t, e.confidence, calibrated(e.confidence, self.calibration),
                            self.thresholds.decide(e.confidence), u,
                            [capture.views[v].im_id for v in e.views])

    def _recropped(self, capture: Capture, n: int, cams: list[dict], sub: list[dict],
                   est: list[Estimate]) -> list[Estimate]:
        """The second pass: re-crops where the group has no detection, fused again; duplicates dropped."""
        rc, vc, obj = self.vc.recrop, self.vc, self.obj
        boxes = recrop_boxes(est, capture.views[:n], capture.depth_mm, self.surface, rc, obj.diameter)
        rng = np.random.default_rng([vc.fusion.seed, capture.scene_id, n])
        recrops: dict[int, list[dict]] = {}
        for v, owned in sorted(boxes.items()):
            view = capture.views[v]
            pred = self.predictor.predict(capture.rgb(v), capture.depth_mm(v), view.K, view.R_w2c, view.t_w2c,
                                          boxes=np.array([b for _, b in owned]))
            # network_detections drops crops that cast no votes, so the estimate travels with each crop.
            for (i, _), d in zip(owned, pred["detections"], strict=True):
                for nd in network_detections({"detections": [d]}, v, vc.fusion.max_pixels_per_detection, rng):
                    recrops.setdefault(i, []).append(nd)
        est = refine(cams, sub, est, recrops, obj.keypoints, obj.index, obj.symmetries, self.params, self.twins)
        return suppress_duplicates(est, rc.duplicate_radius_fraction * obj.diameter)
