"""scene_gt_info entries by bop_toolkit's definitions (scripts/calc_gt_info.py, misc.calc_2d_bbox)."""

import numpy as np
import trimesh

import rust_core
from binsight.io.boxes import mask_bbox, pixel_span
from binsight.render.gt_info import canvas_silhouettes, gt_info_entry, touches_border


def _box_instance(centre_xy, K, z=500.0, half=20.0):
    """A 40 mm square plate facing the camera at depth z, centred on image point centre_xy."""
    box = trimesh.creation.box(extents=(2 * half, 2 * half, 1.0))
    x = (centre_xy[0] - K[0, 2]) * z / K[0, 0]
    y = (centre_xy[1] - K[1, 2]) * z / K[1, 1]
    return (np.asarray(box.vertices) + np.array([x, y, z]), np.asarray(box.faces))


K = np.array([[500.0, 0, 79.5], [0, 500.0, 63.5], [0, 0, 1]])
W, H = 160, 128


def test_boxes_are_max_minus_min_and_empty_is_all_minus_one():
    m = np.zeros((H, W), bool)
    assert mask_bbox(m) == [-1, -1, -1, -1]
    m[10:20, 30:35] = True
    assert mask_bbox(m) == [30, 10, 4, 9]
    assert pixel_span(mask_bbox(m)) == [30, 10, 5, 10]  # the crops' span: all the pixels


def test_a_part_cut_by_the_border_counts_its_whole_silhouette():
    inst = _box_instance((5.0, 60.0), K)  # about half of it left of the image

    amodal = rust_core.rasterize([inst], K, W, H, amodal=True)["amodal"][0]
    assert touches_border(amodal)
    canvas = canvas_silhouettes([inst], K, W, H)[0]
    assert canvas.shape == (3 * H, 3 * W) and canvas.sum() > 1.4 * amodal.sum()
    visible = amodal.copy()
    visible[:, 10:] &= False  # occluded but for a strip
    depth = np.where(amodal, 500.0, 0.0)
    depth[:, :3] = 0.0  # no depth along the border
    e = gt_info_entry(amodal, visible, depth, canvas)
    assert e["px_count_all"] == int(canvas.sum())
    assert e["px_count_visib"] == int(visible.sum())
    assert np.isclose(e["visib_fract"], visible.sum() / canvas.sum())
    # Valid depth counts over the whole silhouette in the image, not only the visible part.
    assert e["px_count_valid"] == int(np.count_nonzero(amodal & (depth > 0)))
    assert e["px_count_valid"] > e["px_count_visib"]
    x, _, w, h = e["bbox_obj"]
    assert x < 0 and x + w >= 0 and w == h  # the square, beyond the image's left edge
    assert e["bbox_visib"] == mask_bbox(visible)


def test_nothing_visible_gives_empty_boxes_and_zero_fraction():
    inst = _box_instance((80.0, 60.0), K)

    amodal = rust_core.rasterize([inst], K, W, H, amodal=True)["amodal"][0]
    e = gt_info_entry(amodal, np.zeros_like(amodal), np.zeros((H, W)), None)
    assert e["bbox_obj"] == [-1, -1, -1, -1] and e["bbox_visib"] == [-1, -1, -1, -1]
    assert e["visib_fract"] == 0.0 and e["px_count_all"] == int(amodal.sum()) > 0
