"""Repairs that never change the shape: merge duplicate vertices, drop degenerate and duplicate faces,
make winding consistent and normals point outwards. Problems that cannot be repaired are reported."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import trimesh


@dataclass
class RepairReport:
    vertices_merged: int = 0
    degenerate_faces_removed: int = 0
    duplicate_faces_removed: int = 0
    winding_fixed: bool = False
    watertight: bool = False
    bodies: int = 1
    warnings: list[str] = field(default_factory=list)


def repair_mesh(mesh: trimesh.Trimesh) -> tuple[trimesh.Trimesh, RepairReport]:
    rep = RepairReport()
    m = mesh.copy()
    n_v = len(m.vertices)
    # Merge by position only: CAD exports split vertices at every face for flat normals.
    m.merge_vertices(merge_tex=True, merge_norm=True)
    rep.vertices_merged = n_v - len(m.vertices)
    n_f = len(m.faces)
    m.update_faces(m.nondegenerate_faces())
    rep.degenerate_faces_removed = n_f - len(m.faces)
    n_f = len(m.faces)
    m.update_faces(m.unique_faces())
    rep.duplicate_faces_removed = n_f - len(m.faces)
    m.remove_unreferenced_vertices()
    before = m.faces.copy()
    trimesh.repair.fix_winding(m)
    trimesh.repair.fix_inversion(m, multibody=True)
    rep.winding_fixed = bool(not np.array_equal(before, m.faces))
    m.fix_normals(multibody=True)
    rep.watertight = bool(m.is_watertight)
    rep.bodies = int(m.body_count)
    if not rep.watertight:
        rep.warnings.append("mesh is not watertight: volume is not defined, masks and physics still work")
    if rep.bodies > 1:
        rep.warnings.append(f"mesh has {rep.bodies} separate bodies")
    return m, rep
