"""The pose estimators compared by validation, all on the same detections and the same geometry:

- multi_view ("ours"): keypoint-level fusion over all views (rust_core.estimate_poses);
- single_view: the same call with one view at a time;
- pose_fusion: single-view poses moved to the world frame, clustered, best score kept (CosyPose-like
  with known cameras);
- depth_refined: the last step of each, every pose polished against the depth of the views it uses,
  and the estimates it brings onto one part merged.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

import rust_core
from binsight.config.validate import DepthRefineConfig, FusionConfig


@dataclass
class Estimate:
    R: np.ndarray  # model -> world
    t: np.ndarray
    confidence: float
    uncertainty: float
    rmse: float
    inlier_fraction: float
    views: list[int]  # the views whose detections produced it
    # Those detections: indices into the detection list of the call that produced it.
    detections: list[int] = field(default_factory=list)
    # The depth refinement's support of the pose (rust_core.refine_depth, with its search on); None before it.
    support: float | None = None


# Config key -> rust_core.PoseParams field. The config's defaults equal the Rust defaults (a test checks).
POSE_PARAMS = {
    "assoc_radius_mm": "assoc_radius",
    "ransac_iterations": "iterations",
    "top_k": "top_k",
    "seed": "seed",
    "views": "views",
    "cloud_keep_fraction": "cloud_keep_fraction",
    "icp_max_corr_dist_mm": "max_corr_dist",
    "icp_max_points": "max_points",
    "icp_max_iterations": "max_iterations",
    "icp_hypotheses": "icp_hypotheses",
    "icp_first_iterations": "icp_first_iterations",
    "icp_finalists": "icp_finalists",
    "icp_coarse_points": "coarse_points",
    "w_kp": "w_kp",
    "w_rmse": "w_rmse",
    "w_outlier": "w_outlier",
}

# Config key -> rust_core.DepthRefineParams field; `enabled`, `duplicate_radius_fraction`, `band_diameter_mm`
# and the axis turns' two are Python's.
DEPTH_REFINE_PARAMS = {
    "iterations": "iterations", "tau_start_mm": "tau_start", "tau_end_mm": "tau_end", "shrink": "shrink",
    "kernel_scale": "kernel_scale", "min_pixels": "min_pixels", "edge_weight": "edge_weight",
    "edge_reach_px": "edge_reach_px", "edge_kernel_px": "edge_kernel_px", "edge_min_gradient": "edge_min_gradient",
    "edge_occlusion_mm": "edge_occlusion_mm", "edge_sigma_px": "edge_sigma_px",
    "keep_last_supported": "keep_last_supported", "search_steps": "search_steps",
    "search_step_deg": "search_step_deg", "search_shift_mm": "search_shift_mm",
    "search_refine_each": "search_refine_each", "search_below_pixels": "search_below_pixels",
    "search_rounds": "search_rounds", "search_margin": "search_margin",
    "search_margin_fraction": "search_margin_fraction", "search_iterations": "search_iterations",
    "search_outline_weight": "search_outline_weight", "search_outline_focal_px": "search_outline_focal_px",
    "search_finalists": "search_finalists", "search_crease_weight": "search_crease_weight",
    "search_crease_deg": "search_crease_deg", "crease_weight": "crease_weight",
    "crease_focal_px": "crease_focal_px", "crease_clear_px": "crease_clear_px",
}


def fusion_params(f: FusionConfig) -> rust_core.PoseParams:
    """rust_core.estimate_poses's parameters from `validate.fusion`."""
    return rust_core.PoseParams(**{field: getattr(f, key) for key, field in POSE_PARAMS.items()})


def multi_view(cameras: list[dict], detections: list[dict], keypoints: np.ndarray, model: rust_core.ModelIndex,
               symmetries, params: rust_core.PoseParams, twins: np.ndarray | None = None,
               groups: list[dict] | None = None) -> list[Estimate]:
    """Keypoint-level fusion over the cameras (rust_core.estimate_poses); `groups` fuses given
    associations instead of associating."""
    if not detections:
        return []
    out = rust_core.estimate_poses(cameras, detections, keypoints, model, symmetries, params, twins, groups)
    return [
        Estimate(
            R=np.asarray(o["R"]), t=np.asarray(o["t"]), confidence=float(o["confidence"]),
            uncertainty=float(o["uncertainty"]), rmse=float(o["rmse"]), inlier_fraction=float(o["inlier_fraction"]),
            views=sorted({int(detections[i]["view"]) for i in o["detections"]}),
            detections=[int(i) for i in o["detections"]],
        )
        for o in out
    ]


def single_view(cameras: list[dict], detections: list[dict], keypoints, model, symmetries,
                params: rust_core.PoseParams, twins: np.ndarray | None = None) -> dict[int, list[Estimate]]:
    """Each view alone: its candidates, its heatmaps, its cloud (detections: indices into `detections`)."""
    per_view: dict[int, list[Estimate]] = {}
    for v, cam in enumerate(cameras):
        index = [i for i, d in enumerate(detections) if d["view"] == v]
        est = multi_view([cam], [{**detections[i], "view": 0} for i in index], keypoints, model, symmetries, params,
                         twins)
        for e in est:
            e.views, e.detections = [v], [index[j] for j in e.detections]
        per_view[v] = est
    return per_view


def pose_fusion(per_view: dict[int, list[Estimate]], diameter: float, radius_fraction: float) -> list[Estimate]:
    """Greedy clustering of world-frame single-view poses by position, best score first; each cluster
    keeps its best-scored pose and records how many views supported it."""
    pool = sorted((e for est in per_view.values() for e in est), key=lambda e: -e.confidence)
    radius = radius_fraction * diameter
    clusters: list[Estimate] = []
    for e in pool:
        for c in clusters:
            if np.linalg.norm(e.t - c.t) < radius:
                c.views = sorted(set(c.views) | set(e.views))
                break
        else:
            clusters.append(Estimate(e.R, e.t, e.confidence, e.uncertainty, e.rmse, e.inlier_fraction, list(e.views)))
    return clusters


def depth_refine_params(cfg: DepthRefineConfig, diameter: float = 0.0,
                        search: bool = True) -> rust_core.DepthRefineParams:
    """rust_core.refine_depth's parameters from `validate.depth_refine`, the bands scaled to a part
    of `diameter` mm (0 = as configured); `search=False`: the turn search only where the pose's own
    refinement fails."""
    kw = {field: getattr(cfg, key) for key, field in DEPTH_REFINE_PARAMS.items()}
    scale = band_scale(cfg.band_diameter_mm, diameter)
    kw["tau_start"], kw["tau_end"] = cfg.tau_start_mm * scale, cfg.tau_end_mm * scale
    # "barely seen" is relative to the part's image area, which goes with its diameter squared
    kw["search_below_pixels"] = round(cfg.search_below_pixels * scale**2) if search else 1
    kw["edge_kernel_px"] = cfg.edge_kernel_px * edge_scale(cfg.band_diameter_mm, diameter)
    return rust_core.DepthRefineParams(**kw)


def band_scale(reference_mm: float | None, diameter: float) -> float:
    """The refinement bands' factor for a part of `diameter` mm: a band of the bracket's 5 mm takes in
    the neighbours of a 17 mm nut in a pile, so bands shrink with parts below `reference_mm`."""
    if reference_mm is None or diameter <= 0:
        return 1.0
    return min(1.0, diameter / reference_mm)


def edge_scale(reference_mm: float | None, diameter: float) -> float:
    """The edge search's factor (Tukey scale, and so its reach) for a part of `diameter` mm: a start's
    error grows with the part's size, so the search widens with parts above `reference_mm`."""
    if reference_mm is None or diameter <= 0:
        return 1.0
    return max(1.0, diameter / reference_mm)


def refine_views(cameras: list[dict], depths: list[np.ndarray], grays: list[np.ndarray] | None) -> list[dict]:
    """rust_core.refine_depth's views: camera, depth and (for the silhouette term) the grey image."""
    grays = [None] * len(cameras) if grays is None else grays
    return [{**cam, "depth": d, "gray": g} for cam, d, g in zip(cameras, depths, grays, strict=True)]


def depth_refined(estimates: list[Estimate], cameras: list[dict], depths: list[np.ndarray],
                  grays: list[np.ndarray] | None, mesh_vertices: np.ndarray, mesh_faces: np.ndarray,
                  cfg: DepthRefineConfig, diameter: float = 0.0, turns: np.ndarray | None = None) -> list[Estimate]:
    """Each pose refined against the sensor depth of `cameras` and the edges of their grey images
    (rust_core.refine_depth; None: depth only), and from itself composed with each of `turns` (model
    frame, binsight/cad/twins.py axis_turns and axis_shifts), the best supported kept; a pose the
    refinement cannot use (too few agreeing pixels) stays. Confidences are the method's own. Estimates
    the refinement brings within `depth_refine.duplicate_radius_fraction` x `diameter` of one another
    are then merged (merge_duplicates; diameter 0 = never). Poses far less confident than the best are
    refined without the turn search (search_worthy): measured, nearly all are wrong estimates, and their
    search took most of the refinement's time (docs/method.md 7.8)."""
    if not cfg.enabled or not estimates:
        return estimates
    views = refine_views(cameras, depths, grays)
    searched = search_worthy([e.confidence for e in estimates], cfg.search_min_confidence_ratio)
    out: list[dict] = [{}] * len(estimates)
    for search in (True, False):
        todo = [i for i, s in enumerate(searched) if s == search]
        if todo:
            poses = [(estimates[i].R, estimates[i].t) for i in todo]
            got = rust_core.refine_depth(views, mesh_vertices, mesh_faces, poses,
                                         depth_refine_params(cfg, diameter, search), turns)
            for i, r in zip(todo, got, strict=True):
                out[i] = r
    refined = [replace(e, R=np.asarray(r["R"]), t=np.asarray(r["t"]), support=r["support"]) if r["success"] else e
               for e, r in zip(estimates, out, strict=True)]
    return merge_duplicates(refined, cfg.duplicate_radius_fraction * diameter)


def search_worthy(confidences: list[float], ratio: float) -> list[bool]:
    """Which poses get the turn search: those at least `ratio` times as confident as the most confident."""
    best = max(confidences, default=0.0)
    return [c >= ratio * best for c in confidences]


def merge_duplicates(estimates: list[Estimate], radius: float) -> list[Estimate]:
    """Estimates whose positions lie within `radius` of one another are one part: the pose best
    supported by the refinement stays (unsupported last, then the more confident), with the highest
    confidence among them and all their views. In the input order of the poses kept; radius 0 = all."""
    if radius <= 0 or len(estimates) < 2:
        return estimates
    rank = sorted(range(len(estimates)), key=lambda i: (estimates[i].support is None,
                                                         -(estimates[i].support or 0.0), -estimates[i].confidence))
    groups: dict[int, list[int]] = {}  # kept estimate (best ranked first) -> the estimates it stands for
    for i in rank:
        k = next((k for k in groups if np.linalg.norm(estimates[i].t - estimates[k].t) < radius), i)
        groups.setdefault(k, []).append(i)
    out = []
    for k in sorted(groups):
        group = [estimates[i] for i in groups[k]]
        if len(group) == 1:
            out.append(estimates[k])
            continue
        out.append(replace(estimates[k], confidence=max(e.confidence for e in group),
                           views=sorted({v for e in group for v in e.views}),
                           detections=sorted({d for e in group for d in e.detections})))
    return out
