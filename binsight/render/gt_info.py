"""scene_gt_info.json entries as bop_toolkit's `calc_gt_info.py` defines them: the whole silhouette
counted on a canvas three times the image (parts cut by the border count in full), valid pixels over
the whole silhouette, boxes [x, y, max - min, max - min], [-1, -1, -1, -1] when nothing is visible.
The visible mask is the renderer's (pixel-exact), where the toolkit estimates it from depth."""

from __future__ import annotations

import numpy as np

import rust_core
from binsight.io.boxes import EMPTY_BOX, bop_bbox, mask_bbox


def touches_border(mask: np.ndarray) -> bool:
    return bool(mask[0].any() or mask[-1].any() or mask[:, 0].any() or mask[:, -1].any())


def canvas_silhouettes(instances: list, K: np.ndarray, width: int, height: int) -> np.ndarray:
    """(n, 3H, 3W) amodal masks on the toolkit's canvas: the image in its middle."""
    Kc = np.asarray(K, np.float64).copy()
    Kc[0, 2] += width
    Kc[1, 2] += height
    return rust_core.rasterize(instances, Kc, 3 * width, 3 * height, amodal=True)["amodal"]


def gt_info_entry(amodal: np.ndarray, visible: np.ndarray, depth_mm: np.ndarray,
                  canvas: np.ndarray | None) -> dict:
    """One instance's entry: `amodal` and `visible` at image size, `canvas` its silhouette on the
    canvas, or None where the silhouette lies inside the image (then both count the same)."""
    h, w = amodal.shape
    if canvas is None:
        ys, xs = np.nonzero(amodal)
    else:
        ys, xs = np.nonzero(canvas)
        ys, xs = ys - h, xs - w
    n_all, n_vis = len(xs), int(visible.sum())
    return {
        "bbox_obj": bop_bbox(xs, ys) if n_vis else list(EMPTY_BOX),
        "bbox_visib": mask_bbox(visible),
        "px_count_all": n_all,
        "px_count_valid": int(np.count_nonzero(amodal & (depth_mm > 0))),
        "px_count_visib": n_vis,
        "visib_fract": float(n_vis / n_all) if n_all else 0.0,
    }
