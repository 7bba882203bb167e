"""One pose per appearance for a symmetric part: of the poses its symmetries make equivalent, the one
training labels keypoints with, so that crops that look the same get the same labels (Pitteri et
al., "On Object Symmetries and 6D Pose Estimation from Images", 3DV 2019)."""

from __future__ import annotations

import numpy as np

# With a continuous symmetry only the flip is chosen: the one that points the axis along this
# camera-frame direction. A generic one, so that no common pose (flat or on end, seen from above)
# sits on the boundary.
AXIS_REFERENCE = np.array([1.0, 2.0, 3.0]) / np.sqrt(14.0)


def canonical_symmetry(R_m2c: np.ndarray, discrete: list[np.ndarray]) -> np.ndarray:
    """The 4x4 model-frame symmetry S (identity included) whose pose R·S is nearest the identity
    rotation (largest trace): a function of the set of equivalent poses, so of the appearance."""
    group = [np.eye(4), *discrete]
    return group[int(np.argmax([np.trace(R_m2c @ S[:3, :3]) for S in group]))]


def canonical_flip(R_m2c: np.ndarray, axis: np.ndarray, discrete: list[np.ndarray]) -> np.ndarray:
    """For a continuous symmetry about `axis`: the flip among `discrete` (an element reversing the
    axis) when the pose's axis points away from AXIS_REFERENCE, else the identity."""
    if (R_m2c @ axis) @ AXIS_REFERENCE >= 0:
        return np.eye(4)
    return next((S for S in discrete if (S[:3, :3] @ axis) @ axis < 0), np.eye(4))


def permutes(keypoints: np.ndarray, S: np.ndarray, tol: float = 1e-3) -> bool:
    """Whether S maps the keypoint set onto itself (within tol × its spread)."""
    moved = keypoints @ S[:3, :3].T + S[:3, 3]
    d = np.linalg.norm(moved[:, None] - keypoints[None], axis=2)
    return bool((d.min(axis=1) <= tol * max(float(np.abs(keypoints).max()), 1e-9)).all())


def canonical_keypoints(keypoints: np.ndarray, R_m2c: np.ndarray, discrete: list[np.ndarray],
                        continuous: list[dict]) -> np.ndarray:
    """The model keypoints as the canonical pose places them, S·o_k, to be posed by (R, t). Keypoints
    the symmetries do not permute (chosen without them) keep the pose's own labels: a canonical pose
    would move them off the part's keypoints."""
    if not all(permutes(keypoints, S) for S in discrete):
        return keypoints
    if continuous:
        S = canonical_flip(R_m2c, np.asarray(continuous[0]["axis"], float), discrete)
    elif discrete:
        S = canonical_symmetry(R_m2c, discrete)
    else:
        return keypoints
    return keypoints @ S[:3, :3].T + S[:3, 3]
