"""The recipe of `fit` and `demo`: a first network, then fine-tunes on a growing training set, each step
resumable (a finished run is left alone, a cut one resumed, a missing one started from the last)."""

from __future__ import annotations

import pytest
import torch

from binsight.cli import recipe
from binsight.config.schema import load_config
from binsight.io.errors import BinsightError


@pytest.fixture
def calls(monkeypatch):
    seen: list[tuple] = []
    import binsight.infer.export
    import binsight.train.train

    monkeypatch.setattr(binsight.train.train, "train", lambda data, run, cfg, resume=False, init=None:
                        seen.append(("train", run.name, resume, init and init.name)))
    monkeypatch.setattr(binsight.infer.export, "export_run", lambda run: seen.append(("export", run.name)))
    return seen


def _checkpoint(run, finished: bool, card: bool) -> None:
    run.mkdir(parents=True)
    torch.save({"finished": finished}, run / "checkpoint.pt")
    if card:
        (run / "model_card.json").write_text("{}")


def test_each_recipe_step_starts_resumes_exports_or_leaves_its_run_as_it_stands(tmp_path, calls):
    cfg = load_config(None)
    _checkpoint(tmp_path / "done", finished=True, card=True)
    _checkpoint(tmp_path / "cut", finished=False, card=False)
    _checkpoint(tmp_path / "unexported", finished=True, card=False)
    for name in ("done", "cut", "unexported", "new"):
        recipe._train_once(tmp_path, tmp_path / name, cfg, tmp_path / "done")
    assert calls == [("train", "cut", True, None), ("export", "cut"), ("export", "unexported"),
                     ("train", "new", False, "done"), ("export", "new")]


def test_a_fine_tune_on_fewer_scenes_than_the_run_before_is_refused_naming_the_field():
    with pytest.raises(BinsightError) as e:
        load_config(None, ["recipe.train_scenes=28", "recipe.fine_tunes=[{train_scenes: 20, keypoint_epochs: 2}]"])
    assert "recipe" in str(e.value) and "must not shrink" in str(e.value)
    with pytest.raises(BinsightError) as e:
        load_config(None, ["recipe.fine_tunes=[{train_scenes: 40}]"])
    assert "recipe.fine_tunes.0.keypoint_epochs" in str(e.value)


@pytest.fixture
def generated(calls, monkeypatch) -> list[tuple[str, int]]:
    """The recipe with generation, validation and the budget stubbed: the (split, scenes) generated."""
    out: list[tuple[str, int]] = []
    monkeypatch.setattr(recipe, "generate", lambda cfg, data, split, preview=False:
                        out.append((split, cfg.generate.scenes)))
    import binsight.validate.run

    monkeypatch.setattr(binsight.validate.run, "validate", lambda cfg, data, run, report, split, baselines:
                        calls.append(("validate", run.name)) or {})
    monkeypatch.setattr(recipe, "_print_budget", lambda cfg, data, log: None)
    return out


def test_a_finished_later_network_skips_the_steps_before_it(tmp_path, calls, generated):
    # As when run_ft1 is a `binsight keep` copy restored on a fresh machine: the first network is not
    # trained again, and only the scenes the next fine-tune needs are generated.
    cfg = load_config(None, ["recipe.train_scenes=4", "recipe.test_scenes=2",
                             "recipe.fine_tunes=[{train_scenes: 6, keypoint_epochs: 1},"
                             " {train_scenes: 8, keypoint_epochs: 1}]"])
    _checkpoint(tmp_path / "run_ft1", finished=True, card=False)
    recipe.run_recipe(cfg, tmp_path, log=lambda *_: None)
    assert generated == [("test", 2), ("train_pbr", 8)]
    assert calls == [("export", "run_ft1"), ("train", "run_ft2", False, "run_ft1"), ("export", "run_ft2"),
                     ("validate", "run_ft2")]


def test_a_restored_first_network_is_only_exported_and_tested(tmp_path, calls, generated):
    # bench_parts on a fresh machine: a part's kept network restored into OUT/run; no training scenes.
    cfg = load_config(None, ["recipe.train_scenes=4", "recipe.test_scenes=2"])
    _checkpoint(tmp_path / "run", finished=True, card=False)
    recipe.run_recipe(cfg, tmp_path, log=lambda *_: None)
    assert generated == [("test", 2)]
    assert calls == [("export", "run"), ("validate", "run")]


def test_the_budget_counts_each_scene_once_and_training_by_its_steps():
    cfg = load_config(None, ["recipe.train_scenes=10", "recipe.test_scenes=2", "generate.parts.count=[10, 10]",
                             "generate.view_plan.views=4", "train.data.val_fraction=0.1",
                             "train.keypoints.steps=1000", "train.keypoints.batch_size=8",
                             "train.detector.epochs=2", "train.detector.batch_size=4",
                             "recipe.fine_tunes=[{train_scenes: 20, keypoint_epochs: 1, detector_epochs: 0}]"])
    rows = dict(recipe.budget(cfg, scene_s=60.0, step_s={"keypoints": 0.5, "detector": 1.0}, done=4))
    assert rows["generate test"] == 120.0
    assert rows["generate 10 training scenes"] == 6 * 60.0  # 4 already there
    assert rows["generate 20 training scenes"] == 10 * 60.0
    # 10 scenes x 4 views x 0.9 train x 10 parts x 0.8 visible = 288 crops: 36 steps per epoch, 28 epochs
    # reach the 1000-step budget; the detector: 36 images, 9 steps per epoch, 2 epochs.
    assert rows["train"] == pytest.approx(28 * 36 * 0.5 + 2 * 9 * 1.0)
    # The fine-tune trains by epochs: 72 keypoint steps on 20 scenes, and keeps its detector.
    assert rows["fine-tune 1"] == pytest.approx(72 * 0.5)


def test_a_step_budget_sets_the_fewest_epochs_that_reach_it_and_fine_tunes_train_by_epochs(tmp_path):
    from binsight.train.train import stage_epochs

    cfg = load_config(None, ["train.keypoints.steps=1000", "train.keypoints.epochs=3",
                             "recipe.fine_tunes=[{train_scenes: 20, keypoint_epochs: 2}]"])
    assert stage_epochs(cfg.train.keypoints, 36) == 28
    assert stage_epochs(cfg.train.keypoints, 5000) == 1
    ft = recipe.recipe_steps(cfg, tmp_path)[1].cfg.train.keypoints
    assert stage_epochs(ft, 36) == 2


def test_fit_refuses_a_missing_part_or_a_sensor_too_short_for_it_before_rendering(tmp_path):
    import subprocess
    import sys

    base = [sys.executable, "-m", "binsight.cli.main", "fit"]
    r = subprocess.run([*base, "/nonexistent/part.stl", "--out", str(tmp_path / "a")], capture_output=True, text=True)
    assert r.returncode == 2 and "part.stl" in r.stderr and "not found" in r.stderr and "Traceback" not in r.stderr
    assert not (tmp_path / "a" / "data" / "test").exists()
    short = "generate.stereo.depth_range_mm=[450, 500]"
    r = subprocess.run([*base, "nut", "--out", str(tmp_path / "b"), "--set", short], capture_output=True, text=True)
    assert r.returncode == 2 and "generate.stereo.depth_range_mm" in r.stderr and "Traceback" not in r.stderr
    assert not (tmp_path / "b" / "data" / "test").exists()


def test_a_large_part_gets_enough_test_scenes_for_the_configured_number_of_parts():
    # A 300 mm tube fits a bin 2-3 times: 40 parts need 16 scenes; a pile of nuts keeps the 3 given.
    cfg = load_config(None, ["recipe.test_scenes=3", "recipe.test_objects=40"])
    assert recipe.test_scenes(cfg, 303.8) == 16
    assert recipe.test_scenes(cfg, 15.0) == 3
    assert recipe.test_scenes(load_config(None, ["recipe.test_scenes=3"]), 303.8) == 3
