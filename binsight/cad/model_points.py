"""The points that stand for a model's surface in ADD / ADD-S and in its principal axes.

A CAD mesh's vertices crowd wherever its tessellation needed them, so ADD over them weighs those
places (binsight/cad/eval_model.py says why that matters). A dataset's models_eval/ holds the model
resampled evenly, as in BOP, and is scored on its vertices, as bop_toolkit does; a dataset without one
is scored on the same even points drawn from models/, so adding models_eval/ changes no score.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import trimesh

from binsight.cad.eval_model import EVAL_POINTS, surface_points
from binsight.io.errors import BinsightError
from binsight.io.eval_files import current_eval_model

__all__ = ["EVAL_POINTS", "eval_points", "surface_points"]


def eval_points(root: Path, obj_id: int, mesh: trimesh.Trimesh) -> np.ndarray:
    """The points ADD / ADD-S and the principal axes use: models_eval's vertices where the dataset has
    them (BOP's convention), else even surface samples of `mesh`. `root` is the BOP dataset."""
    ply = current_eval_model(Path(root), obj_id)  # refuses one made from another models/ PLY
    if ply is not None:
        try:
            verts = np.asarray(trimesh.load(ply, process=False).vertices, float)
        except Exception as e:  # trimesh raises many types for a bad file
            raise BinsightError(f"cannot read the evaluation model: {type(e).__name__}: {e}", file=ply) from None
        if len(verts) == 0 or not np.isfinite(verts).all():
            raise BinsightError("evaluation model has no finite vertices", file=ply, field="vertices")
        return verts
    return surface_points(mesh)
