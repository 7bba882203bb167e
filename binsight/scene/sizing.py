"""A scene sized to the part (generate.sizing): bin, part count and camera distance where the config
says auto, so a pile of small nuts is seen from close by and a few large flanges from far.

The camera's middle distance makes the part's diameter `part_width` of the image's width, kept within the sensor's
working range (the nearest view sees the bin's rim beyond the near limit, the farthest stays within the
far one with the bin's floor); the bin then fills `bin_fill` of the view's width there, and the parts cover its floor at
`parts_per_area` per diameter squared, at most `max_parts`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from binsight.config.schema import GenerateConfig
from binsight.io.errors import BinsightError

BIN_ASPECT = (1.0, 2 / 3, 1 / 3)  # length : width : depth, as the common 600 × 400 × 200 mm crate
DISTANCE_SPREAD = 1 / 7  # the views' distances span the middle one ± this fraction (600–800 mm at 700)
COUNT_SPREAD = 0.25  # the part count spans the planned one ± this fraction
NO_SENSOR_NEAR_MM = 100.0  # the plan's own lower bound when no stereo range applies


@dataclass(frozen=True)
class SceneSize:
    """The sizes a scene plan draws from."""

    bin_inner_mm: tuple[float, float, float]
    count: tuple[int, int]
    distance_mm: tuple[float, float]


def scene_size(g: GenerateConfig, diameter_mm: float) -> SceneSize:
    """Bin, count and distance for a part of this diameter; values the config gives are kept."""
    s, c = g.sizing, g.camera
    near, far = g.stereo.depth_range_mm if g.stereo.enabled else (NO_SENSOR_NEAR_MM, math.inf)
    view_per_mm = c.width / c.fx  # view width per mm of distance
    lo, hi = 1 - DISTANCE_SPREAD, 1 + DISTANCE_SPREAD
    if g.view_plan.distance_mm != "auto":
        z = sum(g.view_plan.distance_mm) / 2
    else:
        if g.bin.inner_mm == "auto":  # the bin's depth grows with the distance it is sized at
            depth_per_mm = s.bin_fill * view_per_mm * BIN_ASPECT[2]
            z_near, z_far = near / (lo - depth_per_mm), far / (hi + depth_per_mm)
        else:
            depth = g.bin.inner_mm[2]
            z_near, z_far = (near + depth) / lo, (far - depth) / hi
        if z_near > z_far:
            raise BinsightError(
                f"no camera distance keeps a bin for a {diameter_mm:.1f} mm part within the sensor's range "
                f"{near:.0f}-{far:.0f} mm; set generate.view_plan.distance_mm and generate.bin.inner_mm",
                field="generate.stereo.depth_range_mm",
            )
        z = min(max(diameter_mm / (s.part_width * view_per_mm), z_near), z_far)
    if g.bin.inner_mm == "auto":
        length = s.bin_fill * view_per_mm * z
        inner = (length * BIN_ASPECT[0], length * BIN_ASPECT[1], length * BIN_ASPECT[2])
    else:
        inner = g.bin.inner_mm
    if g.parts.count == "auto":
        n = s.parts_per_area * inner[0] * inner[1] / diameter_mm**2
        count = tuple(min(max(1, round(n * f)), s.max_parts) for f in (1 - COUNT_SPREAD, 1 + COUNT_SPREAD))
    else:
        count = g.parts.count
    distance = (z * lo, z * hi) if g.view_plan.distance_mm == "auto" else g.view_plan.distance_mm
    return SceneSize(tuple(round(v, 1) for v in inner), count, tuple(round(v, 1) for v in distance))


def sized(g: GenerateConfig, diameter_mm: float) -> GenerateConfig:
    """`g` with its auto bin, count and distance resolved for a part of this diameter."""
    if "auto" not in (g.bin.inner_mm, g.parts.count, g.view_plan.distance_mm):
        return g
    size = scene_size(g, diameter_mm)
    out = g.model_copy(deep=True)
    out.bin.inner_mm = size.bin_inner_mm
    out.parts.count = size.count
    out.view_plan.distance_mm = size.distance_mm
    return out
