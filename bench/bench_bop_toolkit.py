"""bop_toolkit's own evaluation on a binsight test split and results file, beside binsight's BOP-protocol
figures on the same file (binsight/evaluate/bop_protocol.py), as one table.

    .venv/bin/python bench/bench_bop_toolkit.py --toolkit BOP_TOOLKIT_SRC --data DATASET
        --results REPORT/binsight_DATASET-test.csv [--python PY] [--work DIR]

BOP_TOOLKIT_SRC is a copy of thodan/bop_toolkit's source (never part of this repository); PY an
interpreter with its requirements (numpy, scipy, imageio, pypng). The copy is patched in a work folder
with the dataset's entry (`binsight bop-params`), then its eval_calc_errors.py and eval_calc_scores.py
run with eval_bop19_pose.py's settings for MSSD and MSPD (n_top -1, visib_gt_min -1, its thresholds).
VSD needs the toolkit's OpenGL renderer and is left out.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

from binsight.estimate.part import load_object
from binsight.evaluate.bop_protocol import MSPD_TH, MSSD_TH, Part, score_results
from binsight.io import bop as bop_io
from binsight.io.bop_params import dataset_params_entry

TH = {"mssd": MSSD_TH, "mspd": MSPD_TH}


def patch_dataset_params(src: Path, name: str, entry: str) -> None:
    """Inserts `binsight bop-params`' lines into the copy's dataset_params.py."""
    lines = entry.splitlines()
    obj_line, sym_line = lines[1], lines[2]
    branch = "\n".join(lines[5:]) + "\n"
    p = src / "bop_toolkit_lib" / "dataset_params.py"
    s = p.read_text()
    s = s.replace("    obj_ids = {\n", "    obj_ids = {\n" + obj_line + "\n", 1)
    s = s.replace("    symmetric_obj_ids = {\n", "    symmetric_obj_ids = {\n" + sym_line + "\n", 1)
    last = r'(\n    else:\n        raise ValueError\("Unknown BOP dataset)'
    s, n = re.subn(last, "\n" + branch.rstrip("\n") + r"\1", s, count=1)
    if n != 1:
        raise SystemExit(f"{p}: get_split_params' final else not found; the toolkit changed")
    p.write_text(s)


def toolkit_recalls(py: str, src: Path, data: Path, results: Path, work: Path) -> dict[str, list[float]]:
    env = {**os.environ, "BOP_PATH": str(data.parent), "PYTHONPATH": str(src)}
    res_dir, eval_dir = work / "results", work / "eval"
    res_dir.mkdir(exist_ok=True)
    shutil.copyfile(results, res_dir / results.name)
    name = results.stem
    out: dict[str, list[float]] = {}
    for err in ("mssd", "mspd"):
        subprocess.run([py, str(src / "scripts" / "eval_calc_errors.py"), "--n_top=-1", f"--error_type={err}",
                        f"--result_filenames={results.name}", f"--results_path={res_dir}", f"--eval_path={eval_dir}",
                        "--targets_filename=test_targets_bop19.json", "--max_sym_disc_step=0.01", "--skip_missing=1",
                        "--num_workers=1"], env=env, check=True, capture_output=True)
        sign = f"error={err}_ntop=-1"
        out[err] = []
        for th in TH[err]:
            subprocess.run([py, str(src / "scripts" / "eval_calc_scores.py"), f"--error_dir_paths={name}/{sign}",
                            f"--eval_path={eval_dir}", "--targets_filename=test_targets_bop19.json",
                            "--visib_gt_min=-1", f"--correct_th_{err}={th}"], env=env, check=True, capture_output=True)
            score = eval_dir / name / sign / f"scores_th={th:.3f}_min-visib=-1.000.json"  # misc.get_score_signature
            out[err].append(json.loads(score.read_text())["recall"])
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--toolkit", required=True, type=Path)
    ap.add_argument("--data", required=True, type=Path)
    ap.add_argument("--results", required=True, type=Path)
    ap.add_argument("--python", default=sys.executable)
    ap.add_argument("--work", type=Path, default=None)
    a = ap.parse_args()
    data, results = a.data.resolve(), a.results.resolve()
    dataset = results.stem.split("_", 1)[1].rsplit("-", 1)[0]
    if dataset != data.name:
        raise SystemExit(f"{results.name} names dataset '{dataset}', but the dataset folder is '{data.name}'")
    work = Path(a.work or tempfile.mkdtemp(prefix="bop_eval_"))
    src = work / "bop_toolkit"
    if not src.exists():
        shutil.copytree(a.toolkit, src, ignore=shutil.ignore_patterns(".git", "tests", "data"))
        patch_dataset_params(src, dataset, dataset_params_entry(data, dataset))
    theirs = toolkit_recalls(a.python, src, data, results, work)
    info = bop_io.read_models_info(data / "models" / "models_info.json")
    parts = {}
    for o in info:
        obj = load_object(data, o, np.zeros((0, 3)), "auto")
        parts[o] = Part(obj.points, obj.diameter, obj.symmetries, obj.error_type)
    ours = score_results(data, "test", bop_io.read_results_csv(results), parts)
    print(f"{results.name} on {data} (test, targets >= 10% visible per image)")
    print(f"{'':<24}{'bop_toolkit':>14}{'binsight':>14}")
    for err in ("mssd", "mspd"):
        mine = np.mean([ours[o][f"ar_{err}"] for o in ours])
        print(f"{'AR_' + err.upper():<24}{np.mean(theirs[err]):>14.4f}{mine:>14.4f}")
        mine_th = np.mean([ours[o]["recalls"][err] for o in ours], axis=0)
        for th, r, m in zip(TH[err], theirs[err], mine_th, strict=True):
            print(f"  recall at {th:<13.3g}{r:>14.4f}{m:>14.4f}")
    print(f"targets: {sum(s['targets'] for s in ours.values())} in {max(s['images'] for s in ours.values())} images")
    return 0


if __name__ == "__main__":
    sys.exit(main())
