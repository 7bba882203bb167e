"""`binsight demo`: the whole job on an embedded part, end to end, in resumable steps:
generate a training set and a test set, train, export, (fine-tune on more scenes,) validate with the
baselines."""

from __future__ import annotations

import time
from pathlib import Path

from binsight.config.schema import Config
from binsight.render.generate import generate


def _train_once(data: Path, run: Path, cfg: Config, init: Path | None) -> None:
    """Trains `run` unless it has finished; a killed run picks up where its last checkpoint left it.
    (A finished run is not resumed: a later fine-tune may have added scenes since, and a resumed run
    refuses a changed dataset.)"""
    from binsight.infer.export import export_run
    from binsight.train.train import CHECKPOINT, train

    if not (run / CHECKPOINT).exists():
        train(data, run, cfg, init=init)
    elif not _finished(run):
        train(data, run, cfg, resume=True)
    elif (run / "model_card.json").exists():  # finished and exported (the card is written last)
        return
    export_run(run)


def _finished(run: Path) -> bool:
    from binsight.train.train import CHECKPOINT, load_checkpoint

    return (run / CHECKPOINT).is_file() and bool(load_checkpoint(run).get("finished"))


def run_demo(cfg: Config, out: str | Path, log=print) -> dict:
    out = Path(out)
    data, report = out / "data", out / "report"
    times: dict[str, float] = {}
    # The recipe's steps: (training scenes, config, run folder), each step's run the next one's init.
    steps = [(cfg.demo.train_scenes, cfg, out / "run")]
    for i, ft in enumerate(cfg.demo.fine_tunes, 1):
        ft_cfg = cfg.model_copy(deep=True)
        ft_cfg.train.keypoints.epochs, ft_cfg.train.keypoints.lr = ft.keypoint_epochs, ft.keypoint_lr
        ft_cfg.train.detector.epochs, ft_cfg.train.detector.lr = ft.detector_epochs, ft.detector_lr
        steps.append((ft.train_scenes, ft_cfg, out / f"run_ft{i}"))
    # A finished later network (one this machine trained, or a `binsight keep` copy restored into its run
    # folder) makes the steps before it unneeded: the recipe goes on from the last finished one.
    first = max((i for i, (_, _, r) in enumerate(steps) if _finished(r)), default=0)
    train_cfg = cfg.model_copy(deep=True)
    if first == 0:
        t = time.time()
        train_cfg.generate.scenes = steps[0][0]
        generate(train_cfg, data, "train_pbr")
        times["generate train_pbr"] = time.time() - t
    t = time.time()
    test_cfg = cfg.model_copy(deep=True)
    test_cfg.generate.scenes = cfg.demo.test_scenes
    generate(test_cfg, data, "test", preview=True)
    times["generate test"] = time.time() - t
    for i in range(first, len(steps)):
        scenes, step_cfg, run = steps[i]
        if i > first:
            t = time.time()
            train_cfg.generate.scenes = scenes
            generate(train_cfg, data, "train_pbr")
            times[f"generate train_pbr to {scenes}"] = time.time() - t
        t = time.time()
        _train_once(data, run, step_cfg, steps[i - 1][2] if i else None)
        times[f"fine-tune {i} + export" if i else "train + export"] = time.time() - t
    t = time.time()
    from binsight.validate.run import validate

    log(f"validating {run}")
    summary = validate(cfg, data, run, report, split="test", baselines=True)
    times["validate"] = time.time() - t
    log("time per step: " + ", ".join(f"{k} {v / 60:.1f} min" for k, v in times.items())
        + f"; total {sum(times.values()) / 60:.1f} min")
    summary["demo_seconds"] = times
    return summary
