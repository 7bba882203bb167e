"""BOP files written by Python are read by rust_core with identical values, and the other way round;
both sides refuse the same broken files and name the file and the field."""

import numpy as np
import pytest

import rust_core
from generator import bop_io
from generator.errors import BinsightError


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


def test_scene_camera_python_to_rust_and_back(tmp_path, rng):
    cams = _cams(rng)
    bop_io.write_scene_camera(tmp_path / "a.json", cams)
    _same(cams, rust_core.read_scene_camera(tmp_path / "a.json"))
    rust_core.write_scene_camera(tmp_path / "b.json", cams)
    _same(cams, bop_io.read_scene_camera(tmp_path / "b.json"))


def test_scene_gt_and_gt_info_round_trip_both_ways(tmp_path, rng):
    gt, info = _gt(rng), _info(rng)
    bop_io.write_scene_gt(tmp_path / "gt.json", gt)
    _same(gt, rust_core.read_scene_gt(tmp_path / "gt.json"))
    rust_core.write_scene_gt(tmp_path / "gt2.json", gt)
    _same(gt, bop_io.read_scene_gt(tmp_path / "gt2.json"))
    bop_io.write_scene_gt_info(tmp_path / "i.json", info)
    _same(info, rust_core.read_scene_gt_info(tmp_path / "i.json"))
    rust_core.write_scene_gt_info(tmp_path / "i2.json", info)
    _same(info, bop_io.read_scene_gt_info(tmp_path / "i2.json"))


def test_camera_and_results_csv_round_trip_both_ways(tmp_path, rng):
    cam = {"width": 640, "height": 512, "fx": 1083.0, "fy": 1083.0, "cx": 319.5, "cy": 255.5, "depth_scale": 0.1}
    bop_io.write_camera(tmp_path / "c.json", cam)
    _same(cam, rust_core.read_camera(tmp_path / "c.json"))
    rows = [{"scene_id": 1, "im_id": 2, "obj_id": 1, "score": 0.123456789, "R": _rot(rng),
             "t": rng.normal(size=3) * 100, "time": 0.5} for _ in range(3)]
    bop_io.write_results_csv(tmp_path / "r.csv", rows)
    _same(rows, rust_core.read_results_csv(tmp_path / "r.csv"))
    rust_core.write_results_csv(tmp_path / "r2.csv", rows)
    _same(rows, bop_io.read_results_csv(tmp_path / "r2.csv"))


def test_images_round_trip_both_ways(tmp_path, rng):
    depth = (rng.uniform(600, 800, size=(12, 16)) / 0.1).round() * 0.1
    depth[0, :3] = 0
    bop_io.write_depth_png(tmp_path / "d.png", depth, 0.1)
    raw = rust_core.read_png_u16(tmp_path / "d.png")
    assert np.array_equal(raw, np.round(depth / 0.1).astype(np.uint16))
    rust_core.write_png_u16(tmp_path / "d2.png", raw)
    assert np.array_equal(bop_io.read_depth_png(tmp_path / "d2.png", 0.1), raw.astype(np.float32) * np.float32(0.1))
    mask = rng.uniform(size=(12, 16)) > 0.5
    bop_io.write_mask(tmp_path / "m.png", mask)
    assert np.array_equal(rust_core.read_png_u8(tmp_path / "m.png") > 0, mask)
    rust_core.write_png_u8(tmp_path / "m2.png", (mask * 255).astype(np.uint8))
    assert np.array_equal(bop_io.read_mask(tmp_path / "m2.png"), mask)
    exact = rng.uniform(500, 900, size=(12, 16)).astype(np.float32)
    bop_io.write_exr(tmp_path / "e.exr", exact)
    assert np.array_equal(rust_core.read_exr(tmp_path / "e.exr"), exact)
    rust_core.write_exr(tmp_path / "e2.exr", exact)
    assert np.array_equal(bop_io.read_exr(tmp_path / "e2.exr"), exact)


@pytest.mark.parametrize(
    ("content", "python_match", "rust_match"),
    [
        ('{"0": {"cam_K": [1, 0, 0, 0, 1, 0, 0, 0, 1], "depth', "truncated", "truncated"),
        ('{"0": {"cam_K": [1, 0, 0, 0, 1, 0, 0, 0], "depth_scale": 1}}', "expected 9 numbers, got 8",
         "expected 9 numbers, got 8"),
        ('{"x": {"cam_K": [1, 0, 0, 0, 1, 0, 0, 0, 1]}}', "not a non-negative integer", "not a non-negative integer"),
        ('{"0": {"cam_K": [1, 0, 0, 0, 1, 0, 0, 0, "a"]}}', r"cam_K\[8\]", r"cam_K\[8\]"),
        ('{"0": {"cam_K": [1, 0, 0, 0, 1, 0, 0, 0, 1], "cam_R_w2c": [2, 0, 0, 0, 2, 0, 0, 0, 2], '
         '"cam_t_w2c": [0, 0, 0]}}', "not a rotation", "not a rotation"),
    ],
)
def test_both_readers_refuse_broken_scene_camera(tmp_path, content, python_match, rust_match):
    p = tmp_path / "scene_camera.json"
    p.write_text(content)
    with pytest.raises(BinsightError, match=python_match) as e:
        bop_io.read_scene_camera(p)
    assert "scene_camera.json" in str(e.value)
    with pytest.raises(rust_core.BopFormatError, match=rust_match) as e2:
        rust_core.read_scene_camera(p)
    assert "scene_camera.json" in str(e2.value)


def test_missing_files_raise_file_not_found_in_rust_and_name_the_file(tmp_path):
    with pytest.raises(FileNotFoundError, match="scene_gt.json"):
        rust_core.read_scene_gt(tmp_path / "scene_gt.json")
    with pytest.raises(BinsightError, match="scene_gt.json.*not found"):
        bop_io.read_scene_gt(tmp_path / "scene_gt.json")


def test_corrupt_images_are_refused_by_both_sides(tmp_path):
    bop_io.write_mask(tmp_path / "m.png", np.ones((32, 32), bool))
    data = (tmp_path / "m.png").read_bytes()
    (tmp_path / "m.png").write_bytes(data[: len(data) // 2])
    with pytest.raises(rust_core.BopFormatError, match="m.png"):
        rust_core.read_png_u8(tmp_path / "m.png")
    with pytest.raises(BinsightError, match="m.png"):
        bop_io.read_mask(tmp_path / "m.png")
    with pytest.raises(rust_core.BopFormatError, match="16-bit"):
        bop_io.write_mask(tmp_path / "ok.png", np.ones((4, 4), bool))
        rust_core.read_png_u16(tmp_path / "ok.png")


def _scene(tmp_path, rng, size=(16, 12)):
    sc = tmp_path / "000000"
    cams, gt = _cams(rng), _gt(rng)
    bop_io.write_scene_camera(sc / "scene_camera.json", cams)
    bop_io.write_scene_gt(sc / "scene_gt.json", gt)
    w, h = size
    for im_id in cams:
        bop_io.write_depth_png(bop_io.depth_path(sc, im_id), np.full((h, w), 700.0), 0.1)
        bop_io.write_exr(bop_io.depth_gt_path(sc, im_id), np.full((h, w), 700.0, np.float32))
        for i in range(len(gt[im_id])):
            for visib in (False, True):
                bop_io.write_mask(bop_io.mask_path(sc, im_id, i, visib), np.zeros((h, w), bool))
    return sc


def test_rust_loads_a_whole_scene_without_python_help(tmp_path, rng):
    sc = _scene(tmp_path, rng)
    r = rust_core.check_scene(sc)
    assert r["im_ids"] == [0, 1, 2, 3] and (r["width"], r["height"]) == (16, 12) and r["n_gt"] == 12
    d = rust_core.scene_depth_mm(sc, 2)
    assert d.shape == (12, 16) and np.allclose(d, 700.0, atol=1e-3)


def test_rust_refuses_a_mask_of_the_wrong_size(tmp_path, rng):
    sc = _scene(tmp_path, rng)
    bop_io.write_mask(bop_io.mask_path(sc, 1, 2, True), np.zeros((10, 16), bool))
    with pytest.raises(rust_core.BopFormatError, match=r"000001_000002.png.*size.*16x10"):
        rust_core.check_scene(sc)


def test_rust_refuses_a_missing_mask(tmp_path, rng):
    sc = _scene(tmp_path, rng)
    bop_io.mask_path(sc, 3, 0, False).unlink()
    with pytest.raises(FileNotFoundError, match="000003_000000.png"):
        rust_core.check_scene(sc)
