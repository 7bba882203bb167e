"""The accuracy gate: the kept bracket network (bench/networks/bracket_84) on two fixed test scenes of
its preset, inference only. Ours must stay at >= 90% and above single-view, so a change that breaks
the method fails `make test` even when the geometry (the end-to-end test's oracle) is still right."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
KEPT = REPO / "bench" / "networks" / "bracket_84"
SEED = 2000  # the kept network's second test set (network.json): scenes drawn by seed, never trained on


def _binsight(*args: str) -> subprocess.CompletedProcess:
    r = subprocess.run([sys.executable, "-m", "binsight.cli.main", *args], capture_output=True, text=True,
                       timeout=1200)
    assert r.returncode == 0, r.stderr[-3000:]
    return r


def test_the_kept_bracket_network_keeps_ours_above_90_percent_and_above_single_view(tmp_path):
    cfg = str(REPO / "configs" / "bench_paper.yaml")
    run = tmp_path / "run"
    run.mkdir()
    shutil.copy(KEPT / "checkpoint.pt", run / "checkpoint.pt")
    _binsight("export", "--run", str(run))
    data = tmp_path / "data"
    _binsight("generate", "--config", cfg, "--out", str(data), "--split", "test", "--scenes", "2", "--seed",
              str(SEED), "--set", "generate.stereo.keep_ir=false")
    _binsight("validate", "--config", cfg, "--data", str(data), "--run", str(run), "--out", str(tmp_path / "r"),
              "--set", "validate.ppf.enabled=false", "--set", "validate.views_curve=[8]",
              "--set", "validate.report_scenes=0")
    methods = json.loads((tmp_path / "r" / "summary.json").read_text())["methods"]
    ours, single = methods["ours"]["correct_detection_rate"], methods["single_view"]["correct_detection_rate"]
    assert methods["ours"]["n_gt"] >= 20
    assert ours >= 0.90 and single < ours, (ours, single)
