"""Keypoints that a part's symmetries permute, so that symmetric-equivalent poses carry the same
keypoint set and differ only in its labels (docs/method.md, section 1).

- no symmetry: farthest point sampling (FPS) over the surface, as PVNet;
- discrete group: FPS where each pick brings its whole orbit under the group;
- continuous symmetry: four points on the axis (only they are defined whatever the turn about it),
  symmetric about its offset, so that a flip swaps them in pairs; the fusion fits a line to them
  (rust_core's `rigid_fit`) and leaves the turn about it to ICP.
The model-frame centre is always the last keypoint.
"""

from __future__ import annotations

import numpy as np
import trimesh

from binsight.cad.figures import farthest_point_sampling, surface_samples
from binsight.cad.symmetry import Symmetries


def keypoints(mesh: trimesh.Trimesh, n: int, samples: int, seed: int, sym: Symmetries | None = None) -> np.ndarray:
    """(K, 3) mm: K = n, for a discrete group the next whole number of orbits at or above n, for a
    continuous symmetry 4 on its axis; then the centre."""
    pts = surface_samples(mesh, samples, seed)
    if sym is not None and sym.continuous:
        kp = axis_keypoints(pts, sym.continuous[0])
    elif sym is not None and sym.discrete:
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


def axis_keypoints(pts: np.ndarray, axis: dict) -> np.ndarray:
    """Four points on the symmetry axis, evenly over the surface's extent along it and symmetric
    about the offset; none at the offset, where the centre keypoint lies."""
    a = np.asarray(axis["axis"], float)
    a /= np.linalg.norm(a)
    c = np.asarray(axis["offset"], float)
    reach = float(np.abs((pts - c) @ a).max())
    return c + np.outer(np.linspace(-reach, reach, 4), a)
