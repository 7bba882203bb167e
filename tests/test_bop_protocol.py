"""BOP's per-image protocol (binsight/evaluate/bop_protocol.py) on cases whose answer follows from the
definitions in bop_toolkit's pose_error.py (MSSD, MSPD), eval_calc_errors.py (top inst_count estimates
per image) and eval_calc_scores.py (targets >= 10% visible, recall averaged over thresholds)."""

from __future__ import annotations

import numpy as np
import pytest

import rust_core
from binsight.evaluate.bop_protocol import MSPD_TH, MSSD_TH, BopTally, Part, add_image

K = np.array([[1000.0, 0, 320], [0, 1000.0, 256], [0, 0, 1]])
PTS = np.array([[x, y, z] for x in (-10.0, 10) for y in (-10.0, 10) for z in (-5.0, 5)])
DIAMETER = float(np.linalg.norm([20, 20, 10]))
PART = Part(PTS, DIAMETER, None, "add")
EYE = np.eye(3)


def _project(R, t):
    q = (K @ (PTS @ R.T + t).T).T
    return q[:, :2] / q[:, 2:]


def _image(R_est, t_est, scores, t_gt, visib, part=PART) -> BopTally:
    tally = BopTally()
    R_gt = np.repeat(EYE[None], len(t_gt), axis=0)
    add_image(tally, part, np.asarray(R_est), np.asarray(t_est, float), np.asarray(scores, float), R_gt,
              np.asarray(t_gt, float), np.asarray(visib, float), K, 640)
    return tally


def test_exact_estimates_of_every_target_give_recall_one():
    t_gt = [[0, 0, 500], [100, 0, 500]]
    s = _image([EYE, EYE], t_gt, [0.9, 0.8], t_gt, [0.8, 0.5]).summary()
    assert (s["targets"], s["ar_mssd"], s["ar_mspd"], s["recall_add"]) == (2, 1.0, 1.0, 1.0)


def test_a_shift_of_012_d_passes_the_mssd_thresholds_above_it_only():
    shift = 0.12 * DIAMETER
    s = _image([EYE], [[shift, 0, 500]], [1.0], [[0, 0, 500]], [1.0]).summary()
    assert s["ar_mssd"] == pytest.approx(np.mean(MSSD_TH > 0.12))  # 0.15 ... 0.5: 8 of 10
    mspd = np.linalg.norm(_project(EYE, [shift, 0, 500]) - _project(EYE, [0, 0, 500]), axis=1).max()
    assert s["ar_mspd"] == pytest.approx(np.mean(mspd < MSPD_TH))
    assert s["recall_add"] == 0.0  # ADD = 0.12 d > 0.1 d


def test_instances_under_ten_percent_visible_are_neither_targets_nor_matched():
    t_gt = [[0, 0, 500], [100, 0, 500]]
    # the only estimate sits on the hidden instance: nothing found, one target
    s = _image([EYE], [[100, 0, 500]], [1.0], t_gt, [0.5, 0.05]).summary()
    assert (s["targets"], s["ar_mssd"], s["recall_add"]) == (1, 0.0, 0.0)
    # an image whose instances are all hidden is not an image of the protocol
    assert _image([EYE], [[0, 0, 500]], [1.0], t_gt, [0.05, 0.0]).summary()["images"] == 0


def test_only_the_top_inst_count_estimates_by_score_are_matched():
    # one target; the wrong estimate has the higher score, so the right one is never looked at
    s = _image([EYE, EYE], [[60, 0, 500], [0, 0, 500]], [0.9, 0.1], [[0, 0, 500]], [1.0]).summary()
    assert (s["ar_mssd"], s["recall_add"]) == (0.0, 0.0)
    s = _image([EYE, EYE], [[60, 0, 500], [0, 0, 500]], [0.1, 0.9], [[0, 0, 500]], [1.0]).summary()
    assert (s["ar_mssd"], s["recall_add"]) == (1.0, 1.0)


def test_a_symmetric_equivalent_is_forgiven_only_by_the_symmetry_set():
    turn = np.array([[-1.0, 0, 0], [0, -1, 0], [0, 0, 1]])  # 180 degrees about z maps the box onto itself
    sym = {"symmetries_discrete": [np.vstack([np.hstack([turn, np.zeros((3, 1))]), [0, 0, 0, 1]]).ravel().tolist()],
           "symmetries_continuous": []}
    plain = _image([turn], [[0, 0, 500]], [1.0], [[0, 0, 500]], [1.0]).summary()
    forgiven = _image([turn], [[0, 0, 500]], [1.0], [[0, 0, 500]], [1.0], Part(PTS, DIAMETER, sym, "add_sym")).summary()
    assert plain["ar_mssd"] == 0.0 and forgiven["ar_mssd"] == forgiven["ar_mspd"] == forgiven["recall_add"] == 1.0


def test_capped_error_matrix_agrees_with_the_uncapped_errors_below_the_cap():
    rng = np.random.default_rng(3)
    R = np.array([np.linalg.qr(rng.normal(size=(3, 3)))[0] for _ in range(4)])
    R *= np.sign(np.linalg.det(R))[:, None, None]
    t = rng.normal(size=(4, 3)) * 5 + [0, 0, 500]
    m = rust_core.error_matrix(R, t, R[:2], t[:2], PTS, None, "mssd", 1e9)
    for e in range(4):
        for g in range(2):
            assert m[e, g] == pytest.approx(rust_core.pose_errors(R[e], t[e], R[g], t[g], PTS)["mssd"])
    capped = rust_core.error_matrix(R, t, R[:2], t[:2], PTS, None, "mssd", float(np.median(m)))
    assert np.all(np.isinf(capped[m >= np.median(m)])) and np.allclose(capped[m < np.median(m)], m[m < np.median(m)])


def test_mspd_without_intrinsics_is_refused():
    with pytest.raises(ValueError, match="K"):
        rust_core.error_matrix(EYE[None], np.zeros((1, 3)), EYE[None], np.zeros((1, 3)), PTS, None, "mspd")
