"""The points that stand for a model's surface in ADD / ADD-S and in its principal axes.

A CAD mesh's vertices are where its tessellation needed them: a bracket's holes and fillets put most
of them at one end, and ADD averaged over them weighs that end, so a pose 15 mm / 25 degrees off can
score under 0.1 d. Points spread evenly over the surface weigh every square millimetre alike, which
is what bop_toolkit gets from BOP's models_eval (uniformly resampled meshes); a dataset that ships
models_eval/ is evaluated on its vertices, as there.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import trimesh

from generator.errors import BinsightError

# Even samples at this count lie ~1.4 mm apart on the 95 mm bracket: ADD's average moves by well under
# a hundredth of a millimetre between seeds, and 5k points keep scoring a scene in milliseconds.
EVAL_POINTS = 5000


def surface_points(mesh: trimesh.Trimesh, count: int = EVAL_POINTS, seed: int = 0) -> np.ndarray:
    """(N, 3) points spread evenly over the surface (Poisson-disc by area), the same for the same seed."""
    if mesh.area <= 0:
        raise BinsightError("mesh has no surface area to sample", field="faces")
    pts, _ = trimesh.sample.sample_surface_even(mesh, count, seed=seed)
    if len(pts) < count // 2:
        # sample_surface_even rejects points too close to others; a sliver-heavy mesh can lose many.
        pts, _ = trimesh.sample.sample_surface(mesh, count, seed=seed)
    return np.asarray(pts, float)


def eval_points(root: Path, obj_id: int, mesh: trimesh.Trimesh) -> np.ndarray:
    """The points ADD / ADD-S and the principal axes use: models_eval's vertices where the dataset has
    them (BOP's convention), else even surface samples of `mesh`. `root` is the BOP dataset."""
    ply = Path(root) / "models_eval" / f"obj_{obj_id:06d}.ply"
    if ply.is_file():
        try:
            verts = np.asarray(trimesh.load(ply, process=False).vertices, float)
        except Exception as e:  # trimesh raises many types for a bad file
            raise BinsightError(f"cannot read the evaluation model: {e}", file=ply) from e
        if len(verts) == 0 or not np.isfinite(verts).all():
            raise BinsightError("evaluation model has no finite vertices", file=ply, field="vertices")
        return verts
    return surface_points(mesh)
