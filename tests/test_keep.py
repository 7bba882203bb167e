"""`binsight keep`: a finished run's weights without the optimiser's state still export and still start a
fine-tune; an unfinished run, or a folder that already holds a checkpoint, is refused by name."""

from __future__ import annotations

import json
import signal

import pytest
import torch
from synthetic_bop import make_dataset
from trainer_helpers import quiet, tiny_config

from binsight.cli.main import main
from binsight.infer.export import export_run
from binsight.io.errors import BinsightError
from binsight.train.keep import RESUME_ONLY, keep_run
from binsight.train.train import CHECKPOINT, TrainingInterrupted, load_checkpoint, train


@pytest.fixture(scope="module")
def first(tmp_path_factory):
    root = tmp_path_factory.mktemp("keep")
    data = make_dataset(root / "data", n_scenes=2, n_views=2, size=(160, 128))
    train(data, root / "first", tiny_config(), log=quiet)
    return data, root / "first"


def test_kept_run_drops_the_resume_state_and_keeps_the_weights(first, tmp_path):
    _, run = first
    assert main(["keep", "--run", str(run), "--out", str(tmp_path / "kept")]) == 0
    src, kept = load_checkpoint(run), load_checkpoint(tmp_path / "kept")
    assert not set(RESUME_ONLY) & set(kept) and set(RESUME_ONLY) <= set(src)
    assert kept["kept"]["weights_dtype"] == "float32"
    for net, weights in src["models"].items():
        for name, t in weights.items():
            assert torch.equal(t, kept["models"][net][name]), f"{net}.{name} changed"
    assert (tmp_path / "kept" / CHECKPOINT).stat().st_size < (run / CHECKPOINT).stat().st_size


def test_half_kept_run_exports_and_starts_a_fine_tune(first, tmp_path):
    data, run = first
    info = keep_run(run, tmp_path / "half", half=True)
    assert info["weights_dtype"] == "float16"
    kept = load_checkpoint(tmp_path / "half")
    w = kept["models"]["keypoints"]
    assert all(t.dtype == torch.float16 for t in w.values() if t.is_floating_point())
    assert any(not t.is_floating_point() for t in w.values())  # BatchNorm's counters stay integers

    card = export_run(tmp_path / "half", log=quiet)
    assert card["training"]["kept"]["checkpoint_sha256"] == info["checkpoint_sha256"]
    assert (tmp_path / "half" / "keypoints.onnx").is_file() and (tmp_path / "half" / "detector.onnx").is_file()
    on_disk = json.loads((tmp_path / "half" / "model_card.json").read_text())
    assert on_disk["training"]["kept"]["weights_dtype"] == "float16"

    tuned = train(data, tmp_path / "tuned", tiny_config("train.detector.epochs=0"), init=tmp_path / "half", log=quiet)
    assert tuned["init"]["global_step"] == load_checkpoint(run)["global_step"]
    # The 0-epoch detector stage keeps the kept weights, back in float32 and equal up to the rounding.
    got = load_checkpoint(tmp_path / "tuned")["models"]["detector"]
    for name, t in load_checkpoint(run)["models"]["detector"].items():
        if t.is_floating_point():
            assert got[name].dtype == torch.float32
            torch.testing.assert_close(got[name], t.half().float(), rtol=0, atol=0)


def test_keep_refuses_an_unfinished_run_and_an_occupied_folder(first, tmp_path, capsys):
    data, run = first

    def interrupt(stage: str, step: int) -> None:
        if step == 1:
            signal.raise_signal(signal.SIGINT)

    with pytest.raises(TrainingInterrupted):
        train(data, tmp_path / "cut", tiny_config(), on_step=interrupt, log=quiet)
    assert main(["keep", "--run", str(tmp_path / "cut"), "--out", str(tmp_path / "k")]) == 2
    err = capsys.readouterr().err
    assert "finished" in err and str(tmp_path / "cut" / CHECKPOINT) in err
    assert not (tmp_path / "k").exists()

    keep_run(run, tmp_path / "k2")
    with pytest.raises(BinsightError, match="already holds a checkpoint"):
        keep_run(run, tmp_path / "k2")
