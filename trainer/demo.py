"""`binsight demo`: the whole job on an embedded part, end to end, in resumable steps:
generate a training set and a test set, train, export, validate with the baselines."""

from __future__ import annotations

import time
from pathlib import Path

from generator.config import Config
from generator.generate import generate


def run_demo(cfg: Config, out: str | Path, log=print) -> dict:
    out = Path(out)
    data, run, report = out / "data", out / "run", out / "report"
    times: dict[str, float] = {}
    t = time.time()
    train_cfg = cfg.model_copy(deep=True)
    train_cfg.generate.scenes = cfg.demo.train_scenes
    generate(train_cfg, data, "train_pbr")
    times["generate train_pbr"] = time.time() - t
    t = time.time()
    test_cfg = cfg.model_copy(deep=True)
    test_cfg.generate.scenes = cfg.demo.test_scenes
    generate(test_cfg, data, "test", preview=True)
    times["generate test"] = time.time() - t
    t = time.time()
    from trainer.train import train

    # A killed demo picks its training up where the last checkpoint left it.
    train(data, run, cfg, resume=(run / "checkpoint.pt").exists())
    times["train + export"] = time.time() - t
    t = time.time()
    from trainer.validate import validate

    summary = validate(cfg, data, run, report, split="test", baselines=True)
    times["validate"] = time.time() - t
    log("time per step: " + ", ".join(f"{k} {v / 60:.1f} min" for k, v in times.items())
        + f"; total {sum(times.values()) / 60:.1f} min")
    summary["demo_seconds"] = times
    return summary
