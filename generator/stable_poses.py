"""A part's stable resting poses on a plane, for starting drops in rare rests as often as in common ones."""

from __future__ import annotations

import numpy as np
import trimesh


def stable_rotations(vertices: np.ndarray, faces: np.ndarray, min_probability: float) -> list[np.ndarray]:
    """Rotations (model to world, z up) of the part's stable rests on a plane, most likely first, keeping
    those a random drop lands in with probability >= min_probability (trimesh's estimate on the convex
    hull, the shape the physics uses; deterministic: no sampling noise)."""
    mesh = trimesh.Trimesh(np.asarray(vertices, float), np.asarray(faces), process=False)
    transforms, probs = trimesh.poses.compute_stable_poses(mesh, sigma=0.0, n_samples=1)
    keep = [(float(p), np.asarray(t, float)[:3, :3]) for t, p in zip(transforms, probs, strict=True)
            if p >= min_probability]
    keep.sort(key=lambda x: -x[0])
    return [r for _, r in keep]


def resting_start(rng: np.random.Generator, rests: list[np.ndarray], tilt_deg: float) -> np.ndarray:
    """One of `rests` picked with equal odds, turned at random about the vertical, then tilted up to
    tilt_deg about a random horizontal axis (so the drop does not land exactly on a face)."""
    r = rests[int(rng.integers(len(rests)))]
    yaw = rng.uniform(0, 2 * np.pi)
    c, s = np.cos(yaw), np.sin(yaw)
    rz = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    phi = rng.uniform(0, 2 * np.pi)
    tilt = trimesh.transformations.rotation_matrix(
        np.radians(rng.uniform(0, tilt_deg)), [np.cos(phi), np.sin(phi), 0.0])[:3, :3]
    return tilt @ rz @ r


def matrix_to_quat_wxyz(r: np.ndarray) -> list[float]:
    m = np.eye(4)
    m[:3, :3] = r
    q = trimesh.transformations.quaternion_from_matrix(m)  # (w, x, y, z)
    return [float(x) for x in q / np.linalg.norm(q)]
