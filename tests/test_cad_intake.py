import json
import subprocess
import sys

import numpy as np
import trimesh

from binsight.cad.intake import intake, write_models
from binsight.config.schema import CadConfig
from binsight.io import bop as bop_io


def _quiet(*_a, **_k):
    pass


def test_cad_writes_bop_models_in_mm_centred_with_normals(tmp_path, shared_cad):
    cfg = CadConfig()
    res = intake(str(shared_cad / "wrench_spark_plug_19.ply"), cfg, log=_quiet)
    models = write_models(res, tmp_path, cfg)
    m = trimesh.load(models / "obj_000001.ply", process=False)
    lo, hi = m.bounds
    assert np.allclose((lo + hi) / 2, 0, atol=1e-6)  # BOP: bounding-box centre at the origin
    assert 'nx' in (models / "obj_000001.ply").read_bytes()[:400].decode("latin-1")
    info = bop_io.read_models_info(models / "models_info.json")[1]
    assert abs(info["diameter"] - 172.2) < 0.5  # README of shared/cad: ~172 mm
    assert np.allclose([info["min_x"], info["min_y"], info["min_z"]], lo, atol=1e-6)
    kp = json.loads((models / "obj_000001_keypoints.json").read_text())
    assert len(kp["keypoints"]) == 11 and kp["center_index"] == 10
    report = json.loads((models / "obj_000001_intake.json").read_text())
    assert report["units"]["units"] == "mm" and len(report["offset_mm"]) == 3


def test_offset_maps_file_coordinates_to_the_model_frame(tmp_path, shared_cad):
    src = trimesh.load(shared_cad / "angle_block.STL", force="mesh", process=False)
    res = intake(str(shared_cad / "angle_block.STL"), CadConfig(symmetry="none"), log=_quiet)
    moved = src.vertices * res.units.scale_to_mm - np.asarray(res.offset_mm)
    assert np.allclose(moved.min(0), res.mesh.vertices.min(0), atol=1e-6)


def test_non_watertight_multi_body_mesh_is_reported_not_refused(shared_cad):
    lines = []
    res = intake(str(shared_cad / "cycloidal.ply"), CadConfig(symmetry="none"), log=lines.append)
    assert not res.repair.watertight and res.repair.bodies > 50
    assert any("not watertight" in s for s in lines) and any("separate bodies" in s for s in lines)
    assert res.figures.volume is None


def test_repair_merges_split_vertices_of_stl(shared_cad):
    res = intake(str(shared_cad / "round.stl"), CadConfig(symmetry="none"), log=_quiet)
    assert res.repair.vertices_merged > 0 and res.repair.watertight


def test_same_input_gives_identical_files(tmp_path):
    for d in ("a", "b"):
        r = subprocess.run([sys.executable, "-m", "binsight.cli.main", "cad", "nut", "--out", str(tmp_path / d)],
                           capture_output=True, text=True)
        assert r.returncode == 0, r.stderr
        assert "symmetry: D6" in r.stdout
    for f in ("models/obj_000001.ply", "models/models_info.json", "models/obj_000001_keypoints.json",
              "models_eval/obj_000001.ply", "models_eval/models_info.json"):
        assert (tmp_path / "a" / f).read_bytes() == (tmp_path / "b" / f).read_bytes(), f


def test_second_object_is_added_to_models_info(tmp_path):
    cfg = CadConfig(symmetry="none")
    write_models(intake("bracket", cfg, obj_id=1, log=_quiet), tmp_path, cfg)
    write_models(intake("nut", cfg, obj_id=2, log=_quiet), tmp_path, cfg)
    info = bop_io.read_models_info(tmp_path / "models" / "models_info.json")
    assert sorted(info) == [1, 2]
    assert sorted(bop_io.read_models_info(tmp_path / "models_eval" / "models_info.json")) == [1, 2]
    assert all((tmp_path / "models_eval" / f"obj_00000{i}.ply").is_file() for i in (1, 2))
