"""Keypoints that a part's symmetries permute, so that symmetric-equivalent poses carry the same
keypoint set and differ only in its labels (docs/method.md, section 1).

- no symmetry: farthest point sampling (FPS) over the surface, as PVNet;
- discrete group: FPS where each pick brings its whole orbit under the group;
- continuous symmetry: FPS as without symmetry, for now (only points on the axis are defined
  whatever the turn about it, and the fusion's Kabsch needs keypoints that are not collinear).
The model-frame centre is always the last keypoint.
"""

from __future__ import annotations

import numpy as np
import trimesh

from binsight.cad.figures import farthest_point_sampling, surface_samples
from binsight.cad.symmetry import Symmetries


def keypoints(mesh: trimesh.Trimesh, n: int, samples: int, seed: int, sym: Symmetries | None = None) -> np.ndarray:
    """(K, 3) mm: K = n, or for a discrete group the next whole number of orbits at or above n;
    then the centre."""
    pts = surface_samples(mesh, samples, seed)
    if sym is not None and sym.discrete and not sym.continuous:
        kp = orbit_keypoints(pts, [np.eye(4), *sym.discrete], n)
    else:
        kp = pts[farthest_point_sampling(pts, n)]
    return np.vstack([kp, np.zeros((1, 3))])


def orbit(p: np.ndarray, group: list[np.ndarray], tol: float) -> np.ndarray:
    """The distinct images of p under the group's 4x4 transforms."""
    out: list[np.ndarray] = []
    for T in group:
        q = T[:3, :3] @ p + T[:3, 3]
        if all(np.linalg.norm(q - o) > tol for o in out):
            out.append(q)
    return np.array(out)


def orbit_keypoints(pts: np.ndarray, group: list[np.ndarray], n: int) -> np.ndarray:
    """FPS over the surface where each pick adds its orbit, until there are at least n points."""
    tol = 1e-6 * float(np.ptp(pts, axis=0).max())
    first = int(np.argmax(((pts - pts.mean(axis=0)) ** 2).sum(1)))
    chosen: list[np.ndarray] = []
    d = np.full(len(pts), np.inf)
    nxt = first
    while len(chosen) < n:
        orb = orbit(pts[nxt], group, tol)
        chosen.extend(orb)
        for q in orb:
            d = np.minimum(d, ((pts - q) ** 2).sum(1))
        nxt = int(np.argmax(d))
    return np.array(chosen)
