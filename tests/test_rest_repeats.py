"""Repeat-factor sampling over the part's rests: the factors, the copies, the bracket's rests, and a run."""

from __future__ import annotations

import json
import re
import shutil

import numpy as np
import pytest
from synthetic_bop import make_dataset
from trainer_helpers import tiny_config

from generator.errors import BinsightError
from generator.parts import build_part
from trainer import rest_balance as rb
from trainer.train import load_checkpoint, prepare, train


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    return make_dataset(tmp_path_factory.mktemp("rests") / "data", n_scenes=2, n_views=2, size=(160, 128))


def test_a_rest_holding_a_fifth_of_the_crops_is_used_twice_at_threshold_one_half():
    rests = np.array([2] * 80 + [1] * 20)
    reps, table = rb.repeat_counts(rests, 0.5)
    assert table == {1: (20, 2), 2: (80, 1)}  # round(sqrt(0.5 / 0.2)) = 2; sqrt(0.5 / 0.8) < 1
    assert reps.tolist() == [1] * 80 + [2] * 20
    assert rb.repeat_counts(rests, 0.0)[0].tolist() == [1] * 100


def test_each_copy_of_a_repeated_crop_has_its_own_number():
    idx, copy = rb.expand(np.array([5, 7, 9]), np.array([1, 3, 2]))
    assert idx.tolist() == [5, 7, 7, 7, 9, 9]
    assert copy.tolist() == [0, 0, 1, 2, 0, 1]


def test_the_bracket_standing_on_its_edge_is_the_rest_of_its_extrusion_axis(tmp_path):
    path = tmp_path / "bracket.ply"
    build_part("bracket").export(path)
    axes = rb.principal_axes(path)
    edge = rb.rest_of(np.array([0.0, 1.0, 0.0]), axes)  # extrusion (y) up
    assert abs(axes[edge] @ [0, 1, 0]) > 0.99
    assert rb.rest_of(np.array([0.0, -1.0, 0.0]), axes) == edge  # upside down is the same rest
    assert rb.rest_of(np.array([0.0, 0.0, 1.0]), axes) != edge  # lying flat is another


def test_copies_of_a_crop_get_their_own_jitter_and_copy_zero_is_the_plain_crop(data):
    prep = prepare(data, tiny_config().train, log=lambda _s: None)
    kp = prep.kp_data
    a, b, c = kp.item(0, 0, True), kp.item(0, 0, True, 0), kp.item(0, 0, True, 1)
    assert np.array_equal(a["input"], b["input"])
    assert not np.array_equal(a["input"], c["input"])


def test_a_run_with_rest_repeats_takes_more_steps_and_logs_the_repeats(data, tmp_path):
    lines: list[str] = []
    sets = ("train.detector.epochs=0", "train.data.val_fraction=0")
    plain = train(data, tmp_path / "plain", tiny_config(*sets), log=lines.append)
    assert not any("rest repeats" in s for s in lines)
    rep = train(data, tmp_path / "rep", tiny_config(*sets, "train.data.rest_repeat_threshold=1.0"), log=lines.append)
    logged = [s for s in lines if s.startswith("rest repeats")]
    assert len(logged) == 1
    crops = sum(int(c) * int(r) for c, r in re.findall(r"axis \d: (\d+) x (\d+)", logged[0]))
    assert rep["global_step"] == crops // 4 > plain["global_step"]  # batch 4, one epoch
    assert load_checkpoint(tmp_path / "rep")["finished"]


def test_rest_repeats_without_the_worlds_up_are_refused_naming_the_field(data, tmp_path):
    copy = tmp_path / "data"
    shutil.copytree(data, copy)
    for cam_file in (copy / "train_pbr").glob("*/scene_camera.json"):
        cams = json.loads(cam_file.read_text())
        cam_file.write_text(json.dumps({k: {f: v for f, v in c.items() if "w2c" not in f} for k, c in cams.items()}))
    with pytest.raises(BinsightError, match="rest_repeat_threshold"):
        train(copy, tmp_path / "run", tiny_config("train.data.rest_repeat_threshold=0.5"), log=lambda _s: None)
