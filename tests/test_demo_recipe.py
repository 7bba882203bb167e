"""The demo's training recipe: a first network, then fine-tunes on a growing training set, each step
resumable (a finished run is left alone, a cut one resumed, a missing one started from the last)."""

from __future__ import annotations

import pytest
import torch

from binsight.cli import demo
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
        demo._train_once(tmp_path, tmp_path / name, cfg, tmp_path / "done")
    assert calls == [("train", "cut", True, None), ("export", "cut"), ("export", "unexported"),
                     ("train", "new", False, "done"), ("export", "new")]


def test_a_fine_tune_on_fewer_scenes_than_the_run_before_is_refused_naming_the_field():
    with pytest.raises(BinsightError) as e:
        load_config(None, ["demo.train_scenes=28", "demo.fine_tunes=[{train_scenes: 20, keypoint_epochs: 2}]"])
    assert "demo" in str(e.value) and "must not shrink" in str(e.value)
    with pytest.raises(BinsightError) as e:
        load_config(None, ["demo.fine_tunes=[{train_scenes: 40}]"])
    assert "demo.fine_tunes.0.keypoint_epochs" in str(e.value)


def test_a_finished_later_network_skips_the_steps_before_it(tmp_path, calls, monkeypatch):
    # As when run_ft1 is a `binsight keep` copy restored on a fresh machine: the first network is not
    # trained again, and only the scenes the next fine-tune needs are generated.
    generated: list[tuple[str, int]] = []
    monkeypatch.setattr(demo, "generate", lambda cfg, data, split, preview=False:
                        generated.append((split, cfg.generate.scenes)))
    import binsight.validate.run

    monkeypatch.setattr(binsight.validate.run, "validate", lambda cfg, data, run, report, split, baselines:
                        calls.append(("validate", run.name)) or {})
    cfg = load_config(None, ["demo.train_scenes=4", "demo.test_scenes=2",
                             "demo.fine_tunes=[{train_scenes: 6, keypoint_epochs: 1},"
                             " {train_scenes: 8, keypoint_epochs: 1}]"])
    _checkpoint(tmp_path / "run_ft1", finished=True, card=False)
    demo.run_demo(cfg, tmp_path, log=lambda *_: None)
    assert generated == [("test", 2), ("train_pbr", 8)]
    assert calls == [("export", "run_ft1"), ("train", "run_ft2", False, "run_ft1"), ("export", "run_ft2"),
                     ("validate", "run_ft2")]
