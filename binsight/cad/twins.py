"""Near-symmetries of a part: 180° turns that look almost the same, as start poses for ICP.

A keypoint network can confuse the two ends of a part that looks nearly the same turned round (the
zigzag bracket from above); every RANSAC hypothesis is then flipped. Each turn kept here is applied
to every hypothesis and refined by ICP too, and the confidence picks among all (rust_core's
`twins`). Candidates: 180° about each principal axis of the surface, through the model origin (BOP:
the bounding-box centre); kept when the turned surface lies within `max_fraction` × diameter of
the original (mean nearest-neighbour distance, both ways).
"""

from __future__ import annotations

import numpy as np
import trimesh
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation

from binsight.cad.symmetry import about_point, rotation


def half_turn(axis: np.ndarray) -> np.ndarray:
    """4×4 rotation by 180° about an axis through the origin."""
    return about_point(rotation(axis, np.pi), np.zeros(3))


def near_symmetry_twins(
    mesh: trimesh.Trimesh, diameter: float, max_fraction: float, samples: int = 20_000
) -> np.ndarray:
    """(S, 4, 4) model-frame transforms, S may be 0."""
    if max_fraction <= 0:
        return np.zeros((0, 4, 4))
    pts, _ = trimesh.sample.sample_surface_even(mesh, samples, seed=1)
    tree = cKDTree(pts)
    _, _, axes = np.linalg.svd(pts - pts.mean(0), full_matrices=False)
    out = []
    for ax in axes:
        T = half_turn(ax)
        if surface_gap(pts, tree, T) <= max_fraction * diameter:
            out.append(T)
    return np.array(out).reshape(-1, 4, 4)


def axis_turns(mesh: trimesh.Trimesh, symmetries: dict | None, diameter: float, max_fraction: float, steps: int,
               samples: int = 20_000) -> np.ndarray:
    """(S, 4, 4) model-frame turns k/steps of a Cn axis's step, k = 1..steps-1, about that axis, for a
    part nearly of revolution about it (the surface turned by half the step within `max_fraction` x
    diameter); S may be 0."""
    axis = rotation_axis(symmetries)
    if axis is None or steps < 2 or max_fraction <= 0:
        return np.zeros((0, 4, 4))
    direction, point, step = axis
    pts, _ = trimesh.sample.sample_surface_even(mesh, samples, seed=1)
    if surface_gap(pts, cKDTree(pts), about_point(rotation(direction, step / 2), point)) > max_fraction * diameter:
        return np.zeros((0, 4, 4))
    return np.array([about_point(rotation(direction, k * step / steps), point) for k in range(1, steps)])


def axis_shifts(symmetries: dict | None, diameter: float, fractions: list[float]) -> np.ndarray:
    """(S, 4, 4) model-frame moves along a continuous symmetry's axis by ± each of `fractions` x
    diameter (a pipe's keypoints place it across its axis, not along it); S may be 0."""
    axes = [np.asarray(c["axis"], float) for c in (symmetries or {}).get("symmetries_continuous", [])]
    if not axes or diameter <= 0:
        return np.zeros((0, 4, 4))
    a = axes[0] / np.linalg.norm(axes[0])
    out = []
    for f in fractions:
        for sign in (-1.0, 1.0):
            T = np.eye(4)
            T[:3, 3] = sign * f * diameter * a
            out.append(T)
    return np.array(out).reshape(-1, 4, 4)


def rotation_axis(symmetries: dict | None) -> tuple[np.ndarray, np.ndarray, float] | None:
    """The axis of the smallest turn among a models_info entry's discrete symmetries: its direction, a
    point on it and the turn (rad); None without a proper turn."""
    best = None
    for m in (symmetries or {}).get("symmetries_discrete", []):
        S = np.asarray(m, float).reshape(4, 4)
        rv = Rotation.from_matrix(S[:3, :3]).as_rotvec()
        angle = float(np.linalg.norm(rv))
        if angle > 1e-3 and (best is None or angle < best[2]):
            point = np.linalg.lstsq(np.eye(3) - S[:3, :3], S[:3, 3], rcond=None)[0]  # on the axis
            best = (rv / angle, point, angle)
    return best


def surface_gap(pts: np.ndarray, tree: cKDTree, T: np.ndarray) -> float:
    """Mean nearest-neighbour distance between surface samples `pts` (indexed by `tree`) and the same
    samples moved by the 4x4 `T`, both ways."""
    moved = pts @ T[:3, :3].T + T[:3, 3]
    return 0.5 * (tree.query(moved)[0].mean() + cKDTree(moved).query(pts)[0].mean())
