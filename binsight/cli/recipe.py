"""The recipe of `binsight fit` and `binsight demo`: a part's whole job in resumable steps: generate a
training set and a test set, train, export, (fine-tune on more scenes,) validate with the baselines.
It prints its time budget before the first render and its table at the end."""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from pathlib import Path

from binsight.config.schema import Config
from binsight.render.generate import generate
from binsight.scene.sizing import sized

# Validation of every method, per object and view, on the reference 2-core EPYC (the demo's bracket and
# gear, 3.9-4.1 min for 152 and 144 object-views); it depends on the scene, so it is not measured here.
VALIDATE_S_PER_OBJECT_VIEW = 1.6
TIMED_STEPS = 3  # training steps timed per network for the budget, after one warm-up step
VISIBLE_FRACTION = 0.8  # of the dropped parts, those that become training crops (the bracket's scenes)


@dataclass(frozen=True)
class Step:
    """One training of the recipe: on this many scenes, into this run folder."""

    train_scenes: int
    cfg: Config
    run: Path


def recipe_steps(cfg: Config, out: Path) -> list[Step]:
    """The first training and its fine-tunes, each one's run the next one's init."""
    steps = [Step(cfg.recipe.train_scenes, cfg, out / "run")]
    for i, ft in enumerate(cfg.recipe.fine_tunes, 1):
        ft_cfg = cfg.model_copy(deep=True)
        for stage, epochs, lr in ((ft_cfg.train.keypoints, ft.keypoint_epochs, ft.keypoint_lr),
                                  (ft_cfg.train.detector, ft.detector_epochs, ft.detector_lr)):
            stage.epochs, stage.lr, stage.steps = epochs, lr, 0
        steps.append(Step(ft.train_scenes, ft_cfg, out / f"run_ft{i}"))
    return steps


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


def seconds_per_step(cfg: Config, n_keypoints: int) -> dict[str, float]:
    """Measured seconds per training step of each network, on random inputs of the config's shapes."""
    import torch

    from binsight.train.train import build_models, pick_device, pick_precision

    tc = cfg.train
    device = pick_device(tc)
    dtype = pick_precision(tc, device)
    shapes = {"keypoints": (tc.keypoints.batch_size, 5, tc.data.crop_size, tc.data.crop_size),
              "detector": (tc.detector.batch_size, 5, tc.data.det_height, tc.data.det_width)}
    out = {}
    for name, model in build_models(tc, n_keypoints).items():
        model.to(device).train()
        opt = torch.optim.AdamW(model.parameters(), lr=1e-4)
        x = torch.randn(shapes[name], device=device)
        for i in range(TIMED_STEPS + 1):
            if i == 1:  # the first step warms up the kernels
                t = time.perf_counter()
            with torch.autocast(device.type, dtype=dtype or torch.float32, enabled=dtype is not None):
                loss = sum(y.float().mean() for y in model(x))
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
        out[name] = (time.perf_counter() - t) / TIMED_STEPS
    return out


def budget(cfg: Config, scene_s: float, step_s: dict[str, float], done: int) -> list[tuple[str, float]]:
    """Seconds per step of the recipe from the measured seconds per scene and per training step;
    `done`: training scenes already there."""
    g, dc = cfg.generate, cfg.train.data
    count = sum(g.parts.count) / 2
    views = g.view_plan.views
    rows = [("generate test", cfg.recipe.test_scenes * scene_s)]
    have = done
    for i, st in enumerate(recipe_steps(cfg, Path("."))):
        rows.append((f"generate {st.train_scenes} training scenes", max(0, st.train_scenes - have) * scene_s))
        have = max(have, st.train_scenes)
        train_s = 0.0
        for name in ("keypoints", "detector"):
            sc = getattr(st.cfg.train, name)
            items = st.train_scenes * views * (1 - dc.val_fraction) * (count * VISIBLE_FRACTION
                                                                     if name == "keypoints" else 1)
            per_epoch = max(1, int(items) // sc.batch_size)
            n = sc.steps or per_epoch * sc.epochs
            train_s += math.ceil(n / per_epoch) * per_epoch * step_s[name] if sc.epochs else 0.0
        rows.append((f"fine-tune {i}" if i else "train", train_s))
    objects = cfg.recipe.test_scenes * count * VISIBLE_FRACTION
    rows.append(("validate (reference rate)", objects * views * VALIDATE_S_PER_OBJECT_VIEW))
    return rows


def test_scenes(cfg: Config, diameter_mm: float) -> int:
    """The recipe's test scenes, more of them where few parts of this diameter fit a bin (recipe.test_objects)."""
    count = sum(sized(cfg.generate, diameter_mm).parts.count) / 2
    return max(cfg.recipe.test_scenes, math.ceil(cfg.recipe.test_objects / count))


def _with_test_scenes(cfg: Config, data: Path) -> Config:
    """A copy of `cfg` with recipe.test_scenes for its part (intake has written data/models)."""
    out = cfg.model_copy(deep=True)
    if not cfg.recipe.test_objects:
        return out
    from binsight.train.dataset import load_object

    out.recipe.test_scenes = test_scenes(cfg, load_object(data, 1).diameter)
    return out


def _print_budget(cfg: Config, data: Path, log) -> None:
    """Renders the first test scene (timed), times the training steps, and prints the budget."""
    from binsight.train.dataset import load_object

    first = _test_config(cfg)
    first.generate.scenes = 1
    rep = generate(first, data, "test")[0]
    scene_s = _recorded_seconds(data) if rep.status == "skipped" else rep.seconds
    obj = load_object(data, 1)
    sized_cfg = _with_test_scenes(cfg, data)
    sized_cfg.generate = sized(cfg.generate, obj.diameter)
    rows = budget(sized_cfg, scene_s, seconds_per_step(cfg, len(obj.keypoints)), _training_scenes(data))
    log(f"time budget on this machine ({scene_s:.0f} s per scene and the training steps measured):")
    for name, s in rows:
        log(f"  {name:<34}{s / 60:7.1f} min")
    log(f"  {'total':<34}{sum(s for _, s in rows) / 60:7.1f} min")


def _test_config(cfg: Config) -> Config:
    out = cfg.model_copy(deep=True)
    out.generate.scenes = cfg.recipe.test_scenes
    if cfg.recipe.test_seed is not None:
        out.generate.seed = cfg.recipe.test_seed
    return out


def _recorded_seconds(data: Path) -> float:
    import json

    meta = json.loads((data / "test" / "000000" / "scene_meta.json").read_text())
    return float(sum(meta["stats"]["stage_seconds"].values()))


def _training_scenes(data: Path) -> int:
    split = data / "train_pbr"
    return sum(1 for p in split.iterdir() if p.is_dir() and p.name.isdigit()) if split.is_dir() else 0


def run_recipe(cfg: Config, out: str | Path, log=print) -> dict:
    """The recipe into OUT/data, OUT/run (OUT/run_ft1, ...) and OUT/report; the validation summary."""
    out = Path(out)
    data, report = out / "data", out / "report"
    times: dict[str, float] = {}
    steps = recipe_steps(cfg, out)
    _print_budget(cfg, data, log)
    cfg = _with_test_scenes(cfg, data)
    # A finished later network (one this machine trained, or a `binsight keep` copy restored into its run
    # folder) makes the steps before it unneeded: the recipe goes on from the last finished one.
    last = max((i for i, st in enumerate(steps) if _finished(st.run)), default=None)
    first = last or 0
    train_cfg = cfg.model_copy(deep=True)
    if last is None:
        t = time.time()
        train_cfg.generate.scenes = steps[0].train_scenes
        generate(train_cfg, data, "train_pbr")
        times["generate train_pbr"] = time.time() - t
    t = time.time()
    test_cfg = _test_config(cfg)
    generate(test_cfg, data, "test", preview=True)
    times["generate test"] = time.time() - t
    for i in range(first, len(steps)):
        st = steps[i]
        if i > first:
            t = time.time()
            train_cfg.generate.scenes = st.train_scenes
            generate(train_cfg, data, "train_pbr")
            times[f"generate train_pbr to {st.train_scenes}"] = time.time() - t
        t = time.time()
        _train_once(data, st.run, st.cfg, steps[i - 1].run if i else None)
        times[f"fine-tune {i} + export" if i else "train + export"] = time.time() - t
    t = time.time()
    from binsight.validate.run import validate

    log(f"validating {steps[-1].run}")
    summary = validate(cfg, data, steps[-1].run, report, split="test", baselines=True)
    times["validate"] = time.time() - t
    log("time per step: " + ", ".join(f"{k} {v / 60:.1f} min" for k, v in times.items())
        + f"; total {sum(times.values()) / 60:.1f} min")
    summary["recipe_seconds"] = times
    return summary
