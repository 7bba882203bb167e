"""train.data.on_edge_repeat: crops of parts standing on edge drawn several times per epoch."""

from __future__ import annotations

import json
import shutil

import pytest
from synthetic_bop import make_dataset
from trainer_helpers import quiet, tiny_config

from binsight.io.errors import BinsightError
from binsight.train import dataset as ds
from binsight.train.train import _indices, prepare


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    return make_dataset(tmp_path_factory.mktemp("edge") / "data", n_scenes=3, n_views=2, n_instances=6)


def test_on_edge_training_crops_are_repeated_and_validation_is_untouched(data):
    base = prepare(data, tiny_config().train, log=quiet)
    rep = prepare(data, tiny_config("train.data.on_edge_repeat=3").train, log=quiet)
    instances = [i for img in base.images for i in img.instances]
    edge = ds.on_edge(data, base.obj, instances)
    train_edge = [k for k, (i, e) in enumerate(zip(instances, edge, strict=True))
                  if e and i.scene_id in base.train_scenes]
    assert 0 < len(train_edge) < len(instances)  # the random poses hold both
    n = len(base.kp_data)
    assert len(rep.kp_data) == n + 2 * len(train_edge)
    # the first n patches are the same crops in the same order, the repeats follow
    assert all(a.box == b.box for a, b in zip(base.kp_data.patches, rep.kp_data.patches[:n], strict=True))
    assert all(rep.kp_data.patches[n + j] is rep.kp_data.patches[k] for j, k in enumerate(train_edge * 2))
    assert list(_indices(rep.kp_data.patches, rep.val_scenes)) == list(_indices(base.kp_data.patches,
                                                                                  base.val_scenes))
    # a repeat is its own draw: another jitter than the crop it repeats
    a = rep.kp_data.item(train_edge[0], 0, train=True)["kp_crop"]
    b = rep.kp_data.item(n, 0, train=True)["kp_crop"]
    assert (abs(a - b) > 1e-3).any()


def test_repeats_without_the_world_frame_are_refused_naming_the_camera_file(data, tmp_path):
    d = tmp_path / "d"
    shutil.copytree(data, d)
    cam = d / "train_pbr" / "000000" / "scene_camera.json"
    cams = json.loads(cam.read_text())
    for c in cams.values():
        del c["cam_R_w2c"], c["cam_t_w2c"]
    cam.write_text(json.dumps(cams))
    with pytest.raises(BinsightError, match="000000/scene_camera.json.*cam_R_w2c.*on_edge_repeat"):
        prepare(d, tiny_config("train.data.on_edge_repeat=2").train, log=quiet)
