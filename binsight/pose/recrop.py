"""The second pass of ours: pose-guided re-crops.

Each first-pass estimate is projected into every view. Where enough of it is visible (its front-facing
surface not hidden behind the measured depth), the keypoint network runs on a crop around the visible
projection, and the estimate's group gets those crops for the views it had no detection in. The group
is then fused again as one object (rust_core.estimate_poses with `groups`, no association). Finally,
estimates whose centres lie closer than a radius keep only the most confident one: after the second
pass, the groups of one object converge onto the same pose.

Why: in bins the detector's boxes cover only 30-60% of a part in some views (shifted onto
neighbours), so those views' centre votes do not associate and the part is fused from 1-2 views.
The first pass's pose is good enough to say where the part is in the others.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
import trimesh

import rust_core
from binsight.config.validate import RecropConfig
from binsight.pose.fusion import Estimate, multi_view


@dataclass(frozen=True)
class Surface:
    """Model-frame surface samples and their outward normals, for the visibility test."""

    points: np.ndarray  # (N, 3) mm
    normals: np.ndarray  # (N, 3)

    @staticmethod
    def of(mesh: trimesh.Trimesh, n: int, seed: int = 0) -> Surface:
        pts, fi = trimesh.sample.sample_surface_even(mesh, n, seed=seed)
        return Surface(np.asarray(pts, float), np.asarray(mesh.face_normals[fi], float))


def visible_box(
    surface: Surface, R_m2c: np.ndarray, t_m2c: np.ndarray, K: np.ndarray, depth_mm: np.ndarray, occlusion_tol_mm: float
) -> tuple[float, np.ndarray | None]:
    """(visible fraction, BOP box [x, y, w, h] of the visible projection, or None) of a posed model.

    A front-facing sample is hidden when it falls outside the image or when the measured depth at its
    pixel is valid and nearer than the sample by more than `occlusion_tol_mm`; invalid depth (holes on
    shiny parts) hides nothing. The box spans the 1st-99th percentile of the visible samples, so a few
    stray samples at a depth edge do not widen it.
    """
    X = surface.points @ R_m2c.T + t_m2c
    front = ((surface.normals @ R_m2c.T) * X).sum(axis=1) < 0
    X = X[front & (X[:, 2] > 1e-6)]
    n_front = int(front.sum())
    if n_front == 0 or len(X) == 0:
        return 0.0, None
    uv = X @ K.T
    uv = uv[:, :2] / uv[:, 2:3]
    h, w = depth_mm.shape
    col, row = np.round(uv[:, 0]).astype(np.int64), np.round(uv[:, 1]).astype(np.int64)
    inside = (col >= 0) & (col < w) & (row >= 0) & (row < h)
    d = np.zeros(len(X))
    d[inside] = depth_mm[row[inside], col[inside]]
    visible = inside & ~((d > 0) & (X[:, 2] > d + occlusion_tol_mm))
    frac = float(visible.sum()) / n_front
    if visible.sum() < 10:
        return frac, None
    x0, x1 = np.percentile(uv[visible, 0], [1, 99])
    y0, y1 = np.percentile(uv[visible, 1], [1, 99])
    # Pixel centres are at integers, so a pixel spans +-0.5 around its centre (BOP box convention).
    return frac, np.array([x0 - 0.5, y0 - 0.5, x1 - x0 + 1.0, y1 - y0 + 1.0])


def recrop_boxes(
    estimates: list[Estimate], views: list, depth, surface: Surface, cfg: RecropConfig, diameter: float
) -> dict[int, list[tuple[int, np.ndarray]]]:
    """Per view index: (estimate index, box) for every estimate visible enough there and missing from its
    group. `depth(v)` gives view v's depth in mm."""
    tol = cfg.occlusion_tol_fraction * diameter
    out: dict[int, list[tuple[int, np.ndarray]]] = {}
    for i, e in enumerate(estimates):
        for v, view in enumerate(views):
            if v in e.views:
                continue
            frac, box = visible_box(surface, view.R_w2c @ e.R, view.R_w2c @ e.t + view.t_w2c, view.K, depth(v), tol)
            if box is not None and frac >= cfg.min_visible_fraction:
                out.setdefault(v, []).append((i, box))
    return out


def refine(cams: list[dict], dets: list[dict], estimates: list[Estimate], recrops: dict[int, list[dict]],
           keypoints: np.ndarray, model, symmetries, params: rust_core.PoseParams,
           twins: np.ndarray | None = None) -> list[Estimate]:
    """Each estimate's group plus its re-crops (`recrops[i]`), fused as one object, with the estimate's
    own pose as one more ICP start: the confidence on all the group's views then chooses between the
    new hypotheses and the old pose, so a re-crop pass never trades a good pose for a worse one it
    scores lower. An estimate without re-crops, or whose group yields no pose, stays as it was. The fused
    estimates keep their first-pass detections (indices into `dets`) and gain the re-crops' views."""
    todo = [i for i, e in enumerate(estimates) if recrops.get(i) and e.detections]
    if not todo:
        return list(estimates)
    # Only the groups' own detections travel to rust_core (each belongs to one first-pass group).
    members: list[dict] = []
    groups = []
    for i in todo:
        e, start = estimates[i], len(members)
        members += [dets[j] for j in e.detections] + recrops[i]
        groups.append({"detections": list(range(start, len(members))), "R": e.R, "t": e.t})
    fused = multi_view(cams, members, keypoints, model, symmetries, params, twins, groups)
    by_group = {tuple(e.detections): e for e in fused}
    out = list(estimates)
    for i, g in zip(todo, groups, strict=True):
        if tuple(g["detections"]) in by_group:  # the first pass's detections, not the fused list's
            out[i] = replace(by_group[tuple(g["detections"])], detections=list(estimates[i].detections))
    return out


def suppress_duplicates(estimates: list[Estimate], radius: float) -> list[Estimate]:
    """Most confident first; an estimate whose position is within `radius` of a kept one is dropped."""
    kept: list[Estimate] = []
    for e in sorted(estimates, key=lambda e: -e.confidence):
        if all(np.linalg.norm(e.t - k.t) >= radius for k in kept):
            kept.append(e)
    return kept
