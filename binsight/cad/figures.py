"""Figures of a part in its model frame: diameter, bounding box, area, volume, and FPS keypoints."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import trimesh
from scipy.spatial import ConvexHull


@dataclass(frozen=True)
class Figures:
    diameter: float
    bbox_min: tuple[float, float, float]
    bbox_size: tuple[float, float, float]
    area: float
    volume: float | None


def diameter(vertices: np.ndarray) -> float:
    """Largest distance between two vertices; exact, since both ends are convex-hull vertices."""
    pts = np.asarray(vertices, dtype=np.float64)
    try:
        hull_pts = pts[ConvexHull(pts).vertices]
    except Exception:  # degenerate (flat) input: fall back to all points
        hull_pts = pts
    best = 0.0
    chunk = 2048
    for i in range(0, len(hull_pts), chunk):
        a = hull_pts[i : i + chunk]
        d2 = ((a[:, None, :] - hull_pts[None, :, :]) ** 2).sum(-1)
        best = max(best, float(d2.max()))
    return float(np.sqrt(best))


def figures(mesh: trimesh.Trimesh) -> Figures:
    v = np.asarray(mesh.vertices)
    lo, hi = v.min(axis=0), v.max(axis=0)
    return Figures(
        diameter=diameter(v),
        bbox_min=tuple(float(x) for x in lo),
        bbox_size=tuple(float(x) for x in hi - lo),
        area=float(mesh.area),
        volume=float(abs(mesh.volume)) if mesh.is_watertight else None,
    )


def surface_samples(mesh: trimesh.Trimesh, count: int, seed: int) -> np.ndarray:
    pts, _ = trimesh.sample.sample_surface(mesh, count, seed=seed)
    return np.asarray(pts, dtype=np.float64)


def farthest_point_sampling(points: np.ndarray, k: int) -> np.ndarray:
    """Indices of k points, each the farthest from those already chosen.

    Starts from the point farthest from the centroid so the result depends only on the points.
    """
    pts = np.asarray(points, dtype=np.float64)
    if k > len(pts):
        raise ValueError(f"cannot pick {k} keypoints from {len(pts)} points")
    first = int(np.argmax(((pts - pts.mean(axis=0)) ** 2).sum(1)))
    chosen = [first]
    d = ((pts - pts[first]) ** 2).sum(1)
    for _ in range(k - 1):
        nxt = int(np.argmax(d))
        chosen.append(nxt)
        d = np.minimum(d, ((pts - pts[nxt]) ** 2).sum(1))
    return np.asarray(chosen)
