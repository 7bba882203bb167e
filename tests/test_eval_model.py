"""models_eval/: the model resampled evenly, as BOP ships it, so bop_toolkit and `binsight validate`
score ADD on the same points."""

from __future__ import annotations

import hashlib
import json

import numpy as np
import pytest
import trimesh
from mesh_fixtures import bar_with_a_crowded_end

import binsight.cad.model_points
from binsight.cad import eval_model
from binsight.cad import intake as cad_intake
from binsight.cad.eval_model import FINE_FACE_BUDGET, eval_mesh, fine_mesh, surface_points
from binsight.cad.intake import intake, write_models
from binsight.cad.model_points import eval_points
from binsight.cad.parts import build_part
from binsight.config.schema import CadConfig
from binsight.io import atomic
from binsight.io.check import check_dataset
from binsight.io.errors import BinsightError

CFG = CadConfig(surface_samples=2000, symmetry="none")


def _quiet(*_a, **_k):
    pass


def _edge_uses(m: trimesh.Trimesh) -> np.ndarray:
    _, uses = np.unique(np.sort(m.edges, axis=1), axis=0, return_counts=True)
    return uses


def test_the_evaluation_model_is_the_even_points_joined_into_a_surface_that_covers_the_model():
    mesh = bar_with_a_crowded_end()
    em, made = eval_mesh(mesh)
    assert np.array_equal(em.vertices, surface_points(mesh))
    assert made["sampler"] == "poisson-disc by area"  # (its split cap has T-junctions: not a manifold)
    # A closed surface triangulated over V points has about 2V triangles; each point is used.
    assert 1.8 * len(em.vertices) < len(em.faces) < 2.4 * len(em.vertices)
    assert np.isin(np.arange(len(em.vertices)), em.faces).all()
    assert em.area == pytest.approx(mesh.area, rel=0.05)
    # Both ways within a point spacing: nothing of the model left out, nothing added off it.
    spacing = np.sqrt(mesh.area / len(em.vertices))
    probe, _ = trimesh.sample.sample_surface(mesh, 1000, seed=5)
    assert trimesh.proximity.closest_point(em, probe)[1].max() < spacing
    back, _ = trimesh.sample.sample_surface(em, 1000, seed=6)
    assert trimesh.proximity.closest_point(mesh, back)[1].max() < 0.5 * spacing
    # Its triangles face the way the model's do.
    some = np.random.default_rng(7).choice(len(em.faces), 1000, replace=False)
    _, _, tri = trimesh.proximity.closest_point(mesh, em.triangles_center[some])
    assert (np.einsum("ij,ij->i", em.face_normals[some], mesh.face_normals[tri]) > 0).mean() > 0.95


@pytest.mark.parametrize("part", ["bracket", "gear", "nut"])
def test_the_embedded_parts_evaluation_models_are_nearly_closed_surfaces(part):
    mesh = build_part(part)
    em, made = eval_mesh(mesh)
    assert made["points_on_faces"] == len(em.vertices) == 5000
    uses = _edge_uses(em)
    # Where cells meet at a crease the dual can leave a pinhole: a handful of the ~15k edges, no more.
    assert (uses == 1).sum() < 0.005 * len(uses) and (uses > 2).sum() < 0.005 * len(uses)
    assert em.area == pytest.approx(mesh.area, rel=0.05)


def test_a_long_thin_cylinder_is_refined_at_a_cost_that_follows_its_area_not_its_slivers():
    # 512 sides: 2048 faces, each side a sliver 95 mm long and 0.12 mm wide. Splitting each in four until
    # its edges are short would make ~70M triangles; the refinement makes a strip of each.
    mesh = trimesh.creation.cylinder(radius=10.0, height=95.0, sections=512)
    edge = np.sqrt(mesh.area / 5000) / 6
    _, f, reached = fine_mesh(mesh, edge)
    assert reached == edge and len(f) < 4 * mesh.area / (np.sqrt(3) / 4 * edge**2)  # ~ an even triangulation
    em, _ = eval_mesh(mesh)
    assert 1.8 * len(em.vertices) < len(em.faces) < 2.4 * len(em.vertices)


def test_an_open_sliver_mesh_is_refined_within_the_face_budget_and_keeps_its_exact_points():
    mesh = trimesh.creation.cylinder(radius=10.0, height=95.0, sections=512)
    mesh = trimesh.Trimesh(mesh.vertices, mesh.faces[1:], process=False)  # a hole: not a manifold
    _, f, _ = fine_mesh(mesh, np.sqrt(mesh.area / 5000) / 6)
    assert len(f) <= FINE_FACE_BUDGET
    em, made = eval_mesh(mesh)
    # The relaxed refinement is coarser than the points (about half of them on no face: a poor surface
    # for VSD, which the record says), but ADD's points are the same.
    assert made["fine_edge_relaxed"] and made["fine_edge_mm"] > made["point_spacing_mm"]
    assert np.array_equal(em.vertices, surface_points(mesh)) and made["points_on_faces"] > 0.3 * 5000


def test_a_mesh_over_the_budget_even_unrefined_is_taken_as_it_is(monkeypatch):
    mesh = trimesh.creation.cylinder(radius=10.0, height=95.0, sections=512)
    mesh = trimesh.Trimesh(mesh.vertices, mesh.faces[1:], process=False)
    monkeypatch.setattr(eval_model, "FINE_FACE_BUDGET", 1000)  # fewer than the mesh's own 2047 faces
    v, f, _ = fine_mesh(mesh, 0.1)
    assert len(f) == len(mesh.faces) and np.allclose(v, mesh.vertices)


def test_intake_writes_models_eval_that_validation_scores_on(tmp_path, monkeypatch):
    write_models(intake("bracket", CFG, obj_id=1, log=_quiet), tmp_path, CFG)
    models_info = json.loads((tmp_path / "models" / "models_info.json").read_text())
    assert json.loads((tmp_path / "models_eval" / "models_info.json").read_text()) == models_info
    model = trimesh.load(tmp_path / "models" / "obj_000001.ply", process=False)
    em = trimesh.load(tmp_path / "models_eval" / "obj_000001.ply", process=False)
    assert len(em.vertices) == 5000 and len(em.faces) > 1.8 * 5000
    # Its vertices are the even points drawn from models/ (stored as float32)...
    assert np.allclose(em.vertices, surface_points(model), atol=1e-5)
    # ...and validation takes them from the file, not by sampling again.
    monkeypatch.setattr(binsight.cad.model_points, "surface_points", lambda *a, **k: pytest.fail("sampled"))
    assert np.array_equal(eval_points(tmp_path, 1, model), np.asarray(em.vertices, float))
    record = json.loads((tmp_path / "models_eval" / "obj_000001_eval.json").read_text())
    assert record["points"] == 5000 and record["model"] == "models/obj_000001.ply"
    assert record["sha256"] == hashlib.sha256((tmp_path / "models_eval" / "obj_000001.ply").read_bytes()).hexdigest()
    assert check_dataset(tmp_path).models == [1]


def test_adding_an_object_to_a_dataset_without_models_eval_gives_every_object_its_evaluation_model(tmp_path):
    write_models(intake("bracket", CFG, obj_id=1, log=_quiet), tmp_path, CFG)
    first = (tmp_path / "models_eval" / "obj_000001.ply").read_bytes()
    for p in (tmp_path / "models_eval").iterdir():  # as a dataset written before models_eval/ existed
        p.unlink()
    (tmp_path / "models_eval").rmdir()
    write_models(intake("nut", CFG, obj_id=2, log=_quiet), tmp_path, CFG)
    assert (tmp_path / "models_eval" / "obj_000001.ply").read_bytes() == first  # the same as made directly
    assert (tmp_path / "models_eval" / "obj_000002.ply").is_file()
    assert json.loads((tmp_path / "models_eval" / "obj_000001_eval.json").read_text())["obj_id"] == 1
    assert check_dataset(tmp_path).models == [1, 2]


def test_an_intake_interrupted_between_the_two_folders_is_refused_then_finished_by_running_it_again(
    tmp_path, monkeypatch
):
    write_models(intake("bracket", CFG, obj_id=1, log=_quiet), tmp_path, CFG)
    real = atomic.write_bytes

    def crash_at_the_model(path, data):
        if "models_eval" not in str(path):
            raise KeyboardInterrupt
        real(path, data)

    monkeypatch.setattr(cad_intake.atomic, "write_bytes", crash_at_the_model)
    nut = intake("nut", CFG, obj_id=1, log=_quiet)  # the same object id, another part
    with pytest.raises(KeyboardInterrupt):
        write_models(nut, tmp_path, CFG)
    # models_eval/ holds the nut, models/ still the bracket: the pair is refused, not scored.
    with pytest.raises(BinsightError, match="was not made from models/obj_000001.ply") as err:
        check_dataset(tmp_path)
    assert str(tmp_path / "models_eval" / "obj_000001.ply") in str(err.value)
    model = trimesh.load(tmp_path / "models" / "obj_000001.ply", process=False)
    with pytest.raises(BinsightError, match="was not made from"):  # validation does not score on it either
        eval_points(tmp_path, 1, model)
    monkeypatch.setattr(cad_intake.atomic, "write_bytes", real)
    write_models(nut, tmp_path, CFG)
    assert check_dataset(tmp_path).models == [1]


def test_a_models_eval_missing_a_model_is_refused_naming_the_file(tmp_path):
    write_models(intake("bracket", CFG, obj_id=1, log=_quiet), tmp_path, CFG)
    ply = tmp_path / "models_eval" / "obj_000001.ply"
    ply.unlink()
    with pytest.raises(BinsightError, match="evaluation model of object 1 is missing") as err:
        check_dataset(tmp_path)
    assert str(ply) in str(err.value)


def test_a_models_eval_whose_info_differs_from_models_is_refused_naming_the_file_and_object(tmp_path):
    write_models(intake("bracket", CFG, obj_id=1, log=_quiet), tmp_path, CFG)
    info_path = tmp_path / "models_eval" / "models_info.json"
    info = json.loads(info_path.read_text())
    info["1"]["diameter"] *= 2
    info_path.write_text(json.dumps(info))
    with pytest.raises(BinsightError, match="differs from models/models_info.json") as err:
        check_dataset(tmp_path)
    assert str(info_path) in str(err.value) and "1" in str(err.value)
