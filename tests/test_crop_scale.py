"""Crops scale with the object: a 15 mm nut and a 110 mm flange both fill the keypoint network's input."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from binsight.config.train import DataConfig
from binsight.train.crops import CropMap, box_centre_side, warp

FX, Z_MM = 1083.0, 700.0


@pytest.mark.parametrize("diameter_mm", [15.0, 110.0])  # an M8 nut (23 px) and a flange (170 px) at 0.7 m
def test_a_small_and_a_large_part_span_the_same_share_of_their_crop(diameter_mm):
    dc = DataConfig()
    px = FX * diameter_mm / Z_MM
    img = np.zeros((512, 640), np.uint8)
    cv2.circle(img, (300, 200), round(px / 2), 255, -1)
    x, y, w, h = cv2.boundingRect((img > 0).astype(np.uint8))
    cmap = CropMap.around(*box_centre_side([x, y, w, h], dc.crop_pad), dc.crop_size)
    crop = warp(img, cmap, dc.crop_size, nearest=True) > 0
    cols = np.flatnonzero(crop.any(0))
    span = cols[-1] - cols[0] + 1
    assert span == pytest.approx(dc.crop_size / (1 + dc.crop_pad), abs=3)  # 111 of 128 px for both
    fill = (img > 0).sum() / (w * h)
    assert crop.sum() / span**2 == pytest.approx(fill, rel=0.05)  # the whole part, not a corner of it
