"""The seven-part Table II (issue 43): `binsight fit`'s recipe on each part with one config
(configs/fit.yaml), each part's network kept under bench/networks/PART_fit, and the paper's table for
them: single-view, pose fusion, PPF, ours and the oracle; the correct-detection rate at ADD(-S) < 0.1 d
(ADD over the symmetries for discrete ones), the mean mm and degrees of the correct, AP, and the
precision at 50% and 80% recall. Two parts also run with diffuse instead of metal material.

    .venv/bin/python bench/bench_parts.py [--parts bracket nut ...] [--diffuse eyebolt nut]
                                          [--out out/bench_parts] [--tuning] [--keep] [--set k=v ...]

Test hygiene: the report's test scenes are drawn at TEST_SEED, fixed before any run and used for this
table only (at REPORT_SEEDS for a part whose TEST_SEED scenes informed a choice, into OUT/PART_seedN);
`--tuning` draws them at TUNING_SEED into OUT_tuning instead, for every choice made on the way.
Resumable per part: re-running continues where each recipe stopped, and a part whose network is kept
under bench/networks/PART_fit is only tested (its test scenes drawn again by seed). ~2 h per part on
2 cores to train, 30-60 min to test.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from binsight.cli.recipe import run_recipe
from binsight.config.schema import load_config
from binsight.report.report import LABELS
from binsight.validate.run import METHODS

REPO = Path(__file__).resolve().parents[1]
CAD = REPO.parent / "shared" / "cad"
PARTS = {  # the paper's seven kinds: no symmetry, C12, D6, C2 and three parts made by others
    "bracket": "bracket",
    "gear": "gear",
    "nut": "nut",
    "eyebolt": "eyebolt",
    "tube": str(CAD / "tube.obj"),
    "nozzle": str(CAD / "nozzle_l80.ply"),
    "wrench": str(CAD / "wrench_spark_plug_19.ply"),
}
UNITS = {"tube": "inch"}  # the file's units, which it leaves ambiguous (11.84 long: a 300 mm pipe, not 12 mm)
TEST_SEED = 7043  # the report's test scenes; chosen before any run of this table
# Parts whose report scenes at TEST_SEED later informed a choice, and so became tuning sets: their report
# scenes are drawn at a seed chosen before their next run (docs/benchmarks.md).
REPORT_SEEDS = {"tube": 15043, "nozzle": 15043}
TUNING_SEED = 1043  # the test scenes of every run that informs a choice
DIFFUSE = ["generate.material.metallic=[0.0, 0.0]", "generate.material.roughness=[0.6, 0.95]"]


def _cell(s: dict) -> str:
    e = s["mean_error"]["green"]
    p = s.get("precision_at_recall", {})
    pr = "/".join("-" if p.get(k) is None else f"{p[k]:.2f}" for k in ("0.5", "0.8"))
    err = f"({e[0]:.2f}, {e[1]:.1f})" if e else "(-)"
    return f"{100 * s['correct_detection_rate']:5.1f}% {err} {s['average_precision']:.2f} {pr}"


def _restore(part: str, out: Path) -> None:
    """A part's kept network goes into its recipe's run folder, so the recipe only tests it."""
    import shutil

    kept = REPO / "bench" / "networks" / f"{part}_fit" / "checkpoint.pt"
    if kept.exists() and not (out / "run" / "checkpoint.pt").exists():
        (out / "run").mkdir(parents=True, exist_ok=True)
        shutil.copyfile(kept, out / "run" / "checkpoint.pt")


def _keep(part: str, out: Path, summary: dict, seed: int) -> None:
    from binsight.train.keep import keep_run

    dest = REPO / "bench" / "networks" / f"{part}_fit"
    if (dest / "checkpoint.pt").exists():
        return
    run = sorted(p for p in out.iterdir() if p.is_dir() and p.name.startswith("run"))[-1]
    kept = keep_run(run, dest, half=True)
    source = PARTS[part]  # an embedded part's name, or a file under ../shared/cad (relative to the repository)
    cad = {"part": source if source in PARTS else str(Path(source).relative_to(REPO.parent).as_posix()),
           "units": UNITS.get(part, "auto")}
    record = {"part": part, "cad": cad, "recipe": "bench/bench_parts.py", "config": "configs/fit.yaml", "kept": kept,
              "global_step": kept["global_step"],
              "test_seed": seed, "figures": {m: summary["methods"][m] for m in summary["methods"]},
              "recipe_seconds": summary.get("recipe_seconds")}
    for m in record["figures"].values():
        m.pop("pr", None)
    (dest / "network.json").write_text(json.dumps(record, indent=1))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--parts", nargs="*", default=list(PARTS), choices=list(PARTS), help="none: the diffuse lines only")
    # the two parts whose recipe is quickest (58 and 72 min metal), so both diffuse lines fit one afternoon
    ap.add_argument("--diffuse", nargs="*", default=["eyebolt", "nut"], choices=list(PARTS))
    ap.add_argument("--config", default=str(REPO / "configs" / "fit.yaml"))
    ap.add_argument("--out", default="out/bench_parts")
    ap.add_argument("--tuning", action="store_true", help=f"test scenes at seed {TUNING_SEED}, into OUT_tuning")
    ap.add_argument("--keep", action="store_true", help="keep each part's network under bench/networks/PART_fit")
    ap.add_argument("--set", dest="sets", action="append", default=[])
    args = ap.parse_args()
    root = Path(args.out + ("_tuning" if args.tuning else ""))
    runs = [(p, p, []) for p in args.parts] + [(f"{p} diffuse", f"{p}_diffuse", DIFFUSE) for p in args.diffuse]
    rows = []
    for label, folder, extra in runs:
        name = label.split()[0]
        seed = TUNING_SEED if args.tuning else REPORT_SEEDS.get(name, TEST_SEED)
        folder += "" if seed in (TEST_SEED, TUNING_SEED) else f"_seed{seed}"
        units = [f"cad.units={UNITS[name]}"] if name in UNITS else []
        cfg = load_config(args.config, [*units, *args.sets, *extra, f"generate.part={PARTS[name]}",
                                        f"recipe.test_seed={seed}"])
        _restore(label, root / folder)
        summary = run_recipe(cfg, root / folder)
        rows.append((label, seed, summary))
        if args.keep and not args.tuning and not extra:
            _keep(label, root / folder, summary, seed)
    ms = [m for m in METHODS if m in rows[0][2]["methods"]]
    print(f"\n{'tuning' if args.tuning else 'report'} test scenes; per method: correct-detection "
          "rate at 0.1 d (ADD; over the symmetries; ADD-S for continuous ones), (mean mm, deg) of the correct, "
          "AP, precision at 50%/80% recall")
    print(f"{'part':<16}{'seed':>6}{'objects':>8}" + "".join(f"{LABELS[m]:>36}" for m in ms))
    for label, seed, s in rows:
        print(f"{label:<16}{seed:>6}{s['evaluated_objects']:>8}"
              + "".join(f"{_cell(s['methods'][m]):>36}" for m in ms))
    for label, _, s in rows:
        secs = s.get("recipe_seconds", {})
        print(f"{label}: " + ", ".join(f"{k} {v / 60:.1f} min" for k, v in secs.items())
              + f"; total {sum(secs.values()) / 60:.1f} min")
    return 0


if __name__ == "__main__":
    sys.exit(main())
