"""Ours against camera-pose errors as a robot arm gives them (validate.camera_error): the kept bracket
network on fixed test scenes of its preset, the same scenes and detections at every level.

    .venv/bin/python bench/bench_camera_error.py [--run RUN] [--scenes 2] [--seed 2000] [--out out/bench_camera_error]
                                                 [--levels LEVEL ...] [--set KEY=VALUE ...]

Levels: exact poses; per-view noise 0.5 mm / 0.1°, 1 mm / 0.2° (the issue's goal: <= 2 points lost),
2 mm / 0.5°; and a fixed hand-eye offset of 1 mm / 0.2° with 0.5 mm / 0.1° noise (`--levels` runs some,
"exact" first for the points lost; `--set` overrides the config at every level). Prints the
correct-detection rate, the mean (mm, deg) of the correct and the points lost against the first level.
RUN defaults to bench/networks/bracket_84, exported into OUT/run.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from kept import kept_run

from binsight.config.schema import load_config
from binsight.render.generate import generate
from binsight.validate.run import validate

REPO = Path(__file__).resolve().parents[1]
LEVELS = {
    "exact": [],
    "0.5 mm, 0.1 deg": ["validate.camera_error.translation_mm=0.5", "validate.camera_error.rotation_deg=0.1"],
    "1 mm, 0.2 deg": ["validate.camera_error.translation_mm=1.0", "validate.camera_error.rotation_deg=0.2"],
    "2 mm, 0.5 deg": ["validate.camera_error.translation_mm=2.0", "validate.camera_error.rotation_deg=0.5"],
    "hand-eye 1 mm, 0.2 deg + 0.5/0.1": ["validate.camera_error.hand_eye_mm=[0.6, -0.6, 0.5]",
                                         "validate.camera_error.hand_eye_deg=[0.12, 0.1, -0.12]",
                                         "validate.camera_error.translation_mm=0.5",
                                         "validate.camera_error.rotation_deg=0.1"],
}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--run", help="an exported run (default: bench/networks/bracket_84, exported into OUT/run)")
    ap.add_argument("--config", default=str(REPO / "configs" / "bench_paper.yaml"))
    ap.add_argument("--scenes", type=int, default=2)
    ap.add_argument("--seed", type=int, default=2000)
    ap.add_argument("--out", default="out/bench_camera_error")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="a config override, for every level")
    ap.add_argument("--levels", nargs="+", choices=list(LEVELS), default=list(LEVELS), help="the levels run")
    args = ap.parse_args()
    out = Path(args.out)
    run = kept_run(args.run, out)
    base = ["generate.stereo.keep_ir=false", f"generate.seed={args.seed}", f"generate.scenes={args.scenes}",
            "validate.ppf.enabled=false", "validate.baselines=false", "validate.views_curve=[8]",
            "validate.report_scenes=0", "validate.write_thresholds=false"]
    generate(load_config(args.config, base), out / "data", "test")
    rows = []
    for name in args.levels:
        cfg = load_config(args.config, [*base, *args.set, *LEVELS[name]])
        s = validate(cfg, out / "data", run, out / "report", split="test",
                     log=lambda *_: None)
        rows.append((name, s["methods"]["ours"], s["evaluated_objects"]))
    exact = rows[0][1]["correct_detection_rate"]
    print(f"\nours on {args.scenes} scenes at seed {args.seed} ({rows[0][2]} objects), camera poses with errors")
    print(f"{'camera poses':<36}{'rate':>8}{'mean mm':>9}{'mean deg':>9}{'lost (points)':>15}")
    for name, m, _ in rows:
        e = m["mean_error"]["green"] or [float("nan")] * 2
        rate = m["correct_detection_rate"]
        print(f"{name:<36}{100 * rate:>7.1f}%{e[0]:>9.2f}{e[1]:>9.2f}{100 * (exact - rate):>15.1f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
