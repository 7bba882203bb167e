"""Meshes built for tests."""

from __future__ import annotations

import numpy as np
import trimesh


def bar_with_a_crowded_end() -> trimesh.Trimesh:
    """A 100 x 20 x 10 mm bar whose x = -50 end cap is tessellated finely and the rest with 10 triangles,
    as CAD exporters do around holes and fillets: nearly every vertex sits on that one end. (The cap's
    split leaves T-junctions, so it is not a manifold.)"""
    bar = trimesh.creation.box(extents=(100.0, 20.0, 10.0))
    v, f = np.asarray(bar.vertices), np.asarray(bar.faces)
    for _ in range(5):
        cap = np.nonzero(np.all(np.isclose(v[f][:, :, 0], -50.0), axis=1))[0]
        v, f = trimesh.remesh.subdivide(v, f, face_index=cap)
    return trimesh.Trimesh(v, f, process=False)
