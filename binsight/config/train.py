"""Config sections of the trainer (`train:` in the YAML presets)."""

from __future__ import annotations

from typing import Literal

from pydantic import Field, model_validator

from binsight.config.base import Section


class DataConfig(Section):
    """Which instances become crops, and how crops are cut."""

    obj_id: int = Field(0, ge=0)  # 0 = the only object in models_info.json (an error when there are several)
    min_visib_fract: float = Field(0.3, ge=0.0, le=1.0)
    min_px_visib: int = Field(64, ge=1)
    val_fraction: float = Field(0.15, ge=0.0, lt=1.0)  # of the scenes (split by scene, never by image)
    crop_size: int = Field(128, ge=32, le=256, multiple_of=32)
    crop_pad: float = Field(0.15, ge=0.0, le=1.0)  # crop side = max(w, h) of bbox_visib * (1 + pad)
    scale_jitter: float = Field(0.15, ge=0.0, le=0.5)  # side *= U(1 - j, 1 + j)
    shift_jitter: float = Field(0.1, ge=0.0, le=0.3)  # centre += U(-j, j) * side
    # Depth channel = (z - median valid z of the crop) / depth_norm_mm, 0 where invalid.
    depth_norm_mm: float = Field(100.0, gt=0.0, le=2000.0)
    # Per-instance patches are cached in memory, downscaled so their side is at most this.
    cache_max_side: int = Field(192, ge=64, le=1024)
    max_instances: int = Field(0, ge=0)  # 0 = all; otherwise the first N (in scene/image order)
    # Each training crop of a part standing on edge (binsight/cad/rest.py) is drawn this many times per epoch
    # (each draw its own jitter): on edge the sensor's depth is mostly mirrored pattern, and those parts
    # carry the validation's misses. 1 = every crop once.
    on_edge_repeat: int = Field(1, ge=1, le=8)
    heatmap_sigma_px: float = Field(2.0, gt=0.0, le=16.0)
    det_width: int = Field(320, ge=64, le=1280, multiple_of=32)  # detector input (letterboxed full image)
    det_height: int = Field(256, ge=64, le=1280, multiple_of=32)
    det_min_visib_fract: float = Field(0.1, ge=0.0, le=1.0)


class AugmentConfig(Section):
    """Domain randomisation of crops and detector images (train split only)."""

    enabled: bool = True
    brightness: float = Field(0.3, ge=0.0, le=1.0)  # gain U(1 - b, 1 + b)
    contrast: float = Field(0.3, ge=0.0, le=1.0)
    saturation: float = Field(0.3, ge=0.0, le=1.0)
    channel_gain: float = Field(0.1, ge=0.0, le=0.5)  # per-channel colour cast
    blur_prob: float = Field(0.2, ge=0.0, le=1.0)
    blur_sigma_max: float = Field(1.5, ge=0.1, le=5.0)
    noise_std: float = Field(0.03, ge=0.0, le=0.3)  # on RGB in [0, 1]
    depth_dropout_prob: float = Field(0.5, ge=0.0, le=1.0)  # chance of random hole blobs
    depth_dropout_fract: float = Field(0.1, ge=0.0, le=0.8)  # up to this fraction of pixels
    depth_noise_mm: float = Field(1.0, ge=0.0, le=20.0)
    cutout_prob: float = Field(0.3, ge=0.0, le=1.0)
    cutout_max_fract: float = Field(0.3, ge=0.0, le=0.6)  # side of the occluder relative to the crop
    flip_prob: float = Field(0.5, ge=0.0, le=1.0)  # detector images: each of a left-right and an up-down flip


class NetConfig(Section):
    width: float = Field(0.5, ge=0.125, le=2.0)  # keypoint net width multiplier (1.0 = ResNet18 channels)
    # Channels of an extra full-resolution decoder stage (raw input as skip); 0 = heads at half resolution,
    # bilinearly upsampled to the crop: same overfit accuracy, 1.3x faster training, 1.6x faster ONNX here.
    full_res_channels: int = Field(0, ge=0, le=256)
    det_width: float = Field(0.25, ge=0.125, le=2.0)


class LossConfig(Section):
    mask: float = Field(1.0, ge=0.0)
    mask_dice: float = Field(0.5, ge=0.0)
    votes: float = Field(3.0, ge=0.0)
    vote_depth: float = Field(1.0, ge=0.0)
    heatmap: float = Field(1.0, ge=0.0)
    vote_scale_px: float = Field(8.0, gt=0.0)  # the net predicts offset / scale (well-conditioned targets)
    vote_depth_scale_mm: float = Field(20.0, gt=0.0)
    det_heatmap: float = Field(1.0, ge=0.0)
    det_size: float = Field(0.1, ge=0.0)
    det_offset: float = Field(1.0, ge=0.0)


class StageConfig(Section):
    """One network's optimisation (the keypoint net, then the detector)."""

    epochs: int = Field(30, ge=0, le=10_000)
    batch_size: int = Field(16, ge=1, le=1024)
    lr: float = Field(2e-3, gt=0.0, le=1.0)
    weight_decay: float = Field(1e-4, ge=0.0, le=1.0)
    warmup_steps: int = Field(100, ge=0)
    schedule: Literal["cosine", "constant"] = "cosine"
    min_lr_fract: float = Field(0.05, ge=0.0, le=1.0)


class TrainConfig(Section):
    """Training of the detector and the keypoint network (`binsight train`)."""

    seed: int = Field(0, ge=0)
    device: Literal["auto", "cpu", "cuda"] = "auto"
    precision: Literal["auto", "bf16", "fp32"] = "auto"  # auto = bf16 where the CPU/GPU supports it
    channels_last: bool = True
    num_threads: int = Field(0, ge=0, le=256)  # 0 = all cores
    checkpoint_every: int = Field(200, ge=1)  # steps
    progress: bool = True
    data: DataConfig = DataConfig()
    augment: AugmentConfig = AugmentConfig()
    net: NetConfig = NetConfig()
    loss: LossConfig = LossConfig()
    keypoints: StageConfig = StageConfig()
    detector: StageConfig = StageConfig(epochs=30, batch_size=8, lr=2e-3)
    val_every: int = Field(1, ge=1)  # epochs between validations (the last epoch is always validated)
    opset: int = Field(18, ge=17, le=23)  # 18 is the dynamo exporter's lowest native opset
    mask_threshold: float = Field(0.5, gt=0.0, lt=1.0)  # inference: pixels that cast keypoint candidates
    det_threshold: float = Field(0.3, gt=0.0, lt=1.0)  # inference: detector centre score
    det_max_detections: int = Field(50, ge=1, le=1000)

    @model_validator(mode="after")
    def _some_training(self) -> TrainConfig:
        if self.keypoints.epochs == 0 and self.detector.epochs == 0:
            raise ValueError("keypoints.epochs and detector.epochs are both 0: nothing to train")
        return self
