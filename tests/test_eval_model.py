"""models_eval/: the model resampled evenly, as BOP ships it, so bop_toolkit and `binsight validate`
score ADD on the same points."""

from __future__ import annotations

import json

import numpy as np
import pytest
import trimesh

from generator.cad_intake import intake, write_models
from generator.config import CadConfig
from generator.dataset_check import check_dataset
from generator.errors import BinsightError
from generator.eval_model import eval_mesh, surface_points
from trainer.model_points import eval_points


def _bar_with_a_crowded_end() -> trimesh.Trimesh:
    """A 100 x 20 x 10 mm bar with nearly every vertex on its finely tessellated x = -50 end cap."""
    bar = trimesh.creation.box(extents=(100.0, 20.0, 10.0))
    v, f = np.asarray(bar.vertices), np.asarray(bar.faces)
    for _ in range(5):
        cap = np.nonzero(np.all(np.isclose(v[f][:, :, 0], -50.0), axis=1))[0]
        v, f = trimesh.remesh.subdivide(v, f, face_index=cap)
    return trimesh.Trimesh(v, f, process=False)


def _quiet(*_a, **_k):
    pass


def test_the_evaluation_model_is_the_even_points_joined_into_a_surface_that_covers_the_model():
    mesh = _bar_with_a_crowded_end()
    em = eval_mesh(mesh)
    assert np.array_equal(em.vertices, surface_points(mesh))
    # A closed surface triangulated over V points has about 2V triangles; each point is used.
    assert 1.8 * len(em.vertices) < len(em.faces) < 2.4 * len(em.vertices)
    assert np.isin(np.arange(len(em.vertices)), em.faces).all()
    assert em.area == pytest.approx(mesh.area, rel=0.05)
    # Every part of the model is near the evaluation surface (nothing left out), within one spacing.
    spacing = np.sqrt(mesh.area / len(em.vertices))
    probe, _ = trimesh.sample.sample_surface(mesh, 3000, seed=5)
    _, dist, _ = trimesh.proximity.closest_point(em, probe)
    assert dist.max() < spacing
    # Its triangles face the way the model's do (bop_toolkit renders it for VSD).
    _, _, tri = trimesh.proximity.closest_point(mesh, em.triangles_center)
    assert (np.einsum("ij,ij->i", em.face_normals, mesh.face_normals[tri]) > 0).mean() > 0.95


def test_intake_writes_models_eval_that_validation_scores_on(tmp_path):
    cfg = CadConfig(surface_samples=2000)
    write_models(intake("bracket", cfg, obj_id=1, log=_quiet), tmp_path, cfg)
    models_info = json.loads((tmp_path / "models" / "models_info.json").read_text())
    assert json.loads((tmp_path / "models_eval" / "models_info.json").read_text()) == models_info
    model = trimesh.load(tmp_path / "models" / "obj_000001.ply", process=False)
    em = trimesh.load(tmp_path / "models_eval" / "obj_000001.ply", process=False)
    assert len(em.faces) > len(em.vertices) > 4000
    # The points validation takes from models_eval/ are the ones it would draw from models/ without it.
    assert np.allclose(eval_points(tmp_path, 1, model), surface_points(model), atol=1e-5)
    assert check_dataset(tmp_path).models == [1]


def test_a_models_eval_missing_a_model_is_refused_naming_the_file(tmp_path):
    cfg = CadConfig(surface_samples=2000, symmetry="none")
    write_models(intake("bracket", cfg, obj_id=1, log=_quiet), tmp_path, cfg)
    ply = tmp_path / "models_eval" / "obj_000001.ply"
    ply.unlink()
    with pytest.raises(BinsightError, match="evaluation model of object 1 is missing") as err:
        check_dataset(tmp_path)
    assert str(ply) in str(err.value)


def test_a_models_eval_listing_other_objects_than_models_is_refused_naming_its_info(tmp_path):
    cfg = CadConfig(surface_samples=2000, symmetry="none")
    write_models(intake("bracket", cfg, obj_id=1, log=_quiet), tmp_path, cfg)
    info_path = tmp_path / "models_eval" / "models_info.json"
    info = json.loads(info_path.read_text())
    info["2"] = info["1"]
    info_path.write_text(json.dumps(info))
    with pytest.raises(BinsightError, match=r"lists objects \[1, 2\]") as err:
        check_dataset(tmp_path)
    assert str(info_path) in str(err.value)
