"""Overfitting 20 crops proves that targets, losses, decoding and metrics are wired consistently."""

from __future__ import annotations

from synthetic_bop import make_dataset
from trainer_helpers import quiet, tiny_config

from binsight.train.train import train


def test_overfitting_20_crops_reaches_mask_iou_and_keypoint_error_bars(tmp_path):
    data = make_dataset(tmp_path / "data", n_scenes=3, n_views=3, size=(320, 256), distance_mm=(400, 500))
    cfg = tiny_config(
        "train.num_threads=2",
        "train.net.width=0.25",
        "train.net.full_res_channels=0",  # the default head (TINY uses the full-resolution stage)
        "train.data.crop_size=64",
        "train.augment.enabled=false",
        "train.data.max_instances=20",
        "train.data.val_fraction=0",  # validate on the 20 training crops themselves
        "train.keypoints.batch_size=20",
        "train.keypoints.epochs=300",
        "train.keypoints.lr=4e-3",
        "train.keypoints.warmup_steps=10",
        "train.val_every=1000",
        "train.detector.epochs=0",
        "train.checkpoint_every=100000",
    )
    state = train(data, tmp_path / "run", cfg, log=quiet)
    val = state["history"][-1]["val"]
    assert val["n_crops"] == 20
    assert val["mask_iou"] > 0.9, val
    assert val["kp_err_heatmap_px"] < 2.0, val
    assert val["kp_err_vote_px"] < 2.0, val
