"""An interrupted run resumed with --resume ends with exactly the weights of an uninterrupted run."""

from __future__ import annotations

import json
import os
import shutil
import signal

import pytest
import torch
from synthetic_bop import make_dataset
from trainer_helpers import quiet, tiny_config

from binsight.infer.export import export_run
from binsight.io.errors import BinsightError
from binsight.train import dataset as ds
from binsight.train.train import TrainingInterrupted, load_checkpoint, train

SETS = ("train.keypoints.epochs=2", "train.detector.epochs=2", "train.checkpoint_every=3")


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    return make_dataset(tmp_path_factory.mktemp("resume") / "data", n_scenes=2, n_views=2, size=(160, 128))


def _weights(run):
    return load_checkpoint(run)["models"]


def test_resume_after_sigint_gives_the_same_weights_as_an_uninterrupted_run(data, tmp_path):
    full = train(data, tmp_path / "full", tiny_config(*SETS), log=quiet)
    steps = full["global_step"]
    assert steps >= 6

    def interrupt(stage: str, step: int) -> None:
        if step == 4:  # mid-epoch in the keypoint stage: the handler only sets a flag
            os.kill(os.getpid(), signal.SIGINT)

    with pytest.raises(TrainingInterrupted):
        train(data, tmp_path / "cut", tiny_config(*SETS), on_step=interrupt, log=quiet)
    cut = load_checkpoint(tmp_path / "cut")
    assert (cut["global_step"], cut["finished"]) == (4, False)

    resumed = train(data, tmp_path / "cut", None, resume=True, log=quiet)
    assert resumed["global_step"] == steps and resumed["finished"]
    a, b = _weights(tmp_path / "full"), _weights(tmp_path / "cut")
    for net in ("keypoints", "detector"):
        for name, t in a[net].items():
            assert torch.equal(t, b[net][name]), f"{net}.{name} differs after resume"
    export_run(tmp_path / "cut", log=quiet)
    assert (tmp_path / "cut" / "keypoints.onnx").is_file()


def test_a_run_with_a_checkpoint_is_not_overwritten_without_resume(data, tmp_path):
    train(data, tmp_path / "run", tiny_config("train.detector.epochs=0"), log=quiet)
    with pytest.raises(BinsightError, match="--resume"):
        train(data, tmp_path / "run", tiny_config("train.detector.epochs=0"), log=quiet)


def test_resume_refuses_a_different_config_naming_the_key(data, tmp_path):
    train(data, tmp_path / "run", tiny_config("train.detector.epochs=0"), log=quiet)
    with pytest.raises(BinsightError, match=r"train\.keypoints\.lr"):
        train(
            data,
            tmp_path / "run",
            tiny_config("train.detector.epochs=0", "train.keypoints.lr=0.1"),
            resume=True,
            log=quiet,
        )


def test_init_starts_a_new_run_from_another_runs_weights(data, tmp_path):
    first = train(data, tmp_path / "first", tiny_config("train.detector.epochs=1"), log=quiet)
    # Fine-tune only the keypoint net: the detector stage is skipped and keeps the first run's weights.
    tuned = train(
        data, tmp_path / "tuned", tiny_config("train.detector.epochs=0"), init=tmp_path / "first", log=quiet
    )
    assert tuned["init"]["run"] == str((tmp_path / "first").resolve())
    assert tuned["init"]["global_step"] == first["global_step"]
    a, b = _weights(tmp_path / "first"), _weights(tmp_path / "tuned")
    for name, t in a["detector"].items():
        assert torch.equal(t, b["detector"][name]), f"detector.{name} changed though its stage had 0 epochs"
    assert any(not torch.equal(t, b["keypoints"][n]) for n, t in a["keypoints"].items())
    # A fresh run from the same seed differs from the fine-tuned one: the init weights were used.
    fresh = train(data, tmp_path / "fresh", tiny_config("train.detector.epochs=0"), log=quiet)
    c = _weights(tmp_path / "fresh")
    assert fresh["global_step"] == tuned["global_step"]
    assert any(not torch.equal(t, c["keypoints"][n]) for n, t in b["keypoints"].items())
    card = export_run(tmp_path / "tuned", log=quiet)
    assert card["training"]["init"]["run"] == tuned["init"]["run"]
    assert card["metrics"]["detector"]["from_init"] and "from_init" not in card["metrics"]["keypoints"]


def test_init_refuses_another_network_and_resume(data, tmp_path):
    train(data, tmp_path / "first", tiny_config("train.detector.epochs=0"), log=quiet)
    with pytest.raises(BinsightError, match=r"train\.net\.width"):
        train(
            data,
            tmp_path / "wide",
            tiny_config("train.detector.epochs=0", "train.net.width=0.25"),
            init=tmp_path / "first",
            log=quiet,
        )
    assert not (tmp_path / "wide" / "checkpoint.pt").exists()
    with pytest.raises(BinsightError, match="--init"):
        train(data, tmp_path / "first", None, resume=True, init=tmp_path / "first", log=quiet)
    with pytest.raises(BinsightError, match="no checkpoint"):
        train(data, tmp_path / "none", tiny_config("train.detector.epochs=0"), init=tmp_path / "missing", log=quiet)


def test_dataset_hash_ignores_test_splits_and_dataset_info_but_not_training_annotations(data, tmp_path):
    root = tmp_path / "data"
    shutil.copytree(data, root)
    before = ds.dataset_hash(root)
    # What a later `generate --split test` or a changed validation setting writes: not training input.
    (root / "dataset_info.json").write_text(json.dumps({"config": {"validate": {"depth_refine": {"iterations": 10}}}}))
    (root / "test" / "000000").mkdir(parents=True)
    (root / "test" / "000000" / "scene_gt.json").write_text("{}")
    assert ds.dataset_hash(root) == before
    gt = next((root / "train_pbr").glob("*/scene_gt.json"))
    gt.write_text(gt.read_text().replace("1", "2", 1))
    assert ds.dataset_hash(root) != before
