"""The `binsight` command. Each subcommand takes --config FILE and any number of --set key=value."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable

from generator.errors import BinsightError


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
    from generator.cad_intake import intake, write_models
    from generator.config import load_config

    sets = list(args.sets)
    if args.units:
        sets.append(f"cad.units={args.units}")
    if args.symmetry:
        sets.append(f"cad.symmetry={args.symmetry}")
    cfg = load_config(args.config, sets)
    res = intake(args.part, cfg.cad, obj_id=args.obj_id)
    models = write_models(res, args.out, cfg.cad)
    print(f"wrote {models}/obj_{args.obj_id:06d}.ply, models_info.json, keypoints and intake report")
    return 0


def cmd_check(args: argparse.Namespace) -> int:
    from generator.config import load_config
    from generator.dataset_check import check_dataset

    load_config(args.config, args.sets)
    s = check_dataset(args.dataset)
    splits = ", ".join(f"{k}: {v} scenes" for k, v in s.scenes.items()) or "no scenes"
    print(f"ok: objects {s.models}; {splits}; {s.images} images, {s.instances} annotated instances")
    return 0


def cmd_generate(args: argparse.Namespace) -> int:
    from generator.config import load_config
    from generator.generate import generate

    sets = list(args.sets)
    for key, value in (("scenes", args.scenes), ("seed", args.seed), ("workers", args.workers)):
        if value is not None:
            sets.append(f"generate.{key}={value}")
    cfg = load_config(args.config, sets)
    reports = generate(cfg, args.out, args.split, preview=args.preview)
    return 0 if all(r.status != "failed" for r in reports) else 1


def build_parser() -> argparse.ArgumentParser:
    from generator import __version__
    from generator.parts import PARTS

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

    k = sub.add_parser(
        "check",
        help="validate a BOP dataset folder with the Python and Rust readers",
        description="Read every JSON file, depth map and mask of a dataset and check that they agree.",
    )
    k.add_argument("dataset", metavar="DIR")
    _common(k)
    k.set_defaults(func=cmd_check)

    from trainer.commands import register as register_trainer

    register_trainer(sub, _common)
    return p


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    func: Callable[[argparse.Namespace], int] = args.func
    try:
        return func(args)
    except BinsightError as e:
        print(f"binsight {args.command}: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"binsight {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
