"""Repeat-factor sampling over the part's rests (LVIS's repeat factors, Gupta et al. 2019, applied to how
a part lies rather than to classes): crops of rare rests, such as a bracket standing on its edge, are
used more often an epoch, each time with its own jitter and augmentation."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import trimesh

from generator.errors import BinsightError


def principal_axes(mesh_path: Path) -> np.ndarray:
    """(3, 3): the model's principal axes of inertia as rows, in the model frame."""
    try:
        mesh = trimesh.load(mesh_path, process=False, force="mesh")
    except (OSError, ValueError) as e:
        raise BinsightError(f"cannot read the model mesh: {e}", file=mesh_path) from None
    return np.asarray(mesh.principal_inertia_vectors, float)


def rest_of(up_model: np.ndarray, axes: np.ndarray) -> int:
    """Which principal axis lies nearest the world's up (given in the model frame), sign ignored."""
    return int(np.argmax(np.abs(axes @ up_model)))


def repeat_counts(rests: np.ndarray, threshold: float) -> tuple[np.ndarray, dict[int, tuple[int, int]]]:
    """Per crop, how many times an epoch uses it: round(max(1, sqrt(threshold / f))) with f the share
    of the crops in its rest; threshold 0 uses each once. Also {rest: (crops, repeats)} for the log."""
    rests = np.asarray(rests, np.int64)
    if threshold <= 0 or len(rests) == 0:
        return np.ones(len(rests), np.int64), {}
    kinds, counts = np.unique(rests, return_counts=True)
    n = len(rests)
    reps = {int(k): int(np.round(max(1.0, np.sqrt(threshold * n / c)))) for k, c in zip(kinds, counts, strict=True)}
    table = {k: (int(c), reps[k]) for k, c in zip(reps, counts, strict=True)}
    return np.array([reps[int(r)] for r in rests], np.int64), table


def expand(indices: np.ndarray, repeats: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(item indices, copy numbers): each index `repeats` times, numbered 0, 1, ...; the copy number
    picks the copy's own random jitter."""
    idx = np.repeat(np.asarray(indices, np.int64), repeats)
    copy = np.concatenate([np.arange(r) for r in repeats]) if len(repeats) else np.zeros(0, np.int64)
    return idx, copy.astype(np.int64)
