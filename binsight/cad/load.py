"""Loading a CAD mesh with trimesh and refusing what cannot be a part."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import trimesh

from binsight.io.errors import BinsightError

SUPPORTED = (".stl", ".obj", ".ply", ".off", ".glb", ".gltf")


def load_mesh(path: str | Path, max_faces: int) -> trimesh.Trimesh:
    """Reads a mesh as is (no processing) and checks it is a usable triangle mesh."""
    path = Path(path)
    if not path.is_file():
        raise BinsightError("CAD file not found", file=path)
    if path.suffix.lower() not in SUPPORTED:
        raise BinsightError(
            f"unsupported format '{path.suffix}' (supported: {', '.join(SUPPORTED)})", file=path
        )
    try:
        loaded = trimesh.load(path, force="mesh", process=False)
    except Exception as e:  # trimesh raises many types for unparsable files
        raise BinsightError(f"does not parse as a mesh: {type(e).__name__}: {e}", file=path) from None
    if not isinstance(loaded, trimesh.Trimesh):
        raise BinsightError("does not contain a triangle mesh", file=path)
    mesh = loaded
    check_mesh(mesh, path, max_faces)
    return mesh


def read_model(path: str | Path) -> trimesh.Trimesh:
    """A dataset's model PLY (models/ or models_eval/), refused with the file named unless it is a usable
    triangle mesh (a cut file, faces past the vertices, NaN)."""
    path = Path(path)
    if not path.is_file():
        raise BinsightError("model file missing", file=path)
    return load_mesh(path, max_faces=1 << 31)


def check_mesh(mesh: trimesh.Trimesh, path: str | Path, max_faces: int) -> None:
    v = np.asarray(mesh.vertices)
    f = np.asarray(mesh.faces)
    if len(f) == 0 or len(v) == 0:
        raise BinsightError("mesh has no faces", file=path, field="faces")
    if len(f) > max_faces:
        raise BinsightError(
            f"{len(f)} faces, more than the limit of {max_faces} (cad.max_faces)", file=path, field="faces"
        )
    if not np.all(np.isfinite(v)):
        bad = int(np.sum(~np.isfinite(v).all(axis=1)))
        raise BinsightError(f"{bad} vertices are NaN or infinite", file=path, field="vertices")
    if f.min() < 0 or f.max() >= len(v):
        raise BinsightError("faces index missing vertices", file=path, field="faces")
    tri = v[f]
    area = float(np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1).sum() / 2)
    extent = float(np.ptp(v, axis=0).max())
    if area <= 1e-12 * max(extent, 1e-30) ** 2 or extent == 0.0:
        raise BinsightError("mesh has zero surface area", file=path, field="area")
    # A part must enclose volume: reject flat or degenerate geometry by its convex hull.
    centred = v - v.mean(axis=0)
    sing = np.linalg.svd(centred, compute_uv=False)
    if sing[-1] <= 1e-9 * sing[0]:
        raise BinsightError("mesh has zero volume (all vertices in one plane)", file=path, field="volume")
