"""The evaluation model of a part (BOP's models_eval/): its surface resampled evenly.

ADD averages over a model's vertices. A CAD mesh's vertices are where its tessellation needed them
(a bracket's holes and fillets put most of them at one end), so ADD over them weighs that end and a
pose 15 mm / 25 degrees off can score under 0.1 d. BOP ships models_eval/, meshes resampled evenly,
and bop_toolkit scores on their vertices. We write the same: vertices spread evenly over the surface
(Poisson-disc by area), and faces that join them, so bop_toolkit's ADD and its rendered errors (VSD)
work on our datasets and agree with `binsight validate`, which scores on the same points.
"""

from __future__ import annotations

import numpy as np
import trimesh
from scipy.spatial import cKDTree

from generator.errors import BinsightError

# Even samples at this count lie ~1 mm apart on the 95 mm bracket: ADD's average moves by well under
# a hundredth of a millimetre between seeds, and 5k points keep scoring a scene in milliseconds.
EVAL_POINTS = 5000


def surface_points(mesh: trimesh.Trimesh, count: int = EVAL_POINTS, seed: int = 0) -> np.ndarray:
    """(N, 3) points spread evenly over the surface (Poisson-disc by area), the same for the same seed."""
    if not mesh.area > 0:
        raise BinsightError("mesh has no surface area to sample", field="faces")
    pts, _ = trimesh.sample.sample_surface_even(mesh, count, seed=seed)
    if len(pts) < count // 2:
        # sample_surface_even rejects points too close to others; a sliver-heavy mesh can lose many.
        pts, _ = trimesh.sample.sample_surface(mesh, count, seed=seed)
    return np.asarray(pts, float)


def eval_mesh(mesh: trimesh.Trimesh, count: int = EVAL_POINTS, seed: int = 0) -> trimesh.Trimesh:
    """A mesh whose vertices are `surface_points(mesh, count, seed)` and whose faces cover the surface.

    The faces are the dual of the points' Voronoi cells restricted to the surface (the idea of
    approximated centroidal Voronoi remeshing): the model is subdivided until its edges are under half
    the points' spacing, each fine vertex joins its nearest point, and every fine triangle whose corners
    lie in three different cells gives one triangle of the points. A wall thinner than about half the
    spacing can be bridged; the vertices, which are all ADD uses, stay exact either way.
    """
    sites = surface_points(mesh, count, seed)
    spacing = float(np.sqrt(mesh.area / len(sites)))
    fine_v, fine_f = trimesh.remesh.subdivide_to_size(mesh.vertices, mesh.faces, max_edge=spacing / 2, max_iter=40)
    _, cell = cKDTree(sites).query(fine_v)
    tri = cell[fine_f]
    distinct = (tri[:, 0] != tri[:, 1]) & (tri[:, 1] != tri[:, 2]) & (tri[:, 0] != tri[:, 2])
    tri = tri[distinct]
    # Neighbouring cells meet in many fine triangles: keep each triangle of cells once, in first-seen order
    # and orientation (the fine mesh's winding, so the normals point out where the model's did).
    _, first = np.unique(np.sort(tri, axis=1), axis=0, return_index=True)
    return trimesh.Trimesh(sites, tri[np.sort(first)], process=False)
