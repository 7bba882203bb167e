"""Simulated active stereo: diffuse parts give dense, accurate depth; shiny metal loses coverage and
gets a heavy error tail, as on a real sensor."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from binsight.config.schema import StereoConfig, load_config
from binsight.io import bop as bop_io
from binsight.render.generate import generate
from binsight.stereo.matching import disparity_range, stereo_depth

# A small top-down scene at 0.7 m: 480x384, one view, four parts. Part pixels hidden from the right
# camera by another part can have no stereo depth on any sensor, so the valid fraction depends on how
# the parts fell: this seed gives a scene with few such occlusions (seed 0 has more: 94% valid).
SMALL = [
    "generate.scenes=1",
    "generate.seed=1",
    "generate.camera.width=480", "generate.camera.height=384", "generate.camera.fx=812.25", "generate.camera.fy=812.25",
    "generate.view_plan.views=1", "generate.view_plan.polar_deg=[0, 0]", "generate.view_plan.distance_mm=[700, 700]",
    "generate.view_plan.lookat_jitter_mm=0", "generate.parts.count=[4, 4]",
    # The left IR image comes from the RGB render (stereo.shared_left_render), so it gets these samples.
    "generate.render.samples=16",
    "generate.stereo.samples=16", "generate.stereo.denoise=false", "generate.stereo.keep_ir=true",
]
NO_WEAR = "generate.material.wear=[0, 0]"
DIFFUSE = ["generate.material.metallic=[0, 0]", "generate.material.roughness=[0.8, 0.8]", NO_WEAR]
METAL = ["generate.material.metallic=[1, 1]", "generate.material.roughness=[0.15, 0.15]", NO_WEAR]


def _quality(tmp: Path, name: str, material: list[str]) -> dict:
    out = tmp / name
    generate(load_config(None, SMALL + material), out, "test")
    sc = out / "test" / "000000"
    assert (sc / "ir_left" / "000000.png").exists() and (sc / "ir_right" / "000000.png").exists()
    meta = json.loads((sc / "stereo_meta.json").read_text())["per_image"]["0"]
    # depth/ holds the stereo depth, depth_gt/ the ideal one; they differ.
    cams = bop_io.read_scene_camera(sc / "scene_camera.json")
    d = bop_io.read_depth_png(bop_io.depth_path(sc, 0), cams[0]["depth_scale"])
    g = bop_io.read_exr(bop_io.depth_gt_path(sc, 0))
    assert not np.array_equal(d > 0, g > 0)
    return meta


@pytest.fixture(scope="module")
def qualities(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("stereo")
    return _quality(tmp, "diffuse", DIFFUSE), _quality(tmp, "metal", METAL)


def test_diffuse_parts_get_dense_accurate_stereo_depth(qualities):
    diffuse, _ = qualities
    assert diffuse["valid_fraction"] >= 0.95
    assert diffuse["median_abs_error_mm"] <= 1.5


def test_metal_parts_lose_depth_and_get_a_heavy_error_tail(qualities):
    diffuse, metal = qualities
    print(f"diffuse {diffuse}\nmetal {metal}")
    assert metal["valid_fraction"] < diffuse["valid_fraction"] - 0.1
    assert metal["p90_abs_error_mm"] > 2.5 * diffuse["p90_abs_error_mm"]
    # Usable depth is what the parts lose most: at 16 spp about 35% of the polished parts' pixels
    # are within 2 mm against 88% of the diffuse ones, and a third are misleading (> 5 mm off).
    assert metal["within_2mm_fraction"] < diffuse["within_2mm_fraction"] - 0.3
    assert metal["beyond_5mm_fraction"] > 0.15 > 0.05 > diffuse["beyond_5mm_fraction"]


def test_disparity_range_covers_the_depth_range():
    lo, num = disparity_range(1083.0, 101.0, (450.0, 1100.0))
    assert num % 16 == 0
    assert lo <= 1083 * 101 / 1100 and lo + num >= 1083 * 101 / 450


def test_sgbm_recovers_a_textured_plane_up_to_the_left_border():
    rng = np.random.default_rng(0)
    h, w, fx, B, z = 96, 200, 300.0, 100.0, 700.0
    d = fx * B / z  # about 43 px
    tex = (rng.uniform(size=(h, w + 64)) > 0.6).astype(np.uint8) * 255
    left = tex[:, :w]
    # A point at column x of the left image appears at x - d in the right one.
    right = np.stack([np.interp(np.arange(w) + d, np.arange(w + 64), tex[r].astype(float)) for r in range(h)])
    cfg = StereoConfig(baseline_mm=B, depth_range_mm=(400.0, 1200.0))
    depth = stereo_depth(left, right.astype(np.uint8), fx, cfg)
    valid = depth > 0
    assert valid[:, int(d) + 2 :].mean() > 0.95  # padding: no blank band beyond the occluded strip
    assert np.median(np.abs(depth[valid] - z)) < 5.0
    # Left columns whose match would fall outside the right image are invalid (a few px of slack for
    # SGBM's block around the boundary).
    assert not valid[:, : int(d) - 5].any()


def test_stereo_depth_is_deterministic(qualities, tmp_path_factory):
    tmp = tmp_path_factory.getbasetemp()
    first = sorted((tmp / "stereo0" / "diffuse" / "test" / "000000" / "depth").glob("*.png"))
    again = tmp_path_factory.mktemp("again")
    generate(load_config(None, SMALL + DIFFUSE), again, "test")
    second = sorted((again / "test" / "000000" / "depth").glob("*.png"))
    assert first and [p.read_bytes() for p in first] == [p.read_bytes() for p in second]


def test_left_ir_from_the_rgb_render_matches_a_render_of_its_own(qualities, tmp_path_factory):
    # Light transport is linear in the lights: the RGB render's projector light group plus its world
    # share scaled to the IR ambient is the IR image, up to sampling noise.
    import cv2

    shared = tmp_path_factory.getbasetemp() / "stereo0" / "diffuse" / "test" / "000000" / "ir_left" / "000000.png"
    own = tmp_path_factory.mktemp("own_left")
    generate(load_config(None, SMALL + DIFFUSE + ["generate.stereo.shared_left_render=false"]), own, "test")
    a = cv2.imread(str(shared), cv2.IMREAD_GRAYSCALE).astype(np.float64)
    b = cv2.imread(str(own / "test" / "000000" / "ir_left" / "000000.png"), cv2.IMREAD_GRAYSCALE).astype(np.float64)
    # Same light in linear units (the sRGB means differ by the noise: the curve is concave).
    lin = lambda x: ((x / 255 + 0.055) / 1.055) ** 2.4  # noqa: E731
    assert abs(lin(a).mean() - lin(b).mean()) < 0.03 * lin(b).mean()
    blur = lambda x: cv2.GaussianBlur(x, (0, 0), 3.0)  # noqa: E731 - beyond the dots and the noise
    assert np.abs(blur(a) - blur(b)).mean() < 4.0
    # The dots themselves line up: the images correlate far better than shifted copies do.
    def ncc(x, y):
        x, y = x - x.mean(), y - y.mean()
        return float((x * y).sum() / np.sqrt((x * x).sum() * (y * y).sum()))
    assert ncc(a, b) > 0.8 and ncc(a, b) > ncc(a, np.roll(b, 2, axis=1)) + 0.2
