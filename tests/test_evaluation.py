"""The scoring's summary: correct-detection rate, and the mean and median errors of the correct ones."""

from __future__ import annotations

import numpy as np
import pytest

from binsight.evaluate.scoring import OBJECT_COLUMNS, Judge, Tally, Truth, objects_csv, score_scene
from binsight.pose.fusion import Estimate


def _judge(points: np.ndarray) -> Judge:
    return Judge(points, 130.0, np.eye(4)[None], "add", 0.1, 0.3)


def test_summary_reports_mean_and_median_error_of_correct_detections():
    rng = np.random.default_rng(0)
    points = rng.uniform(-40, 40, size=(500, 3))  # diameter ~ 130 mm: 0.1 d ~ 13 mm
    t_gt = np.array([[0.0, 0, 0], [200, 0, 0], [0, 200, 0], [0, 0, 200]])
    R_gt = np.repeat(np.eye(3)[None], 4, axis=0)
    offsets = [0.5, 1.0, 1.5, 6.0]  # mm along x; the last still "correct" at 0.1 d, the far tail
    shifts = [np.array([dx, 0.0, 0.0]) for dx in offsets]
    est = [Estimate(np.eye(3), t + d, 0.9, 0.1, 0.5, 0.9, [0]) for t, d in zip(t_gt, shifts, strict=True)]
    tally = Tally()
    outcomes = score_scene(tally, est, Truth(R_gt, t_gt, np.ones(4, bool)), _judge(points))
    s = tally.summary()
    assert outcomes == ["green"] * 4 and s["correct_detection_rate"] == 1.0
    assert np.allclose(s["mean_error"]["green"], [np.mean(offsets), 0.0], atol=1e-9)
    assert np.allclose(s["median_error"]["green"], [1.25, 0.0], atol=1e-9)
    assert s["median_error"]["yellow"] is None and s["median_error"]["red"] is None


def test_each_evaluated_object_gets_a_row_with_its_place_outcome_and_error():
    rng = np.random.default_rng(1)
    points = rng.uniform(-40, 40, size=(500, 3))
    t_gt = np.array([[0.0, 0, 0], [200, 0, 0], [0, 200, 0]])
    R_gt = np.repeat(np.eye(3)[None], 3, axis=0)
    # the first found 2 mm off, the second 30 mm off (coarse), the third not evaluated
    est = [Estimate(np.eye(3), t_gt[0] + [2.0, 0, 0], 0.9, 0.1, 0.5, 0.9, [0]),
           Estimate(np.eye(3), t_gt[1] + [30.0, 0, 0], 0.4, 0.3, 0.5, 0.9, [0])]
    tally = Tally()
    evaluated = np.array([True, True, False])
    score_scene(tally, est, Truth(R_gt, t_gt, evaluated, {"scene_id": 7}, np.array([4, 5, 9])), _judge(points))
    score_scene(tally, [], Truth(R_gt[:1], t_gt[:1], np.ones(1, bool), {"scene_id": 8}), _judge(points))
    rows = [dict(zip(OBJECT_COLUMNS, line.split(","), strict=True))
            for line in objects_csv({"ours": tally}).splitlines()[1:]]
    assert [(r["scene_id"], r["gt_index"], r["outcome"]) for r in rows] == [
        ("7", "4", "green"), ("7", "5", "yellow"), ("8", "0", "red")]
    assert abs(float(rows[0]["te_mm"]) - 2.0) < 1e-6 and abs(float(rows[1]["te_mm"]) - 30.0) < 1e-6
    assert rows[0]["confidence"] == "0.9" and rows[2]["te_mm"] == "" and rows[2]["im_id"] == ""
    # the rows agree with the summary's tally
    assert len(rows) == tally.n_gt and tally.outcome == {"green": 1, "yellow": 1, "red": 1}


def test_figures_split_by_how_each_evaluated_part_lies():
    rng = np.random.default_rng(2)
    points = rng.uniform(-40, 40, size=(500, 3))
    t_gt = np.array([[0.0, 0, 0], [200, 0, 0], [0, 200, 0]])
    R_gt = np.repeat(np.eye(3)[None], 3, axis=0)
    # the two flat parts found 1 and 3 mm off, the one on edge missed
    est = [Estimate(np.eye(3), t_gt[0] + [1.0, 0, 0], 0.9, 0.1, 0.5, 0.9, [0]),
           Estimate(np.eye(3), t_gt[1] + [3.0, 0, 0], 0.8, 0.1, 0.5, 0.9, [0])]
    tally = Tally()
    score_scene(tally, est, Truth(R_gt, t_gt, np.ones(3, bool), {"scene_id": 1}, None, ["flat", "flat", "on edge"]),
                _judge(points))
    rows = [dict(zip(OBJECT_COLUMNS, line.split(","), strict=True))
            for line in objects_csv({"ours": tally}).splitlines()[1:]]
    assert [(r["rest"], r["outcome"]) for r in rows] == [("flat", "green"), ("flat", "green"), ("on edge", "red")]
    split = tally.summary()["by_rest"]
    assert list(split) == ["on edge", "flat"]
    assert split["flat"]["n_gt"] == 2 and split["flat"]["correct_detection_rate"] == 1.0
    assert np.allclose(split["flat"]["mean_error"], [2.0, 0.0], atol=1e-9)
    assert split["on edge"] == {"n_gt": 1, "correct_detection_rate": 0.0, "mean_error": None, "median_error": None}


def test_a_gear_upside_down_is_wrong_and_turned_by_whole_teeth_right():
    import rust_core
    from binsight.cad.figures import diameter, surface_samples
    from binsight.cad.parts import build_part
    from binsight.cad.symmetry import about_point, rotation
    from binsight.estimate.part import auto_error_type

    gear = build_part("gear")
    gear.apply_translation(-(gear.bounds[0] + gear.bounds[1]) / 2)
    pts, d = surface_samples(gear, 5000, 0), diameter(gear.vertices)
    tooth = 2 * np.pi / 12
    group = [about_point(rotation([0, 0, 1], k * tooth), np.zeros(3)) for k in range(1, 12)]
    info = {"symmetries_discrete": group, "symmetries_continuous": []}
    assert auto_error_type(info) == "add_sym"
    assert auto_error_type({"symmetries_discrete": group, "symmetries_continuous": [{}]}) == "adi"
    assert auto_error_type({"symmetries_discrete": [], "symmetries_continuous": []}) == "add"
    syms = rust_core.symmetry_transforms({"symmetries_discrete": [g.reshape(-1).tolist() for g in group]})
    t_gt = np.array([[0.0, 0.0, 600.0]])

    def matched(R, kind):
        ev = rust_core.evaluate_scene(R[None], t_gt, [1.0], np.eye(3)[None], t_gt, pts, d, syms, kind, 0.1)
        return bool(ev["matches"][0] == 0)

    # Upside down, the hub is on the other face: a different pose that ADD-S finds near itself.
    upside_down, five = rotation([1, 0, 0], np.pi), rotation([0, 0, 1], 5 * tooth)
    assert not matched(upside_down, "add_sym") and matched(five, "add_sym")
    assert matched(upside_down, "adi")


def test_the_calibrated_score_is_the_monotone_fit_of_outcomes_and_keeps_the_ranking():
    from binsight.estimate.calibration import calibrated
    from binsight.evaluate.scoring import calibration

    cal = calibration([0.1, 0.2, 0.3, 0.4, 0.5, 0.6], [False, False, True, False, True, True])
    assert cal["confidence"] == pytest.approx([0.15, 0.35, 0.55]) and cal["probability"] == [0.0, 0.5, 1.0]
    assert calibrated(0.35, cal) == pytest.approx(0.5, abs=1e-5)
    ranked = [calibrated(c, cal) for c in (0.01, 0.1, 0.15, 0.3, 0.35, 0.5, 0.58, 0.6, 0.99)]
    assert ranked == sorted(ranked) and len(set(ranked)) == len(ranked) and ranked[0] >= 0 and ranked[-1] <= 1
    assert calibrated(0.42, None) == 0.42  # no calibration: the confidence itself


def test_estimates_called_p_likely_are_correct_about_p_of_the_time():
    from binsight.estimate.calibration import calibrated
    from binsight.evaluate.scoring import calibration

    rng = np.random.default_rng(5)
    conf = rng.uniform(0, 1, 4000)
    correct = rng.uniform(0, 1, 4000) < conf**3  # a confidence that ranks well but is not a probability
    cal = calibration(conf[:2000].tolist(), correct[:2000].tolist())
    p = np.array([calibrated(c, cal) for c in conf[2000:]])
    for lo in (0.0, 0.25, 0.5, 0.75):  # on held-out estimates
        sel = (p >= lo) & (p < lo + 0.25)
        assert abs(correct[2000:][sel].mean() - p[sel].mean()) < 0.06
