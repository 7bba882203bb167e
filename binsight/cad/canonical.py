"""One pose per appearance for a part with a discrete symmetry group: of the poses its symmetries
make equivalent, the one training labels keypoints with, so that crops that look the same get the
same labels (Pitteri et al., "On Object Symmetries and 6D Pose Estimation from Images", 3DV 2019)."""

from __future__ import annotations

import numpy as np


def canonical_symmetry(R_m2c: np.ndarray, discrete: list[np.ndarray]) -> np.ndarray:
    """The 4x4 model-frame symmetry S (identity included) whose pose R·S is nearest the identity
    rotation (largest trace): a function of the set of equivalent poses, so of the appearance."""
    group = [np.eye(4), *discrete]
    return group[int(np.argmax([np.trace(R_m2c @ S[:3, :3]) for S in group]))]


def canonical_keypoints(keypoints: np.ndarray, R_m2c: np.ndarray, discrete: list[np.ndarray],
                        continuous: list[dict]) -> np.ndarray:
    """The model keypoints as the canonical pose places them, S·o_k, to be posed by (R, t). Parts
    with a continuous symmetry keep their labels: no discrete choice makes them consistent."""
    if continuous or not discrete:
        return keypoints
    S = canonical_symmetry(R_m2c, discrete)
    return keypoints @ S[:3, :3].T + S[:3, 3]
