"""Embedded default parts, built deterministically by our own code (mm), so a demo needs no user file.

Each is a plausible bin-picking part with a known symmetry:
- bracket: a zigzag sheet-metal bracket with an off-centre hole, no symmetry;
- gear: a spur-gear-like part with 12 teeth and a hub on one face, C12;
- nut: a hex nut, D6;
- eyebolt: a ring on a shank, C2 about the shank.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import shapely.geometry as sg
import trimesh
from shapely.ops import unary_union


def _extrude(poly: sg.Polygon, height: float) -> trimesh.Trimesh:
    return trimesh.creation.extrude_polygon(poly, height)


def bracket() -> trimesh.Trimesh:
    """Zigzag profile in the xz plane (thickness 3 mm), extruded 24 mm along y, hole in one leg."""
    # Unequal legs and angles so that no rotation maps the part onto itself.
    path = sg.LineString([(0.0, 0.0), (42.0, 0.0), (58.0, 22.0), (88.0, 26.0)])
    profile = path.buffer(1.5, cap_style="flat", join_style="mitre", mitre_limit=4.0)
    body = _extrude(profile, 24.0)  # profile in xy, extrusion along z
    hole = trimesh.creation.cylinder(radius=3.0, height=10.0, sections=48)
    hole.apply_transform(trimesh.transformations.rotation_matrix(np.pi / 2, [1, 0, 0]))
    hole.apply_translation([12.0, 0.0, 8.0])
    part = trimesh.boolean.difference([body, hole], engine="manifold")
    # Lay the profile in xz, extrusion along y, like a bracket lying on a table.
    part.apply_transform(trimesh.transformations.rotation_matrix(np.pi / 2, [1, 0, 0]))
    return part


def gear(teeth: int = 12) -> trimesh.Trimesh:
    r_root, r_tip, width = 20.0, 24.0, 8.0
    pts = []
    for i in range(teeth):
        a0 = 2 * np.pi * i / teeth
        da = 2 * np.pi / teeth
        # Trapezoid tooth: root, flank up, tip, flank down.
        for frac, r in ((0.0, r_root), (0.2, r_tip), (0.45, r_tip), (0.65, r_root)):
            a = a0 + frac * da
            pts.append((r * np.cos(a), r * np.sin(a)))
    outline = sg.Polygon(pts)
    bore = sg.Point(0, 0).buffer(5.0, quad_segs=teeth * 2)
    disc = _extrude(outline.difference(bore), width)
    hub_ring = sg.Point(0, 0).buffer(10.0, quad_segs=teeth * 2).difference(bore)
    hub = _extrude(hub_ring, 6.0)
    hub.apply_translation([0, 0, width - 0.01])
    return trimesh.boolean.union([disc, hub], engine="manifold")


def nut(across_flats: float = 19.0, height: float = 10.0, bore: float = 10.0) -> trimesh.Trimesh:
    r = across_flats / np.sqrt(3.0)
    hexagon = sg.Polygon([(r * np.cos(k * np.pi / 3), r * np.sin(k * np.pi / 3)) for k in range(6)])
    hole = sg.Point(0, 0).buffer(bore / 2, quad_segs=12)  # 48 segments, keeps D6
    return _extrude(hexagon.difference(hole), height)


def eyebolt() -> trimesh.Trimesh:
    ring = trimesh.creation.torus(major_radius=11.0, minor_radius=3.0, major_sections=48, minor_sections=16)
    ring.apply_transform(trimesh.transformations.rotation_matrix(np.pi / 2, [1, 0, 0]))  # ring in xz
    shank = trimesh.creation.cylinder(radius=4.0, height=40.0, sections=32)
    shank.apply_translation([0, 0, -11.0 - 20.0 + 1.5])
    collar = _extrude(unary_union([sg.Point(0, 0).buffer(7.0, quad_segs=8)]), 3.0)
    collar.apply_translation([0, 0, -14.5])
    return trimesh.boolean.union([ring, shank, collar], engine="manifold")


PARTS: dict[str, Callable[[], trimesh.Trimesh]] = {
    "bracket": bracket,
    "gear": gear,
    "nut": nut,
    "eyebolt": eyebolt,
}

EXPECTED_SYMMETRY = {"bracket": "none", "gear": "C12", "nut": "D6", "eyebolt": "C2"}


def build_part(name: str) -> trimesh.Trimesh:
    if name not in PARTS:
        raise KeyError(name)
    m = PARTS[name]()
    m.metadata["embedded_part"] = name
    return m
