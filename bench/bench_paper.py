"""The paper-like experiment (issue 7): generate N training and M test scenes of embedded parts at the
default preset, train, export, validate with the baselines, and print the paper's Table II for them.

    .venv/bin/python bench/bench_paper.py [--parts bracket gear] [--config configs/bench_paper.yaml]
                                          [--out out/bench_paper] [--set k=v ...]

Each part runs the recipe of `binsight fit` and `binsight demo` into OUT/PART (resumable: re-running
continues). Goals: ours >= 95% on the bracket, >= 20 points above single-view, correct detections <= 0.5 mm and 2 deg.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from binsight.cad.rest import RESTS
from binsight.cli.recipe import run_recipe
from binsight.config.schema import load_config
from binsight.config.train import TrainConfig
from binsight.train import dataset as ds
from binsight.validate.run import LABELS, METHODS


def data_sizes(out: Path, cfg: TrainConfig) -> dict[str, int]:
    """Scenes and images per split, and the training crops (the trainer's own instance selection)."""
    data = out / "data"
    sizes = {}
    for split in ("train_pbr", "test"):
        scenes = [p for p in (data / split).iterdir() if p.is_dir() and p.name.isdigit()]
        sizes[f"{split} scenes"] = len(scenes)
        sizes[f"{split} images"] = sum(len(list((p / "rgb").glob("*.[jp][pn]g"))) for p in scenes)
    images = ds.scan(data, ds.load_object(data, cfg.data.obj_id), cfg)
    sizes["training crops"] = sum(len(im.instances) for im in images)
    return sizes


def _pair(e: list[float] | None) -> str:
    return f"({e[0]:.2f}, {e[1]:.1f})" if e else "(-)"


def _rest_cell(c: dict | None) -> str:
    return "-" if c is None else f"{100 * c['correct_detection_rate']:5.1f}% " + _pair(c["mean_error"])


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--parts", nargs="+", default=["bracket"])
    ap.add_argument("--config", default="configs/bench_paper.yaml")
    ap.add_argument("--out", default="out/bench_paper")
    ap.add_argument("--set", dest="sets", action="append", default=[])
    args = ap.parse_args()
    rows = []
    for part in args.parts:
        cfg = load_config(args.config, [*args.sets, f"generate.part={part}"])
        out = Path(args.out) / part
        summary = run_recipe(cfg, out)
        rows.append((part, summary, data_sizes(out, cfg.train)))
    ms = [m for m in METHODS if m in rows[0][1]["methods"]]
    print("\ncorrect-detection rate at 0.1 d (ADD; ADD over the symmetries, or ADD-S for continuous ones); "
          "(mean mm, deg) of the correct ones")
    print(f"{'part':<10}{'objects':>8}" + "".join(f"{LABELS[m]:>22}" for m in ms))
    for part, s, _ in rows:
        r = s["methods"]
        cells = [f"{100 * r[m]['correct_detection_rate']:5.1f}% " + _pair(r[m]["mean_error"]["green"]) for m in ms]
        print(f"{part:<10}{s['evaluated_objects']:>8}" + "".join(f"{c:>22}" for c in cells))
        print(f"{'  median':<18}" + "".join(f"{_pair(r[m]['median_error']['green']):>22}" for m in ms))
        for rest in RESTS:  # how the parts lie; single-view counts views
            cells = [r[m].get("by_rest", {}).get(rest) for m in ms]
            n = next((c["n_gt"] for m, c in zip(ms, cells, strict=True) if c and m != "single_view"), "")
            if any(cells):
                print(f"{'  ' + rest:<10}{n:>8}" + "".join(f"{_rest_cell(c):>22}" for c in cells))
    for part, s, sizes in rows:
        secs = s.get("recipe_seconds", {})
        print(f"{part}: " + ", ".join(f"{k} {v}" for k, v in sizes.items()) + "; "
              + ", ".join(f"{k} {v / 60:.1f} min" for k, v in secs.items()))
    return 0


if __name__ == "__main__":
    sys.exit(main())
