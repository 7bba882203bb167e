"""Drops started in the part's stable rests: the rests, the plans that use them, and plans that do not."""

from __future__ import annotations

import numpy as np
import pytest

from generator.config import load_config
from generator.errors import BinsightError
from generator.parts import build_part
from generator.scene_outputs import quat_to_R
from generator.scene_plan import plan_scene
from generator.stable_poses import matrix_to_quat_wxyz, stable_rotations

UP = np.array([0.0, 0.0, 1.0])


@pytest.fixture(scope="module")
def bracket_rests() -> list[np.ndarray]:
    m = build_part("bracket")
    return stable_rotations(m.vertices, m.faces, 0.02)


def test_the_brackets_rests_are_its_two_faces_and_its_two_edges(bracket_rests):
    ups = np.array([r.T @ UP for r in bracket_rests])  # the model axis each rest turns up
    assert len(ups) == 4
    assert all(np.allclose(r @ r.T, np.eye(3), atol=1e-9) and np.linalg.det(r) > 0 for r in bracket_rests)
    on_edge = [u for u in ups if abs(u[1]) > 0.99]  # the extrusion axis (y) up or down
    assert len(on_edge) == 2 and on_edge[0][1] * on_edge[1][1] < 0


def test_a_rotation_survives_the_quaternion_the_plan_stores():
    rng = np.random.default_rng(0)
    for _ in range(20):
        q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
        r = q * np.sign(np.linalg.det(q))
        assert np.allclose(quat_to_R(matrix_to_quat_wxyz(r)), r, atol=1e-9)


def test_with_share_one_every_target_part_starts_in_a_rest_within_the_tilt(bracket_rests):
    cfg = load_config(None, ["generate.parts.stable_pose_share=1", "generate.parts.stable_pose_tilt_deg=10"]).generate
    rest_ups = np.array([r.T @ UP for r in bracket_rests])
    used = np.zeros(len(rest_ups), int)
    for scene in range(12):
        for part in plan_scene(cfg, scene, 0, {1: 95.0}, None, rests=bracket_rests).parts:
            up = quat_to_R(part.quat_wxyz).T @ UP
            angles = np.degrees(np.arccos(np.clip(rest_ups @ up, -1, 1)))
            assert angles.min() <= 10 + 1e-6
            used[int(np.argmin(angles))] += 1
    assert used.min() > 0.15 * used.sum()  # each rest about a quarter of the starts, rare ones too


def test_without_a_share_the_plans_are_those_of_earlier_versions(bracket_rests):
    # Values from the planner before the option existed: the same seed still gives the same dataset.
    cfg = load_config(None, []).generate
    for rests in (None, bracket_rests):
        p = plan_scene(cfg, 3, 0, {1: 95.0}, None, rests=rests)
        assert np.allclose(p.parts[0].quat_wxyz, [0.383585607859, 0.057438478725, 0.771697052875, -0.504030317728])
        assert np.allclose(p.parts[-1].location_mm, [86.239371668, -13.016717253, 1270.87259547])
        assert p.cameras[0].t_w2c[0] == pytest.approx(-7.121080689)
        assert p.world["strength"] == pytest.approx(0.247779107249)


def test_a_share_without_rests_is_refused_naming_the_field():
    cfg = load_config(None, ["generate.parts.stable_pose_share=0.5"]).generate
    with pytest.raises(BinsightError, match="stable_pose_share"):
        plan_scene(cfg, 0, 0, {1: 95.0}, None)


def test_a_share_outside_zero_to_one_is_a_config_error():
    with pytest.raises(BinsightError, match="stable_pose_share"):
        load_config(None, ["generate.parts.stable_pose_share=1.5"])
