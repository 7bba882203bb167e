"""Keypoints a part's symmetries permute, and one training label set per appearance."""

import mesh_fixtures
import numpy as np
from scipy.spatial.transform import Rotation

from binsight.cad.canonical import canonical_keypoints
from binsight.cad.figures import diameter
from binsight.cad.keypoints import keypoints
from binsight.cad.parts import build_part
from binsight.cad.symmetry import detect_symmetries


def _part(mesh):
    mesh.apply_translation(-(mesh.bounds[0] + mesh.bounds[1]) / 2)
    return mesh, detect_symmetries(mesh, diameter(mesh.vertices), 0.01, 64, 50_000, 0)


def _is_permutation(a, b, tol=1e-6):
    d = np.linalg.norm(a[:, None] - b[None], axis=2)
    return bool((d.min(axis=1) < tol).all() and len(set(d.argmin(axis=1))) == len(a))


def test_every_symmetry_of_the_gear_permutes_its_keypoints():
    mesh, sym = _part(build_part("gear"))
    kp = keypoints(mesh, 10, 20_000, 0, sym)
    assert len(kp) == 13 and np.allclose(kp[-1], 0)  # one orbit of 12, and the centre
    for S in sym.discrete:
        assert _is_permutation(kp @ S[:3, :3].T + S[:3, 3], kp)


def test_a_part_without_symmetry_keeps_its_farthest_point_keypoints():
    mesh = build_part("bracket")
    mesh.apply_translation(-(mesh.bounds[0] + mesh.bounds[1]) / 2)
    assert np.array_equal(keypoints(mesh, 10, 20_000, 0, None), keypoints(mesh, 10, 20_000, 0, detect_symmetries(
        mesh, diameter(mesh.vertices), 0.01, 64, 50_000, 0)))


def _labels(kp, R, sym):
    """Camera-frame keypoints of the canonical pose (the translation is the same for all)."""
    return canonical_keypoints(kp, R, sym.discrete, sym.continuous) @ R.T


def test_symmetric_equivalent_poses_get_the_same_training_labels():
    mesh, sym = _part(build_part("nut"))  # D6: turns and flips
    kp = keypoints(mesh, 10, 20_000, 0, sym)
    for R in Rotation.random(20, random_state=1).as_matrix():
        ref = _labels(kp, R, sym)
        for S in sym.discrete:
            # The same part seen in the equivalent pose R·S: the same labels, in the same places.
            assert np.allclose(_labels(kp, R @ S[:3, :3], sym), ref, atol=1e-6)


def test_a_washer_has_keypoints_on_its_axis_that_its_flip_swaps():
    mesh, sym = _part(mesh_fixtures.washer())
    kp = keypoints(mesh, 10, 20_000, 0, sym)
    axis = np.asarray(sym.continuous[0]["axis"])
    assert len(kp) == 5 and np.allclose(np.cross(kp, axis), 0, atol=1e-9)  # on the axis through the centre
    flip = sym.discrete[0]
    assert _is_permutation(kp @ flip[:3, :3].T + flip[:3, 3], kp)


def test_a_washer_turned_about_its_axis_or_flipped_gets_the_same_labels():
    mesh, sym = _part(mesh_fixtures.washer())
    kp = keypoints(mesh, 10, 20_000, 0, sym)
    axis = np.asarray(sym.continuous[0]["axis"])
    turns = [Rotation.from_rotvec(axis * t).as_matrix() for t in (0.3, 1.7, 4.0)]
    for R in Rotation.random(20, random_state=2).as_matrix():
        ref = _labels(kp, R, sym)
        for T in turns:
            for S in (np.eye(3), sym.discrete[0][:3, :3]):
                assert np.allclose(_labels(kp, R @ T @ S, sym), ref, atol=1e-6)


def test_keypoints_chosen_without_the_symmetries_keep_the_poses_own_labels():
    mesh, sym = _part(build_part("nut"))
    fps = keypoints(mesh, 10, 20_000, 0, None)  # as a dataset made before symmetric keypoints has them
    R = Rotation.random(1, random_state=3).as_matrix()[0]
    assert np.array_equal(canonical_keypoints(fps, R, sym.discrete, sym.continuous), fps)
