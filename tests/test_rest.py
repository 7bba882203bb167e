"""How a part lies: the principal axis nearest the world's up names its rest."""

from __future__ import annotations

import numpy as np
import trimesh

from binsight.cad.rest import principal_axes, rests


def _rot(axis: str, deg: float) -> np.ndarray:
    return trimesh.transformations.rotation_matrix(np.radians(deg), {"x": [1, 0, 0], "y": [0, 1, 0]}[axis])[:3, :3]


def test_a_plate_lies_flat_stands_on_edge_or_on_end_by_which_axis_points_up():
    box = trimesh.creation.box(extents=(80.0, 30.0, 8.0))  # long x, middle y, thin z
    axes = principal_axes(trimesh.sample.sample_surface_even(box, 4000, seed=0)[0])
    tilt = _rot("x", 20)  # a tilt short of 45 degrees keeps the rest
    R = np.array([np.eye(3), _rot("x", 90), _rot("y", 90), tilt, tilt @ _rot("x", 180)])
    assert rests(R, axes) == ["flat", "on edge", "on end", "flat", "flat"]
