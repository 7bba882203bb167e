"""The trainer's subcommands of `binsight`, registered by binsight/cli/main.py (torch is imported lazily so
`binsight --help` stays fast)."""

from __future__ import annotations

import argparse
from collections.abc import Callable


def cmd_train(args: argparse.Namespace) -> int:
    from binsight.config.schema import load_config
    from binsight.infer.export import export_run
    from binsight.train.train import train

    # On --resume without --config/--set the run's own config is used; otherwise it must match it.
    given = args.config is not None or bool(args.sets)
    cfg = load_config(args.config, args.sets) if (given or not args.resume) else None
    train(args.data, args.out, cfg, resume=args.resume, init=args.init)
    export_run(args.out)
    return 0


def cmd_export(args: argparse.Namespace) -> int:
    from binsight.config.schema import load_config
    from binsight.infer.export import export_run

    load_config(args.config, args.sets)  # validated for consistency; the run's own config is exported
    export_run(args.run)
    return 0


def cmd_keep(args: argparse.Namespace) -> int:
    from binsight.train.keep import keep_run

    kept = keep_run(args.run, args.out, half=args.half)
    print(f"kept {args.run} (step {kept['global_step']}, {kept['weights_dtype']}) in {args.out}: "
          f"{kept['bytes'] / 2**20:.1f} MiB")
    return 0


def register(sub: argparse._SubParsersAction, common: Callable[[argparse.ArgumentParser], None]) -> None:
    """Adds `train`, `export` and `keep` to the `binsight` parser."""
    t = sub.add_parser(
        "train",
        help="train the detector and the keypoint network on a BOP dataset, then export them to ONNX",
        description="Train on DIR/train_pbr (split by scene) into RUN: checkpoint.pt, metrics.json, metrics.png, "
        "config.json, then keypoints.onnx, detector.onnx and model_card.json. Ctrl-C saves a checkpoint.",
    )
    t.add_argument("--data", required=True, metavar="DIR", help="BOP dataset (models/, train_pbr/)")
    t.add_argument("--out", required=True, metavar="RUN", help="run folder")
    t.add_argument("--resume", action="store_true", help="continue RUN/checkpoint.pt exactly")
    t.add_argument(
        "--init",
        metavar="RUN0",
        help="start a new run from RUN0's weights (fine-tune on more data or for more epochs; same part and "
        "network config; optimiser and schedule start afresh; a stage with 0 epochs keeps RUN0's network)",
    )
    common(t)
    t.set_defaults(func=cmd_train)

    e = sub.add_parser(
        "export",
        help="export RUN/checkpoint.pt to ONNX (detector.onnx, keypoints.onnx) and model_card.json",
        description="Export a run's networks to ONNX (opset >= 17, dynamic batch) with the model card embedded.",
    )
    e.add_argument("--run", required=True, metavar="RUN", help="run folder written by `binsight train`")
    common(e)
    e.set_defaults(func=cmd_export)

    k = sub.add_parser(
        "keep",
        help="copy a finished run's networks without the optimiser's state (to ship, or for a later --init)",
        description="Write DEST/checkpoint.pt: RUN's weights, config, keypoints and history, without what only "
        "a resume needs (the random states; a cut run's optimiser state); --half halves it. "
        "`binsight export --run DEST` and `binsight train --init DEST` read it; it cannot be resumed.",
    )
    k.add_argument("--run", required=True, metavar="RUN", help="finished run folder")
    k.add_argument("--out", required=True, metavar="DEST", help="new folder for the kept checkpoint")
    k.add_argument("--half", action="store_true", help="round the weights to float16 (for an --init)")
    k.set_defaults(func=cmd_keep)
