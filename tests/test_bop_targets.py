"""The BOP ecosystem's files: results named as bop_toolkit parses them, and its test target lists."""

from __future__ import annotations

import numpy as np
import pytest

from binsight.config.schema import load_config
from binsight.io import bop as bop_io
from binsight.io.errors import BinsightError
from binsight.io.targets import enumerate_test_targets, write_test_targets


def _toolkit_parse(name: str) -> tuple[str, str, str, str | None]:
    """bop_toolkit's inout.parse_result_filename, as its docs define it: method, dataset, split, type."""
    method, rest = name.removesuffix(".csv").split("_")[:2]
    dataset, split, *split_type = rest.split("-")
    return method, dataset, split, split_type[0] if split_type else None


@pytest.mark.parametrize(("method", "dataset", "split", "parsed"), [
    ("binsight", "bracket", "test", ("binsight", "bracket", "test", None)),
    ("binsight-ours", "data", "train_pbr", ("binsight-ours", "data", "train", "pbr")),
])
def test_results_file_names_parse_back_as_bop_toolkit_reads_them(method, dataset, split, parsed):
    assert _toolkit_parse(bop_io.results_filename(method, dataset, split)) == parsed


@pytest.mark.parametrize(("method", "dataset", "field"), [
    ("my_method", "data", "validate.bop_method"), ("ours.v2", "data", "validate.bop_method"),
    ("binsight", "my-data", "validate.bop_dataset"), ("binsight", "", "validate.bop_dataset"),
])
def test_a_name_the_toolkit_would_misparse_is_refused_naming_the_key(method, dataset, field):
    with pytest.raises(BinsightError, match=field):
        bop_io.results_filename(method, dataset, "test")


def test_the_config_refuses_such_names_too():
    with pytest.raises(BinsightError, match="validate.bop_method"):
        load_config(None, ["validate.bop_method=a_b"])
    assert load_config(None, ["validate.bop_dataset=bins2"]).validation.bop_dataset == "bins2"


def _scene(root, scene_id: int, visib: dict[int, list[tuple[int, float]]]) -> None:
    """A scene's scene_gt / scene_gt_info: per image, (obj_id, visib_fract) of each instance."""
    sc = root / "test" / f"{scene_id:06d}"
    pose = {"cam_R_m2c": np.eye(3), "cam_t_m2c": np.array([0.0, 0.0, 700.0])}
    bop_io.write_scene_gt(sc / "scene_gt.json", {i: [{**pose, "obj_id": o} for o, _ in v] for i, v in visib.items()})
    box = {"bbox_obj": [0, 0, 1, 1], "bbox_visib": [0, 0, 1, 1], "px_count_all": 10, "px_count_valid": 5,
           "px_count_visib": 5}
    bop_io.write_scene_gt_info(sc / "scene_gt_info.json",
                               {i: [{**box, "visib_fract": f} for _, f in v] for i, v in visib.items()})


def test_targets_count_each_images_instances_at_least_a_tenth_visible(tmp_path):
    _scene(tmp_path, 0, {0: [(1, 0.9), (1, 0.05), (2, 0.1)], 1: [(1, 0.0)]})
    _scene(tmp_path, 3, {0: [(1, 0.5), (1, 0.6)]})
    (tmp_path / "test" / ".000004.partial").mkdir()  # an unfinished scene is no target
    bop19, bop24 = enumerate_test_targets(tmp_path)
    assert bop19 == [{"scene_id": 0, "im_id": 0, "obj_id": 1, "inst_count": 1},
                     {"scene_id": 0, "im_id": 0, "obj_id": 2, "inst_count": 1},
                     {"scene_id": 3, "im_id": 0, "obj_id": 1, "inst_count": 2}]
    assert bop24 == [{"scene_id": 0, "im_id": 0}, {"scene_id": 0, "im_id": 1}, {"scene_id": 3, "im_id": 0}]
    write_test_targets(tmp_path)
    assert bop_io.read_json(tmp_path / "test_targets_bop19.json") == bop19
    assert bop_io.read_json(tmp_path / "test_targets_bop24.json") == bop24


def test_bop_params_prints_the_dataset_params_entry_of_a_dataset(tmp_path, capsys):
    from synthetic_bop import make_dataset

    from binsight.cli.main import main

    data = make_dataset(tmp_path / "bins", n_scenes=2, n_views=2, size=(160, 128), split="test")
    assert main(["bop-params", str(data)]) == 0
    assert main(["bop-params", "--data", str(data)]) == 0  # the dataset as every reading command takes it
    assert main(["bop-params", "--data", str(data), str(tmp_path)]) == 2
    out = capsys.readouterr().out
    assert '"bins": [1],  # obj_ids' in out and 'elif dataset_name == "bins":' in out
    assert '{"train": [], "test": [0, 1]}[split]' in out and 'p["im_size"] = (160, 128)' in out
    lo, hi = (float(x) for x in out.split('p["depth_range"] = (')[1].split(")")[0].split(", "))
    assert 0 < lo <= hi
    assert main(["bop-params", str(data), "--name", "my_bins"]) == 2
    assert "--name" in capsys.readouterr().err
