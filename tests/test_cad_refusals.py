"""Bad CAD input is refused with the file and the problem named, exit 2, and nothing written."""

import subprocess
import sys

import numpy as np
import pytest
import trimesh

from binsight.cad.load import load_mesh
from binsight.config.schema import CadConfig
from binsight.io.errors import BinsightError


def _write_stl(path, vertices, faces):
    m = trimesh.Trimesh(vertices=np.asarray(vertices, float), faces=np.asarray(faces), process=False)
    path.write_bytes(m.export(file_type="stl"))
    return path


def test_unparsable_file_is_refused(tmp_path):
    p = tmp_path / "garbage.stl"
    p.write_bytes(b"solid x\n facet normal oops\n" + bytes(range(256)))
    with pytest.raises(BinsightError, match=r"garbage.stl.*(does not parse|no faces)"):
        load_mesh(p, 1000)


def test_truncated_binary_stl_is_refused(tmp_path, shared_cad):
    data = (shared_cad / "round.stl").read_bytes()
    p = tmp_path / "cut.stl"
    p.write_bytes(data[: len(data) // 3])
    with pytest.raises(BinsightError, match="cut.stl"):
        load_mesh(p, 1_000_000)


def test_mesh_without_faces_is_refused(tmp_path):
    p = tmp_path / "points.ply"
    p.write_text("ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\n"
                 "property float z\nend_header\n0 0 0\n1 0 0\n0 1 0\n")
    with pytest.raises(BinsightError, match="no faces"):
        load_mesh(p, 1000)


def test_nan_vertices_are_refused(tmp_path):
    box = trimesh.creation.box((10, 10, 10))
    v = box.vertices.copy()
    v[3, 1] = np.nan
    p = tmp_path / "nan.ply"
    p.write_bytes(trimesh.Trimesh(v, box.faces, process=False).export(file_type="ply", encoding="ascii"))
    with pytest.raises(BinsightError, match=r"nan.ply.*NaN or infinite"):
        load_mesh(p, 1000)


def test_zero_area_is_refused(tmp_path):
    p = _write_stl(tmp_path / "line.stl", [[0, 0, 0], [1, 1, 1], [2, 2, 2], [3, 3, 3]], [[0, 1, 2], [1, 2, 3]])
    with pytest.raises(BinsightError, match="zero surface area"):
        load_mesh(p, 1000)


def test_flat_mesh_with_zero_volume_is_refused(tmp_path):
    plane = trimesh.creation.box((10, 10, 10))
    v = plane.vertices.copy()
    v[:, 2] = 0.0
    p = _write_stl(tmp_path / "flat.stl", v, plane.faces)
    with pytest.raises(BinsightError, match="zero volume"):
        load_mesh(p, 1000)


def test_face_limit_is_enforced_and_named(tmp_path, shared_cad):
    with pytest.raises(BinsightError, match=r"more than the limit of 100 \(cad.max_faces\)"):
        load_mesh(shared_cad / "round.stl", 100)


def test_missing_and_unsupported_files_are_refused(tmp_path):
    with pytest.raises(BinsightError, match="not found"):
        load_mesh(tmp_path / "nope.stl", 1000)
    (tmp_path / "part.step").write_text("ISO-10303-21;")
    with pytest.raises(BinsightError, match="unsupported format"):
        load_mesh(tmp_path / "part.step", 1000)


def test_cli_exits_2_and_writes_nothing_on_bad_input(tmp_path):
    bad = _write_stl(tmp_path / "flat.stl", [[0, 0, 0], [10, 0, 0], [0, 10, 0], [10, 10, 0]], [[0, 1, 2], [1, 3, 2]])
    out = tmp_path / "out"
    r = subprocess.run(
        [sys.executable, "-m", "binsight.cli.main", "cad", str(bad), "--out", str(out)], capture_output=True, text=True
    )
    assert r.returncode == 2
    assert "flat.stl" in r.stderr and "zero volume" in r.stderr
    assert not out.exists()


def test_cli_rejects_a_bad_config_value_before_loading(tmp_path):
    r = subprocess.run(
        [sys.executable, "-m", "binsight.cli.main", "cad", "bracket", "--out", str(tmp_path / "o"),
         "--set", "cad.max_faces=1"],
        capture_output=True, text=True,
    )
    assert r.returncode == 2
    assert "cad.max_faces" in r.stderr and "greater than or equal to 4" in r.stderr
    assert not (tmp_path / "o").exists()


def test_default_face_limit_is_two_million():
    assert CadConfig().max_faces == 2_000_000
