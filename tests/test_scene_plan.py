"""The scene plan's light budget: every scene is lit within the configured irradiance at the bin."""

from __future__ import annotations

import numpy as np

from binsight.config.schema import load_config
from binsight.scene.plan import plan_scene


def _irradiance_at_bin_centre(light: dict) -> float:
    d_m = np.linalg.norm(light["location_mm"]) / 1000.0
    solid = np.pi if light["type"] == "AREA" else 4 * np.pi  # Blender's power-to-intensity conventions
    return light["power_w"] / (solid * d_m**2)


def test_lights_sum_to_an_irradiance_inside_the_configured_range():
    cfg = load_config(None, ["generate.lights.irradiance_w_m2=[2.0,3.0]"]).generate
    totals = []
    for scene in range(40):
        plan = plan_scene(cfg, scene, 0, {1: 95.0}, None)
        assert cfg.lights.count[0] <= len(plan.lights) <= cfg.lights.count[1]
        totals.append(sum(_irradiance_at_bin_centre(light) for light in plan.lights))
    assert min(totals) >= 2.0 - 1e-9 and max(totals) <= 3.0 + 1e-9
    assert max(totals) - min(totals) > 0.5  # randomised, not constant
