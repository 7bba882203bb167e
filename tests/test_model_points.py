"""ADD is averaged over points spread evenly on the surface, not over the CAD mesh's vertices."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh
from mesh_fixtures import bar_with_a_crowded_end

import rust_core
from binsight.cad.intake import intake, write_models
from binsight.cad.model_points import eval_points, surface_points
from binsight.config.schema import CadConfig
from binsight.estimate.part import load_object
from binsight.io.errors import BinsightError


def _turn_about_the_crowded_end(deg: float) -> tuple[np.ndarray, np.ndarray]:
    R = trimesh.transformations.rotation_matrix(np.radians(deg), [0, 0, 1])[:3, :3]
    pivot = np.array([-50.0, 0.0, 0.0])
    return R, pivot - R @ pivot


def test_add_of_a_turn_about_the_crowded_end_is_the_surface_average_not_the_vertex_average():
    mesh = bar_with_a_crowded_end()
    assert (np.asarray(mesh.vertices)[:, 0] < -49.9).mean() > 0.95  # the fixture's bias is real
    R, t = _turn_about_the_crowded_end(20.0)
    eye, zero = np.eye(3), np.zeros(3)
    reference, _ = trimesh.sample.sample_surface(mesh, 200_000, seed=1)  # dense, area-weighted
    add_ref = rust_core.pose_errors(R, t, eye, zero, reference)["add"]
    add_vertices = rust_core.pose_errors(R, t, eye, zero, np.asarray(mesh.vertices))["add"]
    add_even = rust_core.pose_errors(R, t, eye, zero, surface_points(mesh))["add"]
    # Vertices crowd the pivot: they call a 20-degree turn of a 100 mm bar a few millimetres off.
    assert add_vertices < 0.3 * add_ref
    assert add_even == pytest.approx(add_ref, rel=0.02)


def test_the_principal_axes_of_even_points_are_the_shapes_not_the_tessellations():
    mesh = bar_with_a_crowded_end()
    pts = surface_points(mesh)
    assert np.linalg.norm(pts.mean(0)) < 1.0  # the bar's centre, where the vertices' mean is at x ~ -49
    assert np.linalg.norm(np.asarray(mesh.vertices).mean(0)) > 40.0


def test_the_same_seed_gives_the_same_points():
    mesh = bar_with_a_crowded_end()
    assert np.array_equal(surface_points(mesh, seed=3), surface_points(mesh, seed=3))


def test_a_dataset_with_models_eval_is_scored_on_its_vertices(tmp_path):
    mesh = bar_with_a_crowded_end()
    dense = trimesh.creation.box(extents=(100.0, 20.0, 10.0)).subdivide().subdivide()
    (tmp_path / "models_eval").mkdir()
    dense.export(tmp_path / "models_eval" / "obj_000001.ply")
    assert np.allclose(eval_points(tmp_path, 1, mesh), dense.vertices)
    # Without models_eval the same call samples the surface.
    assert len(eval_points(tmp_path, 2, mesh)) > 2000


def test_a_broken_models_eval_file_is_refused_with_its_path(tmp_path):
    (tmp_path / "models_eval").mkdir()
    bad = tmp_path / "models_eval" / "obj_000001.ply"
    bad.write_bytes(b"ply\nformat ascii 1.0\nelement vertex 3\n")  # truncated header
    with pytest.raises(BinsightError) as err:
        eval_points(tmp_path, 1, bar_with_a_crowded_end())
    assert str(bad) in str(err.value)


def test_validation_scores_the_embedded_bracket_on_even_surface_points(tmp_path):
    cfg = CadConfig(surface_samples=2000)
    write_models(intake("bracket", cfg, obj_id=1, log=lambda *a: None), tmp_path, cfg)
    obj = load_object(tmp_path, 1, None, "auto")
    mesh = obj.mesh
    centroid = (mesh.triangles_center * mesh.area_faces[:, None]).sum(0) / mesh.area
    assert len(obj.points) > len(mesh.vertices)
    assert np.linalg.norm(obj.points.mean(0) - centroid) < 0.5
