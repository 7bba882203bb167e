"""Bad inputs give clear errors naming the file or the key; crop and detector conventions hold."""

from __future__ import annotations

import numpy as np
import pytest
from synthetic_bop import make_dataset
from trainer_helpers import quiet, tiny_config

from binsight.cli.main import main
from binsight.io import bop as bop_io
from binsight.io.errors import BinsightError
from binsight.train.crops import CropMap, make_input, warp
from binsight.train.det_targets import centernet_targets, decode
from binsight.train.train import train


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    return make_dataset(tmp_path_factory.mktemp("inputs") / "data", n_scenes=1, n_views=2, size=(160, 128))


def test_a_folder_without_bop_files_is_refused(tmp_path):
    (tmp_path / "empty").mkdir()
    with pytest.raises(BinsightError, match="models_info.json.*not a BOP dataset"):
        train(tmp_path / "empty", tmp_path / "run", tiny_config(), log=quiet)


def test_models_without_scenes_are_refused(data, tmp_path):
    import shutil

    shutil.copytree(data / "models", tmp_path / "d" / "models")
    with pytest.raises(BinsightError, match="train_pbr.*no BOP scenes"):
        train(tmp_path / "d", tmp_path / "run", tiny_config(), log=quiet)


def test_an_unknown_object_id_is_refused_listing_the_known_ones(data, tmp_path):
    with pytest.raises(BinsightError, match=r"unknown object id 7; models_info.json has \[1\]"):
        train(data, tmp_path / "run", tiny_config("train.data.obj_id=7"), log=quiet)


def test_a_corrupt_image_is_refused_naming_it(data, tmp_path):
    import shutil

    bad = tmp_path / "bad"
    shutil.copytree(data, bad)
    img = bop_io.rgb_path(bad / "train_pbr" / "000000", 1)
    img.write_bytes(img.read_bytes()[:100])
    with pytest.raises(BinsightError, match=r"rgb/000001.png.*truncated or corrupt"):
        train(bad, tmp_path / "run", tiny_config(), log=quiet)
    assert not (tmp_path / "run" / "checkpoint.pt").exists()


def test_cli_maps_bad_input_and_bad_config_to_exit_2(data, tmp_path, capsys):
    assert main(["train", "--data", str(tmp_path / "nothing"), "--out", str(tmp_path / "r")]) == 2
    assert "dataset folder not found" in capsys.readouterr().err
    assert main(["train", "--data", str(data), "--out", str(tmp_path / "r"), "--set", "train.net.width=9"]) == 2
    assert "train.net.width" in capsys.readouterr().err
    assert main(["export", "--run", str(tmp_path / "r")]) == 2
    assert "checkpoint.pt" in capsys.readouterr().err


def test_crop_map_round_trips_and_matches_warp_sampling():
    m = CropMap.around(50.3, 40.7, 33.0, 32)
    ji = np.array([[0.0, 0.0], [31.0, 17.0], [12.5, 3.25]])
    assert np.allclose(m.to_crop(m.to_image(ji)), ji)
    inner = CropMap(4.0, 2.0, 0.5)
    assert np.allclose(m.compose(inner).to_image(ji), m.to_image(inner.to_image(ji)))
    # Nearest sampling picks the image pixel at the rounded image point of each crop pixel.
    img = np.arange(100 * 120, dtype=np.float32).reshape(100, 120)
    crop = warp(img, m, 32, nearest=True)
    jj, ii = np.meshgrid(np.arange(32), np.arange(32))
    uv = m.to_image(np.stack([jj, ii], -1).astype(float))
    assert np.mean(crop == img[np.round(uv[..., 1]).astype(int), np.round(uv[..., 0]).astype(int)]) > 0.99


def test_input_marks_holes_and_centres_depth_on_the_crop_median():
    depth = np.full((4, 4), 700.0, np.float32)
    depth[0, 0] = 0.0
    depth[1, 1] = 750.0
    x = make_input(np.zeros((4, 4, 3), np.uint8), depth, 100.0)
    assert x.shape == (5, 4, 4)
    assert x[4, 0, 0] == 0 and x[3, 0, 0] == 0 and x[4].sum() == 15
    assert x[3, 1, 1] == pytest.approx(0.5) and x[3, 2, 2] == 0
    assert np.allclose(x[:3], -2.0)


def test_centernet_targets_decode_back_to_the_boxes():
    boxes = np.array([[10, 20, 30, 16], [60, 8, 21, 40]], np.float32)
    t = centernet_targets(boxes, 40, 32, 4, 10)
    size = np.zeros((2, 32, 40), np.float32)
    off = np.zeros((2, 32, 40), np.float32)
    for n in range(2):
        r, c = divmod(int(t["index"][n]), 40)
        size[:, r, c] = np.exp(t["size"][n])
        off[:, r, c] = t["offset"][n]
    got, scores = decode(t["heatmap"], size, off, 4, 0.5, 10)
    assert np.allclose(scores, 1.0)
    assert np.allclose(got[np.argsort(got[:, 0])], boxes, atol=1e-4)


def test_flipped_detector_images_keep_their_boxes_on_the_parts():
    from binsight.config.train import AugmentConfig
    from binsight.train.augment import flip_boxes

    h, w = 32, 48
    rgb = np.zeros((h, w, 3), np.float32)
    depth = np.zeros((h, w), np.float32)
    boxes = np.array([[5, 3, 10, 6], [30, 20, 12, 9]], np.float32)
    for x, y, bw, bh in boxes.astype(int):
        rgb[y : y + bh, x : x + bw] = 1.0
        depth[y : y + bh, x : x + bw] = 700.0
    cfg = AugmentConfig(flip_prob=1.0)
    r2, d2, b2 = flip_boxes(rgb, depth, boxes, cfg, np.random.default_rng(0))
    assert not np.array_equal(r2, rgb)
    for x, y, bw, bh in b2.astype(int):  # every flipped box covers exactly a flipped part
        assert (d2[y : y + bh, x : x + bw] == 700.0).all() and r2[y : y + bh, x : x + bw].min() == 1.0
    assert (d2 > 0).sum() == (depth > 0).sum()


def test_narrow_nets_train_without_channels_last_where_onednn_would_corrupt_memory(data, tmp_path):
    # The tiny nets' 1x1 strided convs have 8 input channels: NHWC backward aborts on AVX-512 CPUs.
    from binsight.config.schema import load_config
    from binsight.train.train import build_models, channels_last_unsafe

    assert channels_last_unsafe(build_models(tiny_config().train, 11)) == [
        "keypoints.l2.0.down.0", "detector.l1.0.down.0", "detector.l2.0.down.0",
    ]
    assert channels_last_unsafe(build_models(load_config(None, []).train, 11)) == []
    lines: list[str] = []
    train(data, tmp_path / "run", tiny_config("train.detector.epochs=0"), log=lambda s: lines.append(str(s)))
    assert any("channels_last False" in s for s in lines)
    assert any("channels_last off" in s and "keypoints.l2.0.down.0" in s for s in lines)
