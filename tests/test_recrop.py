"""Ours' second pass (binsight/pose/recrop.py): visibility of a posed part, re-fusion of a group with the
views it missed, duplicate suppression."""

from dataclasses import replace

import numpy as np
import pytest
from synthetic_fusion import K_CAM, add_error, bracket, cameras, detections, fps_keypoints, gt_pose, rot

import rust_core
from binsight.pose.fusion import Estimate, multi_view
from binsight.pose.recrop import Surface, refine, suppress_duplicates, visible_box


@pytest.fixture(scope="module")
def model():
    p, n = bracket()
    return p, n, np.vstack([fps_keypoints(p, 10), p.mean(axis=0)])


def _projected_front(surface, R, t):
    X = surface.points @ R.T + t
    front = ((surface.normals @ R.T) * X).sum(axis=1) < 0
    uv = X[front] @ K_CAM.T
    return uv[:, :2] / uv[:, 2:3], X[front, 2]


def test_visible_box_sees_a_free_part_and_loses_a_covered_one(model):
    p, n, _ = model
    surface = Surface(p, n)
    R, t = gt_pose(0.5, [0, 0, 600])  # camera frame: the part 600 mm in front of the camera
    uv, z = _projected_front(surface, R, t)
    behind = np.full((480, 640), z.max() + 200.0)  # a bin floor well behind the part
    frac, box = visible_box(surface, R, t, K_CAM, behind, occlusion_tol_mm=10.0)
    assert frac == pytest.approx(1.0)
    lo, hi = np.percentile(uv, [1, 99], axis=0)
    np.testing.assert_allclose(box, [lo[0] - 0.5, lo[1] - 0.5, *(hi - lo + 1.0)], atol=1e-9)
    # Invalid depth (holes on shiny metal) hides nothing.
    assert visible_box(surface, R, t, K_CAM, np.zeros((480, 640)), 10.0)[0] == pytest.approx(1.0)
    # A board 50 mm in front of the part hides all of it.
    frac, box = visible_box(surface, R, t, K_CAM, np.full((480, 640), z.min() - 50.0), 10.0)
    assert frac == 0.0 and box is None
    # Covering the left half of the image hides about the part's left half.
    half = behind.copy()
    half[:, :320] = z.min() - 50.0
    frac, box = visible_box(surface, R, t, K_CAM, half, 10.0)
    assert frac == pytest.approx(float((np.round(uv[:, 0]) >= 320).mean()), abs=1e-9)
    assert box[0] >= 319.0


def test_refine_fuses_a_group_with_the_views_it_missed(model):
    p, n, kps = model
    Rg, tg = gt_pose(1.2, [10, -5, 20])
    cams = cameras(8, tg)
    dets = detections(cams, p, n, kps, [(Rg, tg)], seed=3, outliers=0.5, sigma_px=6.0)
    index = rust_core.ModelIndex(p, n)
    params = rust_core.PoseParams(iterations=300, seed=0)  # RANSAC's own 300: a small scene
    first_dets = [d for d in dets if d["view"] < 2]  # the detector found the part in two views only
    (e,) = multi_view(cams, first_dets, kps, index, None, params)
    assert e.views == [0, 1]
    # As from poor boxes in those two views: a coarse pose (8 mm, 6 degrees off), the same group.
    coarse = replace(e, R=rot([0, 1, 1], np.radians(6)) @ e.R, t=e.t + np.array([8.0, 0, 0]))
    assert add_error(coarse.R, coarse.t, Rg, tg, p) > 5.0
    recrops = {0: [d for d in dets if d["view"] >= 2]}
    (out,) = refine(cams, first_dets, [coarse], recrops, kps, index, None, params)
    # All eight views support it; its detections stay indices into the first pass's list (the re-crops have none).
    assert out.views == list(range(8)) and out.detections == e.detections
    assert add_error(out.R, out.t, Rg, tg, p) < 0.5
    # Without re-crops an estimate stays exactly as it was.
    assert refine(cams, first_dets, [coarse], {}, kps, index, None, params)[0] is coarse


def _est(t, conf):
    return Estimate(np.eye(3), np.asarray(t, float), conf, 0.0, 0.0, 1.0, [0])


def test_suppress_duplicates_keeps_the_most_confident_of_each_place():
    a, b, c = _est([0, 0, 0], 0.2), _est([3, 0, 0], 0.9), _est([30, 0, 0], 0.1)
    assert suppress_duplicates([a, b, c], radius=9.5) == [b, c]
    assert suppress_duplicates([a, b, c], radius=0.0) == [b, a, c]


def test_merging_after_the_refinement_keeps_the_best_supported_pose_with_the_groups_confidence():
    from binsight.pose.fusion import merge_duplicates

    # Two estimates the refinement brought onto one part: the more confident is the worse supported.
    loud = replace(_est([0, 0, 0], 0.9), support=5000.0, views=[0, 1], detections=[4])
    good = replace(_est([3.6, 0, 0], 0.4), support=12000.0, views=[2], detections=[7])
    unscored = replace(_est([4.0, 1.0, 0], 0.95), support=None)  # its refinement failed
    far = replace(_est([40, 0, 0], 0.1), support=100.0)
    (merged, other) = merge_duplicates([loud, good, unscored, far], radius=9.5)
    assert np.allclose(merged.t, good.t) and merged.support == 12000.0
    assert merged.confidence == 0.95 and merged.views == [0, 1, 2] and merged.detections == [4, 7]
    assert other is far
    # Apart by more than the radius, or radius 0: all stay as they were.
    assert merge_duplicates([loud, good], radius=3.0) == [loud, good]
    assert merge_duplicates([loud, good, far], radius=0.0) == [loud, good, far]
    # Without support (the search off) the more confident pose stays.
    a, b = _est([0, 0, 0], 0.2), _est([3, 0, 0], 0.7)
    (m,) = merge_duplicates([a, b], radius=9.5)
    assert np.allclose(m.t, b.t) and m.confidence == 0.7
