"""Meshes built for tests."""

from __future__ import annotations

import numpy as np
import shapely.geometry as sg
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


def elbow(r_out: float = 10.0, r_in: float = 8.5, bend: float = 38.1) -> trimesh.Trimesh:
    """A 90° pipe elbow (a quarter torus), C2 about the bisector of its bend. Its two smaller second
    moments differ by under 2% of the largest, so the bisector is no reliable principal axis."""
    outer = trimesh.creation.torus(bend, r_out, major_sections=128, minor_sections=32)
    inner = trimesh.creation.torus(bend, r_in, major_sections=128, minor_sections=32)
    quadrant = trimesh.creation.box(extents=(200, 200, 100))
    quadrant.apply_translation([100, 100, 0])
    tube = trimesh.boolean.difference([outer, inner], engine="manifold")
    return trimesh.boolean.intersection([tube, quadrant], engine="manifold")


def threaded_hex_bolt(pitch: float = 1.25, depth: float = 0.6) -> trimesh.Trimesh:
    """An M8 × 30 hex bolt (13 mm across flats) with a modelled V thread: C6 by its head, although
    the thread alone looks the same turned by any angle within the tolerance."""
    r_head = 13.0 / np.sqrt(3.0)
    head = trimesh.creation.extrude_polygon(
        sg.Polygon([(r_head * np.cos(k * np.pi / 3), r_head * np.sin(k * np.pi / 3)) for k in range(6)]), 5.5)
    n_t, n_z = 96, 400
    theta, z = np.meshgrid(np.linspace(0, 2 * np.pi, n_t, endpoint=False), np.linspace(-30.0, 0.0, n_z))
    phase = ((z - pitch * theta / (2 * np.pi)) / pitch) % 1.0
    r = 4.0 - depth * np.abs(2 * phase - 1)
    v = np.c_[(r * np.cos(theta)).ravel(), (r * np.sin(theta)).ravel(), z.ravel()]
    i, j = np.meshgrid(np.arange(n_z - 1), np.arange(n_t), indexing="ij")
    a, b = (i * n_t + j).ravel(), (i * n_t + (j + 1) % n_t).ravel()
    faces = np.r_[np.c_[a, b, b + n_t], np.c_[a, b + n_t, a + n_t]]
    tip = len(v)  # the shaft's end cap, a fan around its axis
    v = np.vstack([v, [0.0, 0.0, -30.0]])
    faces = np.r_[faces, np.c_[np.full(n_t, tip), (np.arange(n_t) + 1) % n_t, np.arange(n_t)]]
    return trimesh.util.concatenate([head, trimesh.Trimesh(v, faces)])


def washer(r_out: float = 8.0, r_in: float = 4.3, thickness: float = 1.6) -> trimesh.Trimesh:
    """A plain M8 washer: continuous about its axis, with a flip."""
    ring = sg.Point(0, 0).buffer(r_out, quad_segs=32).difference(sg.Point(0, 0).buffer(r_in, quad_segs=32))
    return trimesh.creation.extrude_polygon(ring, thickness)
