"""Near-symmetry twins: which 180-degree turns look like the part (binsight/cad/twins.py)."""

import numpy as np
import trimesh

from binsight.cad.twins import half_turn, near_symmetry_twins


def test_half_turn_is_a_rotation_of_order_two():
    T = half_turn(np.array([1.0, 2.0, -0.5]))
    R = T[:3, :3]
    np.testing.assert_allclose(R @ R, np.eye(3), atol=1e-12)
    assert abs(np.linalg.det(R) - 1.0) < 1e-12


def test_a_box_has_three_twins_and_an_l_shape_fewer():
    box = trimesh.creation.box(extents=(80.0, 30.0, 10.0))
    twins = near_symmetry_twins(box, 86.0, 0.01)
    assert twins.shape == (3, 4, 4)
    arm = trimesh.creation.box(extents=(20.0, 60.0, 10.0)).apply_translation((30.0, 20.0, 0.0))
    ell = trimesh.util.concatenate([trimesh.creation.box(extents=(80.0, 20.0, 10.0)), arm])
    ell.apply_translation(-ell.bounding_box.centroid)
    assert len(near_symmetry_twins(ell, 100.0, 0.01)) < 3
    assert len(near_symmetry_twins(ell, 100.0, 0.0)) == 0
