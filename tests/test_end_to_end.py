"""The whole pipeline on a tiny config: generate, train, export, validate with baselines. The tiny
network is weak, but the oracle run proves the geometry end to end on rendered stereo data."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np

from binsight.io import bop as bop_io

REPO = Path(__file__).resolve().parents[1]


def test_fit_runs_the_recipe_prints_its_budget_writes_bop_results_and_the_oracle_is_right(tmp_path):
    out = tmp_path / "fit"
    r = subprocess.run(
        [sys.executable, "-m", "binsight.cli.main", "fit", "bracket", "--config", str(REPO / "configs" / "ci_e2e.yaml"),
         "--out", str(out)],
        capture_output=True, text=True, timeout=1800,
    )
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
