"""BOP files written by binsight.io.bop read back with identical values; broken files are refused
naming the file and the field; a whole scene folder is checked for agreeing files."""

import shutil

import numpy as np
import pytest

from binsight.io import bop as bop_io
from binsight.io.check import check_scene
from binsight.io.errors import BinsightError


def _rot(rng):
    q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    return q * np.sign(np.linalg.det(q))


@pytest.fixture
def rng():
    return np.random.default_rng(42)


def _cams(rng):
    K = np.array([[1083.0, 0, 319.5], [0, 1083.0, 255.5], [0, 0, 1]])
    return {i: {"cam_K": K, "depth_scale": 0.1, "cam_R_w2c": _rot(rng), "cam_t_w2c": rng.normal(size=3) * 300}
            for i in range(4)}


def _gt(rng):
    return {i: [{"cam_R_m2c": _rot(rng), "cam_t_m2c": rng.normal(size=3) * 100, "obj_id": 1} for _ in range(3)]
            for i in range(4)}


def _info(rng):
    return {i: [{"bbox_obj": [1, 2, 30, 40], "bbox_visib": [3, 4, 10, 12], "px_count_all": 1200,
                 "px_count_valid": 1000, "px_count_visib": 900, "visib_fract": 0.75}] for i in range(2)}


def _same(a, b):
    if isinstance(a, dict):
        assert sorted(a) == sorted(b)
        for k in a:
            _same(a[k], b[k])
    elif isinstance(a, list | tuple):
        assert len(a) == len(b)
        for x, y in zip(a, b, strict=True):
            _same(x, y)
    else:
        assert np.array_equal(np.asarray(a), np.asarray(b)), (a, b)


def test_scene_camera_gt_and_gt_info_round_trip(tmp_path, rng):
    cams, gt, info = _cams(rng), _gt(rng), _info(rng)
    bop_io.write_scene_camera(tmp_path / "a.json", cams)
    _same(cams, bop_io.read_scene_camera(tmp_path / "a.json"))
    bop_io.write_scene_gt(tmp_path / "gt.json", gt)
    _same(gt, bop_io.read_scene_gt(tmp_path / "gt.json"))
    bop_io.write_scene_gt_info(tmp_path / "i.json", info)
    _same(info, bop_io.read_scene_gt_info(tmp_path / "i.json"))


def test_camera_and_results_csv_round_trip(tmp_path, rng):
    cam = {"width": 640, "height": 512, "fx": 1083.0, "fy": 1083.0, "cx": 319.5, "cy": 255.5, "depth_scale": 0.1}
    bop_io.write_camera(tmp_path / "c.json", cam)
    _same(cam, bop_io.read_camera(tmp_path / "c.json"))
    rows = [{"scene_id": 1, "im_id": 2, "obj_id": 1, "score": 0.123456789, "R": _rot(rng),
             "t": rng.normal(size=3) * 100, "time": 0.5} for _ in range(3)]
    bop_io.write_results_csv(tmp_path / "r.csv", rows)
    _same(rows, bop_io.read_results_csv(tmp_path / "r.csv"))


def test_images_round_trip_exactly(tmp_path, rng):
    depth = (rng.uniform(600, 800, size=(12, 16)) / 0.1).round() * 0.1
    depth[0, :3] = 0
    bop_io.write_depth_png(tmp_path / "d.png", depth, 0.1)
    raw = np.round(depth / 0.1).astype(np.uint16)
    assert np.array_equal(bop_io.read_depth_png(tmp_path / "d.png", 0.1), raw.astype(np.float32) * np.float32(0.1))
    mask = rng.uniform(size=(12, 16)) > 0.5
    bop_io.write_mask(tmp_path / "m.png", mask)
    assert np.array_equal(bop_io.read_mask(tmp_path / "m.png"), mask)
    exact = rng.uniform(500, 900, size=(12, 16)).astype(np.float32)
    bop_io.write_exr(tmp_path / "e.exr", exact)
    assert np.array_equal(bop_io.read_exr(tmp_path / "e.exr"), exact)


def test_rgb_is_found_as_png_or_jpeg_and_jpeg_keeps_the_image_close(tmp_path, rng):
    sc = tmp_path / "000000"
    assert bop_io.rgb_path(sc, 3).name == "000003.png"  # nothing there yet: the PNG's name
    yy, xx = np.mgrid[0:32, 0:48]  # smooth, as renders are (iid pixel noise is JPEG's worst case)
    rgb = np.stack([80 + 3 * xx, 60 + 4 * yy, 150 + 0 * xx], axis=-1).astype(np.uint8)
    bop_io.write_rgb(bop_io.rgb_path(sc, 3, ".jpg"), rgb, jpeg_quality=95)
    assert bop_io.rgb_path(sc, 3).name == "000003.jpg"
    back = bop_io.read_rgb(bop_io.rgb_path(sc, 3))
    assert back.shape == rgb.shape and np.abs(back.astype(int) - rgb).mean() < 2
    bop_io.write_rgb(bop_io.rgb_path(sc, 3, ".png"), rgb)
    assert bop_io.rgb_path(sc, 3).name == "000003.png"  # PNG first where both are
    assert np.array_equal(bop_io.read_rgb(bop_io.rgb_path(sc, 3)), rgb)


@pytest.mark.parametrize(
    ("content", "match"),
    [
        ('{"0": {"cam_K": [1, 0, 0, 0, 1, 0, 0, 0, 1], "depth', "truncated"),
        ('{"0": {"cam_K": [1, 0, 0, 0, 1, 0, 0, 0], "depth_scale": 1}}', "expected 9 numbers, got 8"),
        ('{"x": {"cam_K": [1, 0, 0, 0, 1, 0, 0, 0, 1]}}', "not a non-negative integer"),
        ('{"0": {"cam_K": [1, 0, 0, 0, 1, 0, 0, 0, "a"]}}', r"cam_K\[8\]"),
        ('{"0": {"cam_K": [1, 0, 0, 0, 1, 0, 0, 0, 1], "cam_R_w2c": [2, 0, 0, 0, 2, 0, 0, 0, 2], '
         '"cam_t_w2c": [0, 0, 0]}}', "not a rotation"),
    ],
)
def test_broken_scene_camera_is_refused_naming_the_file(tmp_path, content, match):
    p = tmp_path / "scene_camera.json"
    p.write_text(content)
    with pytest.raises(BinsightError, match=match) as e:
        bop_io.read_scene_camera(p)
    assert "scene_camera.json" in str(e.value)


def test_a_missing_file_is_refused_naming_it(tmp_path):
    with pytest.raises(BinsightError, match="scene_gt.json.*not found"):
        bop_io.read_scene_gt(tmp_path / "scene_gt.json")


def test_corrupt_or_mistyped_images_are_refused(tmp_path):
    bop_io.write_mask(tmp_path / "m.png", np.ones((32, 32), bool))
    data = (tmp_path / "m.png").read_bytes()
    (tmp_path / "m.png").write_bytes(data[: len(data) // 2])
    with pytest.raises(BinsightError, match="m.png"):
        bop_io.read_mask(tmp_path / "m.png")
    bop_io.write_mask(tmp_path / "ok.png", np.ones((4, 4), bool))
    with pytest.raises(BinsightError, match="16-bit"):
        bop_io.read_depth_png(tmp_path / "ok.png", 0.1)


def _scene(tmp_path, rng, size=(16, 12)):
    sc = tmp_path / "000000"
    cams, gt = _cams(rng), _gt(rng)
    bop_io.write_scene_camera(sc / "scene_camera.json", cams)
    bop_io.write_scene_gt(sc / "scene_gt.json", gt)
    entry = _info(rng)[0][0]
    bop_io.write_scene_gt_info(sc / "scene_gt_info.json", {i: [entry] * len(g) for i, g in gt.items()})
    w, h = size
    for im_id in cams:
        bop_io.write_rgb(bop_io.rgb_path(sc, im_id, ".png"), np.zeros((h, w, 3), np.uint8))
        bop_io.write_depth_png(bop_io.depth_path(sc, im_id), np.full((h, w), 700.0), 0.1)
        bop_io.write_exr(bop_io.depth_gt_path(sc, im_id), np.full((h, w), 700.0, np.float32))
        for i in range(len(gt[im_id])):
            for visib in (False, True):
                bop_io.write_mask(bop_io.mask_path(sc, im_id, i, visib), np.zeros((h, w), bool))
    return sc


def test_a_whole_scene_is_checked_and_summarised(tmp_path, rng):
    sc = _scene(tmp_path, rng)
    r = check_scene(sc)
    assert r.im_ids == [0, 1, 2, 3] and (r.width, r.height) == (16, 12) and r.n_gt == 12


def test_a_mask_of_the_wrong_size_is_refused(tmp_path, rng):
    sc = _scene(tmp_path, rng)
    bop_io.write_mask(bop_io.mask_path(sc, 1, 2, True), np.zeros((10, 16), bool))
    with pytest.raises(BinsightError, match=r"000001_000002.png.*size.*16x10"):
        check_scene(sc)


def test_a_missing_mask_is_refused_naming_it(tmp_path, rng):
    sc = _scene(tmp_path, rng)
    bop_io.mask_path(sc, 3, 0, False).unlink()
    with pytest.raises(BinsightError, match="000003_000000.png.*not found"):
        check_scene(sc)


def test_mask_and_ideal_depth_folders_are_optional_as_in_bop_but_gt_info_is_not(tmp_path, rng):
    sc = _scene(tmp_path, rng)
    for folder in ("mask", "mask_visib", "depth_gt"):
        shutil.rmtree(sc / folder)
    assert check_scene(sc).n_gt == 12
    (sc / "scene_gt_info.json").unlink()
    with pytest.raises(BinsightError, match="scene_gt_info.json.*not found"):
        check_scene(sc)


def test_gt_info_with_another_count_than_scene_gt_is_refused(tmp_path, rng):
    sc = _scene(tmp_path, rng)
    bop_io.write_scene_gt_info(sc / "scene_gt_info.json", _info(rng))
    with pytest.raises(BinsightError, match=r"scene_gt_info.json.*field '0'.*1 entries but scene_gt.json has 3"):
        check_scene(sc)
