"""BOP's 2D boxes, [x, y, w, h] with w = max - min as bop_toolkit's `misc.calc_2d_bbox` (no clipping),
and the pixel spans the crops use."""

from __future__ import annotations

import numpy as np

EMPTY_BOX = [-1, -1, -1, -1]


def bop_bbox(xs: np.ndarray, ys: np.ndarray) -> list[int]:
    """[x, y, max - min, max - min] of pixel coordinates; EMPTY_BOX for none."""
    if len(xs) == 0:
        return list(EMPTY_BOX)
    return [int(xs.min()), int(ys.min()), int(xs.max() - xs.min()), int(ys.max() - ys.min())]


def mask_bbox(mask: np.ndarray) -> list[int]:
    ys, xs = np.nonzero(mask)
    return bop_bbox(xs, ys)


def pixel_span(box: list[int]) -> list[int]:
    """A BOP box as the pixels it spans, [x, y, w + 1, h + 1] (binsight/train/crops.py's convention);
    an empty box spans nothing."""
    x, y, w, h = box
    return [x, y, w + 1, h + 1] if w >= 0 and h >= 0 else [x, y, 0, 0]
