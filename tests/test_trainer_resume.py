"""An interrupted run resumed with --resume ends with exactly the weights of an uninterrupted run."""

from __future__ import annotations

import os
import signal

import pytest
import torch
from synthetic_bop import make_dataset
from trainer_helpers import quiet, tiny_config

from generator.errors import BinsightError
from trainer.train import TrainingInterrupted, load_checkpoint, train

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
