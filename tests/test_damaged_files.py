"""Damaged files a user may feed in, each refused with the file named, a non-zero exit and no traceback."""

from __future__ import annotations

import shutil

import pytest
from synthetic_bop import make_dataset

from binsight.cli.main import main


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    return make_dataset(tmp_path_factory.mktemp("d") / "data", n_scenes=1, n_views=2, split="test")


def _copy(dataset, tmp_path):
    return shutil.copytree(dataset, tmp_path / "data")


@pytest.mark.parametrize("damage", ["missing", "truncated", "garbage"])
def test_check_reads_every_rgb_image_and_refuses_a_damaged_one(dataset, tmp_path, capsys, damage):
    data = _copy(dataset, tmp_path)
    rgb = next((data / "test" / "000000" / "rgb").iterdir())
    if damage == "missing":
        rgb.unlink()
    elif damage == "truncated":
        rgb.write_bytes(rgb.read_bytes()[:200])
    else:
        rgb.write_bytes(b"\x89PNG not really" * 40)
    assert main(["check", "--data", str(data)]) == 2
    err = capsys.readouterr().err
    assert rgb.name in err and "Traceback" not in err


@pytest.mark.parametrize("file", ["models/models_info.json", "test/000000/scene_camera.json"])
def test_json_that_is_not_utf8_is_refused_naming_the_byte(dataset, tmp_path, capsys, file):
    data = _copy(dataset, tmp_path)
    path = data / file
    path.write_bytes(b'{"1": \xff\xfe}')
    assert main(["check", "--data", str(data)]) == 2
    err = capsys.readouterr().err
    assert path.name in err and "not UTF-8" in err and "0xff" in err


def test_a_truncated_model_ply_is_refused_by_validate_naming_it(dataset, tmp_path, capsys):
    data = _copy(dataset, tmp_path)
    ply = data / "models" / "obj_000001.ply"
    ply.write_bytes(ply.read_bytes()[: len(ply.read_bytes()) // 2])
    assert main(["validate", "--data", str(data), "--oracle-only", "--out", str(tmp_path / "r")]) == 2
    err = capsys.readouterr().err
    assert "obj_000001.ply" in err and "Traceback" not in err and not (tmp_path / "r").exists()


@pytest.fixture(scope="module")
def matrix_fixture(tmp_path_factory):
    from damage_matrix import make_fixture

    return make_fixture(tmp_path_factory.mktemp("matrix") / "fixture")


def _sample():
    """Every case of `check` (fast), and of the other commands each damage kind once."""
    from damage_matrix import cases

    seen, out = set(), []
    for cmd, kind, dmg in cases():
        if cmd == "check" or (cmd, dmg) not in seen:
            seen.add((cmd, dmg))
            out.append((cmd, kind, dmg))
    return out


@pytest.mark.parametrize("case", _sample(), ids=lambda c: "/".join(c))
def test_the_damaged_file_matrix_case_exits_2_naming_the_file_with_nothing_written(matrix_fixture, tmp_path, case):
    from damage_matrix import run_case

    o = run_case(matrix_fixture, tmp_path / "case", *case)
    assert o.handled, o.why
