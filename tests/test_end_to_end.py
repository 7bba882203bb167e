"""The whole pipeline on a tiny config: generate, train, export, validate with baselines. The tiny
network is weak, but the oracle run proves the geometry end to end on rendered stereo data."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from binsight.io import bop as bop_io

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def fitted(tmp_path_factory):
    """`binsight fit` of the bracket at the CI config: its folder and the completed process."""
    out = tmp_path_factory.mktemp("e2e") / "fit"
    r = subprocess.run(
        [sys.executable, "-m", "binsight.cli.main", "fit", "bracket", "--config", str(REPO / "configs" / "ci_e2e.yaml"),
         "--out", str(out)],
        capture_output=True, text=True, timeout=1800,
    )
    return out, r


def test_fit_runs_the_recipe_prints_its_budget_writes_bop_results_and_the_oracle_is_right(fitted):
    out, r = fitted
    assert r.returncode == 0, r.stderr[-3000:]
    assert "oracle" in r.stdout and "report:" in r.stdout
    budget = r.stdout[r.stdout.index("time budget on this machine"):r.stdout.index("  total")]
    for step in ("generate test", "generate 3 training scenes", "generate 4 training scenes", "train", "fine-tune 1",
                 "validate"):
        assert f"  {step}" in budget
    for run in ("run", "run_ft1"):
        for f in ("keypoints.onnx", "detector.onnx", "model_card.json"):
            assert (out / run / f).is_file()
    # the fine-tune started from the first run, on the grown training set, and is the one validated
    assert len([p for p in (out / "data" / "train_pbr").iterdir() if p.name.isdigit()]) == 4
    assert f"initialised from {out / 'run'}" in r.stdout
    ft = json.loads((out / "run_ft1" / "config.json").read_text())
    assert ft["train"]["keypoints"]["epochs"] == 1 and ft["train"]["detector"]["epochs"] == 1
    assert f"validating {out / 'run_ft1'}" in r.stdout
    assert (out / "data" / "test_targets_bop19.json").is_file() and (out / "data" / "test_targets_bop24.json").is_file()
    summary = json.loads((out / "report" / "summary.json").read_text())
    assert summary["results_file"] == "binsight_data-test.csv"  # bop_toolkit's METHOD_DATASET-SPLIT.csv
    csv = out / "report" / summary["results_file"]
    for a in bop_io.read_results_csv(csv):  # the tiny network may find nothing: the file must still parse
        assert np.abs(a["R"].T @ a["R"] - np.eye(3)).max() < 1e-6
    report = out / "report" / "index.html"
    html = report.read_text()
    for png in ("precision_recall.png", "uncertainty_histogram.png", "time_per_stage.png", "views_curve.png"):
        assert png in html and (out / "report" / png).stat().st_size > 1000
    assert set(summary["methods"]) == {"single_view", "pose_fusion", "ppf", "ours", "oracle"}
    assert summary["evaluated_objects"] > 0
    assert summary["methods"]["oracle"]["correct_detection_rate"] >= 0.95
    # objects.csv: one row per evaluated object and method, its outcomes those the summary counts
    lines = (out / "report" / "objects.csv").read_text().splitlines()
    assert lines[0].split(",")[:6] == ["method", "scene_id", "im_id", "gt_index", "rest", "outcome"]
    for m, s in summary["methods"].items():
        cells = [line.split(",") for line in lines[1:] if line.split(",")[0] == m]
        outcomes = [c[5] for c in cells]
        assert len(outcomes) == s["n_gt"]
        assert outcomes.count("green") == round(s["correct_detection_rate"] * s["n_gt"])
        # the per-rest split covers every row, and its counts are the rows'
        assert sum(r["n_gt"] for r in s["by_rest"].values()) == s["n_gt"]
        assert {r: n["n_gt"] for r, n in s["by_rest"].items()} == {r: [c[4] for c in cells].count(r)
                                                                   for r in s["by_rest"]}
    assert "By how the part lies" in html


def test_the_bop_protocol_figures_are_those_of_the_results_file_and_the_oracles_are_high(fitted):
    from binsight.estimate.part import load_object
    from binsight.evaluate.bop_protocol import Part, score_results

    out, r = fitted
    assert r.returncode == 0, r.stderr[-3000:]
    summary = json.loads((out / "report" / "summary.json").read_text())
    bop = summary["bop"]
    assert set(bop) == set(summary["methods"])
    assert len({(b["targets"], b["images"]) for b in bop.values()}) == 1  # the same targets for every method
    obj = load_object(out / "data", 1, np.zeros((0, 3)), "auto")
    rows = bop_io.read_results_csv(out / "report" / summary["results_file"])
    again = score_results(out / "data", "test", rows, {1: Part(obj.points, obj.diameter, obj.symmetries,
                                                               obj.error_type)})[1]
    for k in ("targets", "ar_mssd", "ar_mspd", "recall_add"):
        assert again[k] == pytest.approx(bop["ours"][k])
    # every part >= 10% visible in an image is a target there, also those hidden in most views
    assert bop["oracle"]["recall_add"] >= 0.6 and bop["oracle"]["ar_mssd"] >= bop["ours"]["ar_mssd"]
    assert "BOP protocol" in (out / "report" / "index.html").read_text()


def _estimate(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "binsight.cli.main", "estimate",
                           "--config", str(REPO / "configs" / "ci_e2e.yaml"), *args],
                          capture_output=True, text=True, timeout=600)


def test_estimate_on_a_scene_without_ground_truth_gives_validates_poses_for_ours(fitted, tmp_path):
    out, r = fitted
    assert r.returncode == 0, r.stderr[-3000:]
    run = out / "run_ft1"
    card = json.loads((run / "model_card.json").read_text())
    assert card["thresholds"]["accept_precision"] == 0.99 and "review" in card["thresholds"]
    scene = tmp_path / "captured" / "test" / "000000"
    shutil.copytree(out / "data" / "test" / "000000", scene,
                    ignore=shutil.ignore_patterns("scene_gt*.json", "mask*", "depth_gt"))
    shutil.copytree(out / "data" / "models", tmp_path / "captured" / "models")
    e = _estimate("--run", str(run), "--scene", str(scene), "--out", str(tmp_path / "est"))
    assert e.returncode == 0, e.stderr[-3000:]
    summary = json.loads((out / "report" / "summary.json").read_text())

    def rows(path: Path) -> list[tuple]:
        return sorted((a["im_id"], round(a["score"], 9), *np.round(a["R"], 6).ravel(), *np.round(a["t"], 4))
                      for a in bop_io.read_results_csv(path) if a["scene_id"] == 0)

    got = rows(tmp_path / "est" / "binsight_captured-test.csv")
    assert got == rows(out / "report" / summary["results_file"])
    poses = json.loads((tmp_path / "est" / "poses.json").read_text())
    assert len(poses["estimates"]) * len(list((scene / "rgb").iterdir())) == len(got)
    assert sum(poses["counts"].values()) == len(poses["estimates"])
    for p in poses["estimates"]:
        assert p["decision"] in ("accept", "review", "reject")
        assert len(p["keypoint_uncertainty"]) == card["n_keypoints"]
    assert len(list((tmp_path / "est" / "overlay").glob("*.png"))) == len(list((scene / "rgb").iterdir()))


def test_estimate_refuses_a_missing_camera_pose_a_depth_of_another_size_and_another_parts_run(fitted, tmp_path):
    out, r = fitted
    assert r.returncode == 0, r.stderr[-3000:]
    run = out / "run_ft1"
    scene = tmp_path / "d" / "test" / "000000"
    shutil.copytree(out / "data" / "test" / "000000", scene, ignore=shutil.ignore_patterns("scene_gt*.json"))
    shutil.copytree(out / "data" / "models", tmp_path / "d" / "models")
    cams = json.loads((scene / "scene_camera.json").read_text())
    del cams["1"]["cam_R_w2c"], cams["1"]["cam_t_w2c"]  # a view the arm did not report
    (scene / "scene_camera.json").write_text(json.dumps(cams))
    e = _estimate("--run", str(run), "--scene", str(scene), "--out", str(tmp_path / "est"))
    assert e.returncode == 2 and "1.cam_R_w2c" in e.stderr and "scene_camera.json" in e.stderr
    assert "Traceback" not in e.stderr and not (tmp_path / "est").exists()
    shutil.copy(out / "data" / "test" / "000000" / "scene_camera.json", scene / "scene_camera.json")
    depth = scene / "depth" / "000001.png"
    import cv2

    cv2.imwrite(str(depth), np.zeros((10, 12), np.uint16))
    e = _estimate("--run", str(run), "--scene", str(scene), "--out", str(tmp_path / "est"))
    assert e.returncode == 2 and "000001.png" in e.stderr and "12x10" in e.stderr
    assert not (tmp_path / "est").exists()
    other = tmp_path / "gear"
    c = subprocess.run([sys.executable, "-m", "binsight.cli.main", "cad", "gear", "--out", str(other)],
                       capture_output=True, text=True, timeout=300)
    assert c.returncode == 0, c.stderr
    shutil.copy(out / "data" / "test" / "000000" / "depth" / "000001.png", depth)
    e = _estimate("--run", str(run), "--scene", str(scene), "--out", str(tmp_path / "est"), "--data", str(other))
    assert e.returncode == 2 and "trained for another part" in e.stderr and "models_info.json" in e.stderr


def _without_camera_poses(src: Path, dest: Path, jpeg: bool = False) -> Path:
    """A copy of a dataset as BOP allows and BlenderProc or a public dataset may write it: no
    cam_R_w2c/cam_t_w2c, optionally JPEG RGB and a scene_gt_coco.json beside the BOP files."""
    import cv2

    shutil.copytree(src, dest, ignore=shutil.ignore_patterns("train_pbr"))
    for cams_path in dest.glob("test/*/scene_camera.json"):
        cams = json.loads(cams_path.read_text())
        for c in cams.values():
            del c["cam_R_w2c"], c["cam_t_w2c"]
        cams_path.write_text(json.dumps(cams))
        (cams_path.parent / "scene_gt_coco.json").write_text('{"images": [], "annotations": [], "categories": []}')
        if jpeg:
            for png in (cams_path.parent / "rgb").glob("*.png"):
                cv2.imwrite(str(png.with_suffix(".jpg")), cv2.imread(str(png)), [cv2.IMWRITE_JPEG_QUALITY, 95])
                png.unlink()
    return dest


def test_a_dataset_without_camera_poses_is_validated_single_view_alone_with_the_same_figures(fitted, tmp_path):
    out, r = fitted
    assert r.returncode == 0, r.stderr[-3000:]
    run, cfg = out / "run_ft1", str(REPO / "configs" / "ci_e2e.yaml")
    data = _without_camera_poses(out / "data", tmp_path / "bop")
    v = subprocess.run([sys.executable, "-m", "binsight.cli.main", "validate", "--config", cfg, "--data", str(data),
                        "--run", str(run), "--out", str(tmp_path / "r"), "--set", "validate.write_thresholds=false"],
                       capture_output=True, text=True, timeout=900)
    assert v.returncode == 0, v.stderr[-3000:]
    assert "only single-view runs" in v.stdout
    got = json.loads((tmp_path / "r" / "summary.json").read_text())
    posed = json.loads((out / "report" / "summary.json").read_text())
    assert list(got["methods"]) == ["single_view"]
    a, b = got["methods"]["single_view"], posed["methods"]["single_view"]
    # Each view alone in its own camera frame finds what it found in the shared world frame.
    assert a["n_gt"] == b["n_gt"] and abs(a["correct_detection_rate"] - b["correct_detection_rate"]) * a["n_gt"] <= 1
    rows = bop_io.read_results_csv(tmp_path / "r" / got["results_file"])
    assert len(rows) >= a["n_estimates"]  # each single-view estimate on its own image (ignored ones too)
    jpeg = _without_camera_poses(out / "data", tmp_path / "bp", jpeg=True)
    c = subprocess.run([sys.executable, "-m", "binsight.cli.main", "check", "--data", str(jpeg)],
                       capture_output=True, text=True, timeout=300)
    assert c.returncode == 0 and "without cam_R_w2c" in c.stdout, c.stderr
    j = subprocess.run([sys.executable, "-m", "binsight.cli.main", "validate", "--config", cfg, "--data", str(jpeg),
                        "--run", str(run), "--out", str(tmp_path / "j"), "--set", "validate.write_thresholds=false"],
                       capture_output=True, text=True, timeout=900)
    assert j.returncode == 0, j.stderr[-3000:]
    o = subprocess.run([sys.executable, "-m", "binsight.cli.main", "validate", "--config", cfg, "--data", str(jpeg),
                        "--oracle-only", "--out", str(tmp_path / "o")], capture_output=True, text=True, timeout=300)
    assert o.returncode == 2 and "needs cam_R_w2c" in o.stderr and "Traceback" not in o.stderr


def test_a_dataset_without_masks_is_validated_without_the_oracle_said_so(fitted, tmp_path):
    out, r = fitted
    assert r.returncode == 0, r.stderr[-3000:]
    data = tmp_path / "nomask"
    shutil.copytree(out / "data", data, ignore=shutil.ignore_patterns("train_pbr", "mask", "mask_visib"))
    cfg = str(REPO / "configs" / "ci_e2e.yaml")
    v = subprocess.run([sys.executable, "-m", "binsight.cli.main", "validate", "--config", cfg, "--data", str(data),
                        "--run", str(out / "run_ft1"), "--out", str(tmp_path / "r"), "--no-baselines",
                        "--set", "validate.write_thresholds=false"], capture_output=True, text=True, timeout=900)
    assert v.returncode == 0, v.stderr[-3000:]
    assert "no ground-truth masks, so no oracle" in v.stdout
    got = json.loads((tmp_path / "r" / "summary.json").read_text())["methods"]
    posed = json.loads((out / "report" / "summary.json").read_text())["methods"]
    assert list(got) == ["ours"] and got["ours"]["correct_detection_rate"] == posed["ours"]["correct_detection_rate"]
