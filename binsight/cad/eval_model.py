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

from binsight.io.errors import BinsightError

# Even samples at this count lie ~1 mm apart on the 95 mm bracket: ADD's average moves by well under
# a hundredth of a millimetre between seeds, and 5k points keep scoring a scene in milliseconds.
EVAL_POINTS = 5000
# The fine mesh whose vertices vote for the faces: edges this many times shorter than the points'
# spacing leave ~10 boundary edges of 30k on the embedded parts (at 2: ~130).
FINE_PER_SPACING = 6
# A mesh that is not a manifold is refined by trimesh's (non-conforming, quadratic in a sliver's
# length) subdivision; its edge target is relaxed until the fine mesh stays under this many faces.
FINE_FACE_BUDGET = 2_000_000


def _sample(mesh: trimesh.Trimesh, count: int, seed: int) -> tuple[np.ndarray, str]:
    if not mesh.area > 0:
        raise BinsightError("mesh has no surface area to sample", field="faces")
    pts, _ = trimesh.sample.sample_surface_even(mesh, count, seed=seed)
    if len(pts) >= count // 2:
        return np.asarray(pts, float), "poisson-disc by area"
    # sample_surface_even rejects points too close to others; a sliver-heavy mesh can lose many.
    pts, _ = trimesh.sample.sample_surface(mesh, count, seed=seed)
    return np.asarray(pts, float), "random by area"


def surface_points(mesh: trimesh.Trimesh, count: int = EVAL_POINTS, seed: int = 0) -> np.ndarray:
    """(N, 3) points spread evenly over the surface (Poisson-disc by area), the same for the same seed."""
    return _sample(mesh, count, seed)[0]


def fine_mesh(mesh: trimesh.Trimesh, max_edge: float) -> tuple[np.ndarray, np.ndarray, float]:
    """The surface cut into triangles with edges of about `max_edge`, and the edge length reached.

    A manifold (closed bodies, each edge on two faces, as manifold3d takes them) goes through
    manifold3d's refinement: conforming, at a cost linear in the area, a long sliver made a strip and
    not the 4^k triangles that repeated splitting in four makes of it. Anything else (open CAD, which
    the intake accepts) is split in four per too-long face, with the edge target raised until the
    face count fits FINE_FACE_BUDGET: a sliver-heavy open mesh then gets a coarser fine mesh."""
    v = np.asarray(mesh.vertices, np.float64)
    f = np.asarray(mesh.faces, np.int64)
    solid = manifold3d.Manifold(manifold3d.Mesh(vert_properties=v.astype(np.float32), tri_verts=f.astype(np.uint32)))
    if solid.status() == manifold3d.Error.NoError and not solid.is_empty():
        out = solid.refine_to_length(max_edge).to_mesh()
        return np.asarray(out.vert_properties, np.float64)[:, :3], np.asarray(out.tri_verts, np.int64), max_edge
    longest = np.linalg.norm(v[f] - v[np.roll(f, 1, axis=1)], axis=2).max(axis=1)
    while True:
        splits = np.ceil(np.log2(np.maximum(longest / max_edge, 1.0)))
        if float(np.sum(4.0**splits)) <= FINE_FACE_BUDGET or not splits.any():  # the mesh itself if need be
            break
        max_edge *= 1.5
    try:
        fv, ff = trimesh.remesh.subdivide_to_size(v, f, max_edge=max_edge, max_iter=int(splits.max()) + 2)
        return fv, ff, max_edge
    except ValueError as e:  # "max_iter exceeded": cannot happen with the count above, but name it if it does
        raise BinsightError(f"cannot refine the mesh for its evaluation model: {e}", field="faces") from None


def eval_mesh(mesh: trimesh.Trimesh, count: int = EVAL_POINTS, seed: int = 0) -> tuple[trimesh.Trimesh, dict]:
    """A mesh whose vertices are `surface_points(mesh, count, seed)` and whose faces cover the surface,
    and how it was made (for the record models_eval/ keeps beside it).

    The faces are the dual of the points' Voronoi cells on the surface (the idea of approximated
    centroidal Voronoi remeshing): each vertex of a fine copy of the model joins its nearest point,
    and every fine triangle whose corners lie in three different cells gives one triangle of the
    points. Where cells meet at a crease or four at once the dual can leave a pinhole or a doubled
    edge (9-21 open and 18-42 doubled of ~15k edges on the embedded parts; bop_toolkit's VSD renders
    with culling off, so orientation slips do not matter and pinholes of a point spacing hardly do);
    a wall thinner than about half the spacing can be bridged. The vertices, which are all ADD uses,
    are exact either way.
    """
    sites, sampler = _sample(mesh, count, seed)
    spacing = float(np.sqrt(mesh.area / len(sites)))
    target = spacing / FINE_PER_SPACING
    fine_v, fine_f, edge = fine_mesh(mesh, target)
    _, cell = cKDTree(sites).query(fine_v)
    tri = cell[fine_f]
    distinct = (tri[:, 0] != tri[:, 1]) & (tri[:, 1] != tri[:, 2]) & (tri[:, 0] != tri[:, 2])
    tri = tri[distinct]
    # Neighbouring cells meet in many fine triangles: keep each triangle of cells once, in first-seen order
    # and orientation (the fine mesh's winding, so the normals point out where the model's did).
    _, first = np.unique(np.sort(tri, axis=1), axis=0, return_index=True)
    faces = tri[np.sort(first)]
    made = {
        "points": len(sites),
        "sampler": sampler,
        "seed": seed,
        "point_spacing_mm": round(spacing, 6),
        "fine_edge_mm": round(edge, 6),
        "fine_edge_relaxed": bool(edge > target * 1.0001),
        "points_on_faces": int(np.unique(faces).size),
        "faces": len(faces),
        "method": "faces: dual of the points' Voronoi cells on a refined copy of the model",
    }
    return trimesh.Trimesh(sites, faces, process=False), made
