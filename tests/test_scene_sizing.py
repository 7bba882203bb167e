"""Scenes follow the part's size where the config says auto: bin, part count and camera distance."""

from __future__ import annotations

import numpy as np
import pytest

from binsight.config.schema import load_config
from binsight.io.errors import BinsightError
from binsight.scene.plan import plan_scene
from binsight.scene.sizing import scene_size


def _g(*sets: str):
    return load_config(None, list(sets)).generate


def test_a_bracket_sized_part_gets_the_bin_the_bracket_was_benchmarked_in():
    s = scene_size(_g(), 95.5)
    np.testing.assert_allclose(s.bin_inner_mm, (300, 200, 100), rtol=0.01)
    assert s.count == (12, 20)
    np.testing.assert_allclose(s.distance_mm, (600, 800), rtol=0.01)


def test_a_small_part_is_a_pile_seen_from_as_close_as_the_sensor_allows():
    g = _g()
    near = g.stereo.depth_range_mm[0]
    nut, bracket = scene_size(g, 24.1), scene_size(g, 95.5)
    assert nut.distance_mm[0] - nut.bin_inner_mm[2] == pytest.approx(near, abs=0.5)  # the rim at the near limit
    assert nut.count == (g.sizing.max_parts, g.sizing.max_parts)  # a pile, capped for render time
    assert nut.distance_mm[1] < bracket.distance_mm[1]


def test_a_large_part_is_a_few_seen_from_far_with_the_floor_in_range():
    g = _g()
    wrench = scene_size(g, 172.2)
    assert wrench.distance_mm[1] + wrench.bin_inner_mm[2] == pytest.approx(g.stereo.depth_range_mm[1], abs=0.5)
    assert wrench.bin_inner_mm[0] > 2 * 172.2
    assert 1 <= wrench.count[0] < wrench.count[1] < 12


def test_values_the_config_gives_are_kept_and_the_rest_follows_them():
    g = _g("generate.bin.inner_mm=[400, 300, 150]", "generate.parts.count=[3, 5]")
    s = scene_size(g, 24.1)
    assert s.bin_inner_mm == (400, 300, 150) and s.count == (3, 5)
    assert s.distance_mm[0] - 150 >= g.stereo.depth_range_mm[0] - 0.5  # the given bin's rim stays in range
    s = scene_size(_g("generate.view_plan.distance_mm=[500, 520]"), 24.1)
    assert s.distance_mm == (500, 520)
    np.testing.assert_allclose(s.bin_inner_mm[0], 0.72 * 640 / 1083 * 510, rtol=1e-3)


def test_a_sensor_range_too_short_for_any_bin_is_refused_naming_the_field():
    with pytest.raises(BinsightError) as e:
        scene_size(_g("generate.stereo.depth_range_mm=[450, 500]"), 24.1)
    assert "generate.stereo.depth_range_mm" in str(e.value)


def test_a_scene_plan_draws_from_the_sizes_of_its_part():
    g = _g()
    s = scene_size(g, 24.1)
    plan = plan_scene(g, 0, 0, {1: 24.1}, None)
    assert len(plan.parts) == s.count[0]
    inner = plan.bin["inner_mm"]
    assert all(abs(a - b) <= g.bin.jitter_mm for a, b in zip(inner, s.bin_inner_mm, strict=True))
    slack = 0.3 * s.bin_inner_mm[2] + 2 * g.view_plan.lookat_jitter_mm  # the look-at point's offset
    for cam in plan.cameras:
        R, t = np.reshape(cam.R_w2c, (3, 3)), np.asarray(cam.t_w2c)
        from_floor_centre = np.linalg.norm(R.T @ t)
        assert s.distance_mm[0] - slack <= from_floor_centre <= s.distance_mm[1] + slack
