"""How a part lies in the bin: which of its principal axes points most nearly up (the world's z, the
bin floor's normal). The validation splits its figures by it because a part standing on edge shows the
stereo sensor steep, mirror-like faces, and its depth is mostly the projector's pattern reflected."""

from __future__ import annotations

import numpy as np

# By the principal axis that points up, largest spread first: a part with its longest axis up stands
# on end, with its smallest (its thickness) up lies flat, with the middle one up stands on edge.
RESTS = ("on end", "on edge", "flat")


def principal_axes(points: np.ndarray) -> np.ndarray:
    """(3, 3) rows: the model's principal axes, largest spread first."""
    return np.linalg.svd(points - points.mean(0), full_matrices=False)[2]


def resting_axis(R_m2w: np.ndarray, axes: np.ndarray) -> int:
    """Index of the principal axis nearest the world's up at the model-to-world rotation R_m2w."""
    return int(np.argmax(np.abs(axes @ R_m2w.T[:, 2])))


def rests(R_m2w: np.ndarray, axes: np.ndarray) -> list[str]:
    """The rest name (RESTS) of each rotation in R_m2w (G, 3, 3)."""
    return [RESTS[resting_axis(R, axes)] for R in R_m2w]
