"""Near-symmetries (binsight/cad/twins.py): which 180-degree turns look like the part, the turns about
the axis of a part nearly of revolution, and the moves along a continuous symmetry's axis."""

import numpy as np
import trimesh

from binsight.cad.symmetry import about_point, rotation
from binsight.cad.twins import axis_shifts, axis_turns, half_turn, near_symmetry_twins, rotation_axis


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


def c4_about(point: np.ndarray) -> dict:
    """A models_info entry: C4 about z through `point`."""
    return {"symmetries_discrete": [about_point(rotation(np.array([0.0, 0.0, 1.0]), k * np.pi / 2), point)
                                    .reshape(-1).tolist() for k in (1, 2, 3)]}


def test_a_cylinder_with_four_studs_gets_turns_about_its_axis_and_a_square_block_none():
    # Four small studs on a cylinder: C4, but nearly of revolution, so the keypoints cannot fix the turn.
    at = np.array([5.0, -3.0, 0.0])
    studs = [trimesh.creation.box(extents=(2.0, 2.0, 2.0)).apply_translation(
        (15.0 * np.cos(a), 15.0 * np.sin(a), 0.0)) for a in np.arange(4) * np.pi / 2]
    part = trimesh.util.concatenate([trimesh.creation.cylinder(radius=15.0, height=30.0, sections=96), *studs])
    part.apply_translation(at)
    turns = axis_turns(part, c4_about(at), 44.0, 0.01, 6)
    assert turns.shape == (5, 4, 4)
    angles = [np.degrees(np.arccos((np.trace(T[:3, :3]) - 1) / 2)) for T in turns]
    np.testing.assert_allclose(angles, [15.0, 30.0, 45.0, 60.0, 75.0], atol=1e-6)
    for T in turns:  # about the axis through `at`, not the origin
        np.testing.assert_allclose(T[:3, :3] @ at + T[:3, 3], at, atol=1e-9)
    assert len(axis_turns(part, c4_about(at), 44.0, 0.01, 1)) == 0
    block = trimesh.creation.box(extents=(40.0, 40.0, 10.0))
    assert len(axis_turns(block, c4_about(np.zeros(3)), 57.4, 0.01, 6)) == 0
    assert len(axis_turns(block, None, 57.4, 0.01, 6)) == 0


def test_the_rotation_axis_is_the_smallest_turns():
    direction, point, angle = rotation_axis(c4_about(np.array([1.0, 2.0, 0.0])))
    np.testing.assert_allclose(abs(direction), [0.0, 0.0, 1.0], atol=1e-12)
    np.testing.assert_allclose(point[:2], [1.0, 2.0], atol=1e-9)
    assert abs(angle - np.pi / 2) < 1e-9
    assert rotation_axis({"symmetries_discrete": []}) is None


def test_a_pipe_gets_moves_along_its_axis_both_ways_and_a_c4_part_none():
    pipe = {"symmetries_continuous": [{"axis": [0.0, 2.0, 0.0], "offset": [1.0, 0.0, 0.0]}]}
    T = axis_shifts(pipe, 300.0, [0.03, 0.1])
    assert T.shape == (4, 4, 4)
    np.testing.assert_allclose(T[:, :3, :3], np.broadcast_to(np.eye(3), (4, 3, 3)))
    np.testing.assert_allclose(T[:, :3, 3], [[0, -9, 0], [0, 9, 0], [0, -30, 0], [0, 30, 0]], atol=1e-12)
    assert len(axis_shifts(c4_about(np.zeros(3)), 300.0, [0.03])) == 0
    assert len(axis_shifts(pipe, 300.0, [])) == 0
    assert len(axis_shifts(None, 300.0, [0.03])) == 0
