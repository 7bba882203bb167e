"""The evaluation model of a part (BOP's models_eval/): its surface resampled evenly.

ADD averages over a model's vertices. A CAD mesh's vertices are where its tessellation needed them
(a bracket's holes and fillets put most of them at one end), so ADD over them weighs that end and a
pose 15 mm / 25 degrees off can score under 0.1 d. BOP ships models_eval/, meshes resampled evenly,
and bop_toolkit scores on their vertices. We write the same: vertices spread evenly over the surface
(Poisson-disc by area), and faces that join them, so bop_toolkit's ADD and its rendered errors (VSD)
work on our datasets and agree with `binsight validate`, which scores on the same points.
"""

from __future__ import annotations

import manifold3d
import numpy as np
import trimesh
from scipy.spatial import cKDTree

from generator.errors import BinsightError

# Even samples at this count lie ~1 mm apart on the 95 mm bracket: ADD's average moves by well under
# a hundredth of a millimetre between seeds, and 5k points keep scoring a scene in milliseconds.
EVAL_POINTS = 5000
# The fine mesh whose vertices vote for the faces: edges this many times shorter than the points'
# spacing leave ~10 boundary edges of 30k on the embedded parts (at 2: ~130).
FINE_PER_SPACING = 6
# A mesh that is not a manifold is refined by trimesh's (non-conforming, quadratic in a sliver's
# length) subdivision; its edge target is relaxed until the fine mesh stays under this many faces.
FINE_FACE_BUDGET = 2_000_000


def surface_points(mesh: trimesh.Trimesh, count: int = EVAL_POINTS, seed: int = 0) -> np.ndarray:
    """(N, 3) points spread evenly over the surface (Poisson-disc by area), the same for the same seed."""
    if not mesh.area > 0:
        raise BinsightError("mesh has no surface area to sample", field="faces")
    pts, _ = trimesh.sample.sample_surface_even(mesh, count, seed=seed)
    if len(pts) < count // 2:
        # sample_surface_even rejects points too close to others; a sliver-heavy mesh can lose many.
        pts, _ = trimesh.sample.sample_surface(mesh, count, seed=seed)
    return np.asarray(pts, float)


def fine_mesh(mesh: trimesh.Trimesh, max_edge: float) -> tuple[np.ndarray, np.ndarray]:
    """The surface cut into triangles with edges of about `max_edge`, at a cost linear in its area.

    A manifold goes through manifold3d's refinement: conforming, and a long sliver becomes a strip,
    not the 4^k triangles that repeated splitting in four makes of it. Anything else (open or
    multi-body CAD, which the intake accepts) is split in four per too-long face, with the edge target
    raised until the face count fits FINE_FACE_BUDGET."""
    v = np.asarray(mesh.vertices, np.float64)
    f = np.asarray(mesh.faces, np.int64)
    solid = manifold3d.Manifold(manifold3d.Mesh(vert_properties=v.astype(np.float32), tri_verts=f.astype(np.uint32)))
    if solid.status() == manifold3d.Error.NoError and not solid.is_empty():
        out = solid.refine_to_length(max_edge).to_mesh()
        return np.asarray(out.vert_properties, np.float64)[:, :3], np.asarray(out.tri_verts, np.int64)
    longest = np.linalg.norm(v[f] - v[np.roll(f, 1, axis=1)], axis=2).max(axis=1)
    while True:
        splits = np.ceil(np.log2(np.maximum(longest / max_edge, 1.0)))
        if float(np.sum(4.0**splits)) <= FINE_FACE_BUDGET:
            break
        max_edge *= 1.5
    try:
        return trimesh.remesh.subdivide_to_size(v, f, max_edge=max_edge, max_iter=int(splits.max()) + 2)
    except ValueError as e:  # "max_iter exceeded": cannot happen with the count above, but name it if it does
        raise BinsightError(f"cannot refine the mesh for its evaluation model: {e}", field="faces") from None


def eval_mesh(mesh: trimesh.Trimesh, count: int = EVAL_POINTS, seed: int = 0) -> trimesh.Trimesh:
    """A mesh whose vertices are `surface_points(mesh, count, seed)` and whose faces cover the surface.

    The faces are the dual of the points' Voronoi cells on the surface (the idea of approximated
    centroidal Voronoi remeshing): each vertex of a fine copy of the model joins its nearest point,
    and every fine triangle whose corners lie in three different cells gives one triangle of the
    points. Where the cells meet at a crease or four at once the dual can leave a pinhole or a doubled
    edge (~10 of 30k edges on the embedded parts; bop_toolkit's VSD renders it with culling off, so
    orientation slips do not matter and pinholes of a point spacing hardly do). The vertices, which
    are all ADD uses, are exact either way.
    """
    sites = surface_points(mesh, count, seed)
    spacing = float(np.sqrt(mesh.area / len(sites)))
    fine_v, fine_f = fine_mesh(mesh, spacing / FINE_PER_SPACING)
    _, cell = cKDTree(sites).query(fine_v)
    tri = cell[fine_f]
    distinct = (tri[:, 0] != tri[:, 1]) & (tri[:, 1] != tri[:, 2]) & (tri[:, 0] != tri[:, 2])
    tri = tri[distinct]
    # Neighbouring cells meet in many fine triangles: keep each triangle of cells once, in first-seen order
    # and orientation (the fine mesh's winding, so the normals point out where the model's did).
    _, first = np.unique(np.sort(tri, axis=1), axis=0, return_index=True)
    return trimesh.Trimesh(sites, tri[np.sort(first)], process=False)
