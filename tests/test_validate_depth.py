"""Validation's depth: the depth refinement on every method and `validate.depth: ideal`, which reads
the renderer's exact depth so the method's error can be told from the sensor's."""

from __future__ import annotations

import shutil

import pytest
from synthetic_bop import make_dataset

from binsight.config.schema import load_config
from binsight.io.errors import BinsightError
from binsight.validate.run import validate


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    return make_dataset(tmp_path_factory.mktemp("vdepth") / "data", n_scenes=1, n_views=4, size=(320, 256),
                        split="test", n_instances=3, seed=4)


def oracle_summary(data, out, *sets):
    cfg = load_config(None, ["validate.min_visib_fract=0.3", *sets])
    return validate(cfg, data, None, out, oracle_only=True, log=lambda *a: None)["methods"]["oracle"]


def test_ideal_depth_makes_the_oracle_exact_and_the_refinement_helps_on_noisy_depth(data, tmp_path):
    depth_only = "validate.depth_refine.edge_weight=0"
    ideal = oracle_summary(data, tmp_path / "ideal", "validate.depth=ideal", depth_only)
    assert ideal["n_gt"] > 0 and ideal["correct_detection_rate"] == 1.0
    te_ideal, re_ideal = ideal["mean_error"]["green"]
    assert te_ideal < 0.05 and re_ideal < 0.1
    # The sensor-like depth (0.3 mm noise, holes): refined, the oracle stays correct and no worse.
    sensor = oracle_summary(data, tmp_path / "sensor", depth_only)
    unrefined = oracle_summary(data, tmp_path / "unrefined", "validate.depth_refine.enabled=false")
    assert sensor["correct_detection_rate"] == 1.0
    assert sensor["mean_error"]["green"][0] <= unrefined["mean_error"]["green"][0] + 0.02


def test_the_silhouette_term_keeps_the_oracle_within_its_own_error(data, tmp_path):
    # These scenes' images are shaded at pixel centres (no antialiasing) at 320x256, so their edges
    # are placed to about half a pixel: on exact depth the term ends ~0.13 mm / 0.5 deg off the
    # oracle's exact pose (Blender's antialiased 640x512 renders: 0.09 mm / 0.12 deg, README).
    for depth in ("ideal", "sensor"):
        s = oracle_summary(data, tmp_path / depth, f"validate.depth={depth}")
        assert s["correct_detection_rate"] == 1.0
        te, re = s["mean_error"]["green"]
        assert te < 0.25 and re < 0.8, (depth, te, re)


def test_ideal_depth_without_depth_gt_is_refused_before_anything_is_written(data, tmp_path):
    copy = tmp_path / "copy"
    shutil.copytree(data, copy)
    shutil.rmtree(copy / "test" / "000000" / "depth_gt")
    out = tmp_path / "report"
    with pytest.raises(BinsightError, match="depth_gt") as e:
        oracle_summary(copy, out, "validate.depth=ideal")
    assert "000000" in str(e.value)
    assert not out.exists()


def test_a_small_parts_refinement_bands_shrink_with_its_diameter_and_its_search_gate_with_its_area():
    from binsight.config.validate import DepthRefineConfig
    from binsight.pose.fusion import depth_refine_params

    cfg = DepthRefineConfig()
    bracket, nut = depth_refine_params(cfg, 95.5), depth_refine_params(cfg, 23.75)
    assert (bracket.tau_start, bracket.tau_end, bracket.search_below_pixels) == (5.0, 2.0, 5000)
    assert nut.tau_start == pytest.approx(1.25) and nut.tau_end == pytest.approx(0.5)
    assert nut.search_below_pixels == 312  # 5000 x (23.75 / 95)^2
    off = depth_refine_params(DepthRefineConfig(band_diameter_mm=None), 23.75)
    assert (off.tau_start, off.search_below_pixels) == (5.0, 5000)
