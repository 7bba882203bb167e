"""The `binsight` command. Each subcommand takes --config FILE and any number of --set key=value."""

from __future__ import annotations

import argparse
import errno
import sys
from collections.abc import Callable
from pathlib import Path

from binsight.io.errors import BinsightError


def _common(p: argparse.ArgumentParser) -> None:
    p.add_argument("--config", metavar="FILE", help="YAML preset (see configs/)")
    p.add_argument(
        "--set",
        dest="sets",
        metavar="KEY=VALUE",
        action="append",
        default=[],
        help="override a config value, e.g. --set cad.n_keypoints=12 (repeatable)",
    )


def cmd_cad(args: argparse.Namespace) -> int:
    from binsight.cad.intake import intake, write_models
    from binsight.config.schema import load_config

    sets = list(args.sets)
    if args.units:
        sets.append(f"cad.units={args.units}")
    if args.symmetry:
        sets.append(f"cad.symmetry={args.symmetry}")
    cfg = load_config(args.config, sets)
    res = intake(args.part, cfg.cad, obj_id=args.obj_id)
    models = write_models(res, args.out, cfg.cad)
    print(f"wrote {models}/obj_{args.obj_id:06d}.ply, models_info.json, keypoints and intake report; "
          f"models_eval/obj_{args.obj_id:06d}.ply (even surface points for ADD)")
    return 0


EXIT_PARTIAL = 3  # some of the work failed (e.g. scenes after their retries); the rest is done


def _dataset(args: argparse.Namespace) -> str:
    """The dataset a command reads: --data DIR, or DIR given as the positional argument."""
    if args.data and args.dataset and args.data != args.dataset:
        raise BinsightError(f"two datasets given: --data {args.data} and {args.dataset}", field="--data")
    if not (args.data or args.dataset):
        raise BinsightError("no dataset given", field="--data")
    return args.data or args.dataset


def cmd_check(args: argparse.Namespace) -> int:
    from binsight.config.schema import load_config
    from binsight.io.check import check_dataset

    load_config(args.config, args.sets)
    s = check_dataset(_dataset(args))
    splits = ", ".join(f"{k}: {v} scenes" for k, v in s.scenes.items()) or "no scenes"
    print(f"ok: objects {s.models}; {splits}; {s.images} images, {s.instances} annotated instances")
    if s.unposed:
        print(f"{s.unposed} images without cam_R_w2c/cam_t_w2c: only single-view methods can use their scenes")
    return 0


def cmd_generate(args: argparse.Namespace) -> int:
    from binsight.config.schema import load_config
    from binsight.render.generate import generate
    from binsight.render.heap import fix_mmap_threshold

    sets = list(args.sets)
    for key, value in (("scenes", args.scenes), ("seed", args.seed), ("workers", args.workers)):
        if value is not None:
            sets.append(f"generate.{key}={value}")
    cfg = load_config(args.config, sets)
    fix_mmap_threshold()  # memory stays flat over long runs (binsight/render/heap.py)
    reports = generate(cfg, args.out, args.split, preview=args.preview)
    return 0 if all(r.status != "failed" for r in reports) else EXIT_PARTIAL


def cmd_validate(args: argparse.Namespace) -> int:
    from binsight.config.schema import load_config
    from binsight.validate.run import validate

    sets = list(args.sets)
    cfg = load_config(args.config, sets)
    validate(cfg, args.data, args.run, args.out, split=args.split, views=args.views, baselines=args.baselines,
             oracle_only=args.oracle_only)
    return 0


def cmd_estimate(args: argparse.Namespace) -> int:
    from binsight.cli.estimate import estimate_scene_folder
    from binsight.config.schema import load_config

    cfg = load_config(args.config, args.sets)
    estimate_scene_folder(cfg, Path(args.run), Path(args.scene), Path(args.out),
                          Path(args.data) if args.data else None, args.method)
    return 0


def cmd_bop_params(args: argparse.Namespace) -> int:
    from binsight.config.schema import load_config
    from binsight.io.bop import dataset_name
    from binsight.io.bop_params import dataset_params_entry

    load_config(args.config, args.sets)
    data = _dataset(args)
    name = dataset_name(data, args.name, field="--name")
    print(dataset_params_entry(data, name), end="")
    return 0


def cmd_config(args: argparse.Namespace) -> int:
    from binsight.config.schema import config_to_dict, load_config

    if args.docs:
        from binsight.config.docs import config_reference
        from binsight.io import atomic

        atomic.write_text(Path(args.docs), config_reference())
        print(f"wrote {args.docs}")
        return 0
    import yaml

    cfg = load_config(args.config, args.sets)
    print(yaml.safe_dump(config_to_dict(cfg), sort_keys=False, default_flow_style=None), end="")
    return 0


def cmd_demo(args: argparse.Namespace) -> int:
    from binsight.cli.recipe import run_recipe
    from binsight.config.schema import load_config

    run_recipe(load_config(args.config, args.sets), args.out)
    return 0


def cmd_fit(args: argparse.Namespace) -> int:
    from binsight.cli.recipe import run_recipe
    from binsight.config.schema import load_config

    run_recipe(load_config(args.config, [*args.sets, f"generate.part={args.part}"]), args.out)
    return 0


def build_parser() -> argparse.ArgumentParser:
    from binsight import __version__
    from binsight.cad.parts import PARTS

    p = argparse.ArgumentParser(
        prog="binsight",
        description="Synthetic multi-view bin-picking datasets, keypoint networks and 6D pose validation.",
    )
    p.add_argument("--version", action="version", version=f"binsight {__version__}")
    sub = p.add_subparsers(dest="command", metavar="COMMAND", required=True)

    c = sub.add_parser(
        "cad",
        help="CAD file (or embedded part) -> BOP models/ with figures, keypoints and symmetries",
        description="Load, check, repair and measure a part; write BOP models/ (mm) with keypoints.",
    )
    c.add_argument("part", help=f"STL/OBJ/PLY/OFF/GLB file, or an embedded part: {', '.join(PARTS)}")
    c.add_argument("--out", required=True, metavar="DIR", help="dataset folder; writes DIR/models/")
    c.add_argument("--units", choices=["auto", "mm", "m", "inch"], help="units of the file (default: auto)")
    c.add_argument("--symmetry", metavar="auto|none|FILE", help="symmetry detection or a BOP-style JSON file")
    c.add_argument("--obj-id", type=int, default=1, help="BOP object id (default 1)")
    _common(c)
    c.set_defaults(func=cmd_cad)

    g = sub.add_parser(
        "generate",
        help="render a BOP dataset of physics-dropped bins seen from eye-in-hand views (Blender)",
        description="Deterministic, resumable synthetic bin-picking scenes in BOP format.",
    )
    g.add_argument("--out", required=True, metavar="DIR", help="dataset folder (models/, camera.json, SPLIT/)")
    g.add_argument("--split", default="train_pbr", choices=["train_pbr", "test"])
    g.add_argument("--scenes", type=int, help="number of scenes (default from config: generate.scenes)")
    g.add_argument("--seed", type=int, help="dataset seed (generate.seed)")
    g.add_argument("--workers", type=int, help="parallel Blender processes (generate.workers)")
    g.add_argument("--preview", action="store_true", help="write a contact sheet of the first scene")
    _common(g)
    g.set_defaults(func=cmd_generate)

    v = sub.add_parser(
        "validate",
        help="the whole pipeline on BOP test scenes, with single-view, pose-fusion and oracle baselines",
        description="Detector -> keypoint net (onnxruntime) -> multi-view fusion -> RANSAC -> filtered ICP -> "
        "confidence, scored like the paper's Table II; writes a BOP results CSV and REPORT/index.html.",
    )
    v.add_argument("--data", required=True, metavar="DIR", help="BOP dataset (from `binsight generate`)")
    v.add_argument("--run", metavar="RUN", help="trained and exported run (from `binsight train` + `export`)")
    v.add_argument("--out", required=True, metavar="REPORT", help="report folder")
    v.add_argument("--split", choices=["test", "train_pbr"], help="default from config: validate.split (test)")
    v.add_argument("--views", type=int, help="use the first V views of each scene (default: all)")
    v.add_argument("--baselines", action=argparse.BooleanOptionalAction, default=None,
                   help="also run single-view and pose-level fusion (default from config: on)")
    v.add_argument("--oracle-only", action="store_true", help="only the ground-truth oracle (no network needed)")
    _common(v)
    v.set_defaults(func=cmd_validate)

    e = sub.add_parser(
        "estimate",
        help="a validated run on captured views (a BOP scene folder without ground truth): poses, overlays",
        description="The method of `validate` on one scene folder (rgb/, depth/, scene_camera.json with cam_K, "
        "depth_scale and cam_R_w2c/cam_t_w2c on every image); writes OUT/METHOD_DATASET-SPLIT.csv (BOP results), "
        "OUT/poses.json (world frame, with each estimate's decision at the run's calibrated thresholds) and "
        "OUT/overlay/IM_ID.png. Example: binsight estimate --run out/fit/run --scene captures/test/000000 --out est",
    )
    e.add_argument("--run", required=True, metavar="RUN", help="exported run (validated: its thresholds decide)")
    e.add_argument("--scene", required=True, metavar="DIR", help="BOP scene folder: DATASET/SPLIT/SCENE_ID")
    e.add_argument("--out", required=True, metavar="OUT", help="output folder (replaced as a whole)")
    e.add_argument("--data", metavar="DIR", help="dataset with the part's models/ (default: the scene's, two up)")
    e.add_argument("--method", default="ours", choices=["ours", "single_view", "pose_fusion"])
    _common(e)
    e.set_defaults(func=cmd_estimate)

    d = sub.add_parser(
        "demo",
        help="end to end on an embedded part: generate, train, export, validate with baselines",
        description="configs/demo.yaml by default. Resumable: re-running continues where it stopped.",
    )
    d.add_argument("--out", default="out/demo", metavar="DIR", help="DIR/data, DIR/run, DIR/report")
    _common(d)
    d.set_defaults(func=cmd_demo, config_default="configs/demo.yaml")

    t = sub.add_parser(
        "fit",
        help="a part's whole job: generate, train, fine-tune, export, validate with baselines; its budget first",
        description="configs/fit.yaml by default, the same for every part: scenes sized to the part, training "
        "by a step budget. Prints the time budget measured on this machine before the first render and the "
        "table at the end. Resumable: re-running continues where it stopped.",
    )
    t.add_argument("part", metavar="PART", help="CAD file (STL, PLY, OBJ, ...) or embedded part name")
    t.add_argument("--out", required=True, metavar="DIR", help="DIR/data, DIR/run (DIR/run_ft1, ...), DIR/report")
    _common(t)
    t.set_defaults(func=cmd_fit, config_default="configs/fit.yaml")

    b = sub.add_parser(
        "bop-params",
        help="print the entry bop_toolkit's dataset_params.py needs for a dataset",
        description="Object ids, symmetric ids, scene ids per split, image size and the test split's "
        "camera-object distances, as lines to paste into bop_toolkit_lib/dataset_params.py.",
    )
    b.add_argument("dataset", metavar="DIR", nargs="?", help="the dataset (or --data DIR)")
    b.add_argument("--data", metavar="DIR", help="the dataset")
    b.add_argument("--name", help="the dataset's name in bop_toolkit (letters, digits; default: the folder's)")
    _common(b)
    b.set_defaults(func=cmd_bop_params)

    f = sub.add_parser(
        "config",
        help="print the resolved config a run will use (defaults < --config < --set), or write docs/config.md",
        description="Without options (or with --show): the config as YAML, every key resolved. "
        "--docs FILE: the reference of every key (default, range, what it does) as Markdown.",
    )
    f.add_argument("--show", action="store_true", help="print the resolved config (the default action)")
    f.add_argument("--docs", metavar="FILE", help="write the Markdown reference of every key to FILE")
    _common(f)
    f.set_defaults(func=cmd_config)

    k = sub.add_parser(
        "check",
        help="validate a BOP dataset folder: its files readable and consistent with each other",
        description="Read every JSON file, depth map and mask of a dataset and check that they agree.",
    )
    k.add_argument("dataset", metavar="DIR", nargs="?", help="the dataset (or --data DIR)")
    k.add_argument("--data", metavar="DIR", help="the dataset")
    _common(k)
    k.set_defaults(func=cmd_check)

    from binsight.cli.commands import register as register_trainer

    register_trainer(sub, _common)
    for name, sp in sub.choices.items():
        sp.epilog = f"example: {EXAMPLES[name]}"
    return p


EXAMPLES = {
    "cad": "binsight cad parts/flange.stl --out work/data --units mm",
    "generate": "binsight generate --out work/data --scenes 24 --preview",
    "validate": "binsight validate --data work/data --run work/run --out work/report",
    "estimate": "binsight estimate --run work/run --scene captures/test/000000 --out work/est",
    "demo": "binsight demo --out out/demo",
    "fit": "binsight fit parts/flange.stl --out out/flange",
    "bop-params": "binsight bop-params --data work/data --name mybins",
    "config": "binsight config --config configs/fit.yaml --set train.keypoints.steps=3000",
    "check": "binsight check --data work/data",
    "train": "binsight train --data work/data --out work/run",
    "export": "binsight export --run work/run",
    "keep": "binsight keep --run work/run --out bench/networks/my_part --half",
}


# The machine, not the input, refused: out of disk or quota, a read-only disk, no permission, no descriptors.
REFUSED = {errno.ENOSPC, errno.EDQUOT, errno.EROFS, errno.EACCES, errno.EPERM, errno.EMFILE, errno.ENFILE}


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    func: Callable[[argparse.Namespace], int] = args.func
    if getattr(args, "config", None) is None and getattr(args, "config_default", None):
        default = Path(__file__).resolve().parents[2] / args.config_default
        args.config = str(default) if default.is_file() else None
    try:
        return func(args)
    except BinsightError as e:
        print(f"binsight {args.command}: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"binsight {args.command}: interrupted", file=sys.stderr)
        return 130
    except OSError as e:
        if e.errno not in REFUSED:
            raise
        where = f"{e.filename}: " if e.filename else ""
        print(f"binsight {args.command}: error: {where}{e.strerror}; free it and run the command again (finished "
              "steps and scenes are kept, nothing was left half-written)", file=sys.stderr)
        return 4


if __name__ == "__main__":
    sys.exit(main())
