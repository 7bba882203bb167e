"""Tiny trainer configs for the trainer tests (CPU-seconds, not accuracy)."""

from __future__ import annotations

from binsight.config.schema import Config, load_config

# Small nets, small crops, one thread, no progress bars.
TINY = [
    "train.num_threads=1",
    "train.progress=false",
    "train.net.width=0.125",
    "train.net.det_width=0.125",
    "train.net.full_res_channels=8",
    "train.data.crop_size=32",
    "train.data.det_width=160",
    "train.data.det_height=128",
    "train.keypoints.batch_size=4",
    "train.detector.batch_size=2",
    "train.keypoints.epochs=1",
    "train.detector.epochs=1",
]


def tiny_config(*sets: str) -> Config:
    return load_config(None, [*TINY, *sets])


def quiet(*_args: object) -> None:
    """A log function that prints nothing."""
