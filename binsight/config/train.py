"""Config sections of the trainer (`train:` in the YAML presets)."""

from __future__ import annotations

from typing import Literal

from pydantic import Field, model_validator

from binsight.config.base import Section


class DataConfig(Section):
    """Which instances become crops, and how crops are cut."""

    obj_id: int = Field(
        0,
        ge=0,
        description="Object trained on; 0 = the only one in models_info.json (an error when there are several).",
    )
    min_visib_fract: float = Field(
        0.3, ge=0.0, le=1.0, description="Fewest visible fraction of an instance that becomes a keypoint crop."
    )
    min_px_visib: int = Field(
        64, ge=1, description="Fewest visible pixels of an instance that becomes a keypoint crop."
    )
    val_fraction: float = Field(
        0.15,
        ge=0.0,
        lt=1.0,
        description="Fraction of the scenes held out for validation (split by scene, never by image).",
    )
    crop_size: int = Field(
        128, ge=32, le=256, multiple_of=32, description="Side of the keypoint net's input crop, in px."
    )
    crop_pad: float = Field(0.15, ge=0.0, le=1.0, description="Crop side = max(w, h) of bbox_visib * (1 + crop_pad).")
    scale_jitter: float = Field(0.15, ge=0.0, le=0.5, description="Crop side *= U(1 - j, 1 + j) in training.")
    shift_jitter: float = Field(0.1, ge=0.0, le=0.3, description="Crop centre += U(-j, j) * side in training.")
    depth_norm_mm: float = Field(
        100.0,
        gt=0.0,
        le=2000.0,
        description="Depth channel = (z - median valid z of the crop) / this, in mm; 0 where invalid.",
    )
    cache_max_side: int = Field(
        192,
        ge=64,
        le=1024,
        description="Largest side, in px, of the per-instance patches cached in memory (downscaled).",
    )
    max_instances: int = Field(
        0, ge=0, description="Instances used; 0 = all, otherwise the first N (in scene/image order)."
    )
    on_edge_repeat: int = Field(
        1, ge=1, le=8, description="Draws per epoch of each crop of a part standing on edge (the hard cases); 1 = once."
    )
    heatmap_sigma_px: float = Field(
        2.0, gt=0.0, le=16.0, description="Sigma of the keypoint heatmap targets, in crop px."
    )
    det_width: int = Field(
        320, ge=64, le=1280, multiple_of=32, description="Detector input width in px (the letterboxed full image)."
    )
    det_height: int = Field(
        256, ge=64, le=1280, multiple_of=32, description="Detector input height in px (the letterboxed full image)."
    )
    det_min_visib_fract: float = Field(
        0.1, ge=0.0, le=1.0, description="Fewest visible fraction of an instance that is a detector target."
    )


class AugmentConfig(Section):
    """Domain randomisation of crops and detector images (train split only)."""

    enabled: bool = Field(True, description="Augment the training images.")
    brightness: float = Field(0.3, ge=0.0, le=1.0, description="Brightness gain U(1 - b, 1 + b).")
    contrast: float = Field(0.3, ge=0.0, le=1.0, description="Contrast gain U(1 - c, 1 + c).")
    saturation: float = Field(0.3, ge=0.0, le=1.0, description="Saturation gain U(1 - s, 1 + s).")
    channel_gain: float = Field(0.1, ge=0.0, le=0.5, description="Per-channel gain jitter (a colour cast).")
    blur_prob: float = Field(0.2, ge=0.0, le=1.0, description="Chance of a Gaussian blur.")
    blur_sigma_max: float = Field(1.5, ge=0.1, le=5.0, description="Largest blur sigma, in px.")
    noise_std: float = Field(
        0.03, ge=0.0, le=0.3, description="Largest std of the pixel noise on RGB in [0, 1] (drawn per sample)."
    )
    depth_dropout_prob: float = Field(0.5, ge=0.0, le=1.0, description="Chance of random hole blobs in the depth.")
    depth_dropout_fract: float = Field(
        0.1, ge=0.0, le=0.8, description="Largest fraction of depth pixels the holes remove."
    )
    depth_noise_mm: float = Field(
        1.0, ge=0.0, le=20.0, description="Largest std of the noise on the valid depth, in mm (drawn per sample)."
    )
    cutout_prob: float = Field(
        0.3, ge=0.0, le=1.0, description="Chance of a random occluder (a rectangle, nearer depth or none) on the crop."
    )
    cutout_max_fract: float = Field(
        0.3, ge=0.0, le=0.6, description="Largest side of the occluder, relative to the crop."
    )
    flip_prob: float = Field(
        0.5, ge=0.0, le=1.0, description="Detector images: chance of each of a left-right and an up-down flip."
    )


class NetConfig(Section):
    """Network sizes."""

    width: float = Field(0.5, ge=0.125, le=2.0, description="Keypoint net width multiplier (1.0 = ResNet18 channels).")
    full_res_channels: int = Field(
        0,
        ge=0,
        le=256,
        description="Channels of an extra full-resolution decoder stage; 0 = heads at half resolution, faster.",
    )
    det_width: float = Field(0.25, ge=0.125, le=2.0, description="Detector width multiplier.")


class LossConfig(Section):
    """Loss weights and target scales."""

    mask: float = Field(1.0, ge=0.0, description="Weight of the mask's binary cross-entropy.")
    mask_dice: float = Field(0.5, ge=0.0, description="Weight of the mask's Dice loss.")
    votes: float = Field(3.0, ge=0.0, description="Weight of the in-image (dx, dy) keypoint votes.")
    vote_depth: float = Field(1.0, ge=0.0, description="Weight of the depth (dz) keypoint votes.")
    heatmap: float = Field(1.0, ge=0.0, description="Weight of the keypoint heatmaps' cross-entropy.")
    vote_scale_px: float = Field(
        8.0, gt=0.0, description="The net predicts vote offsets / this, in px (well-conditioned targets)."
    )
    vote_depth_scale_mm: float = Field(20.0, gt=0.0, description="The net predicts depth votes / this, in mm.")
    det_heatmap: float = Field(1.0, ge=0.0, description="Weight of the detector's centre heatmap (focal loss).")
    det_size: float = Field(0.1, ge=0.0, description="Weight of the detector's box size.")
    det_offset: float = Field(1.0, ge=0.0, description="Weight of the detector's centre offset.")


class StageConfig(Section):
    """One network's optimisation (the keypoint net, then the detector)."""

    epochs: int = Field(30, ge=0, le=10_000, description="Training epochs; 0 = skip this network.")
    steps: int = Field(
        0,
        ge=0,
        le=10_000_000,
        description="Step budget: > 0 trains the fewest epochs that reach it (the same time for a pile of "
        "small parts as for a few large ones); 0 = epochs decide.",
    )
    batch_size: int = Field(16, ge=1, le=1024, description="Samples per step.")
    lr: float = Field(2e-3, gt=0.0, le=1.0, description="Peak learning rate.")
    weight_decay: float = Field(1e-4, ge=0.0, le=1.0, description="Weight decay.")
    warmup_steps: int = Field(100, ge=0, description="Steps of linear warm-up (at most half of all steps).")
    schedule: Literal["cosine", "constant"] = Field("cosine", description="Learning-rate schedule after the warm-up.")
    min_lr_fract: float = Field(
        0.05, ge=0.0, le=1.0, description="Final learning rate of the cosine schedule, as a fraction of lr."
    )


class TrainConfig(Section):
    """Training of the detector and the keypoint network (`binsight train`)."""

    seed: int = Field(0, ge=0, description="Seed of the split, the sampling and the weights.")
    device: Literal["auto", "cpu", "cuda"] = Field("auto", description="Training device; auto = CUDA when present.")
    precision: Literal["auto", "bf16", "fp32"] = Field(
        "auto", description="auto = bf16 where the CPU/GPU supports it, else fp32."
    )
    channels_last: bool = Field(
        True, description="Train in channels_last memory format; off on the CPU where oneDNN would break a layer."
    )
    num_threads: int = Field(0, ge=0, le=256, description="CPU threads; 0 = all cores.")
    checkpoint_every: int = Field(
        200, ge=1, description="Steps between checkpoints (also written at each epoch's end and on a signal)."
    )
    progress: bool = Field(True, description="Show progress bars.")
    data: DataConfig = Field(DataConfig(), description="Crops and instances.")
    augment: AugmentConfig = Field(AugmentConfig(), description="Augmentation.")
    net: NetConfig = Field(NetConfig(), description="Network sizes.")
    loss: LossConfig = Field(LossConfig(), description="Loss weights.")
    keypoints: StageConfig = Field(StageConfig(), description="The keypoint net's optimisation.")
    detector: StageConfig = Field(
        StageConfig(epochs=30, batch_size=8, lr=2e-3), description="The detector's optimisation."
    )
    val_every: int = Field(1, ge=1, description="Epochs between validations (the last epoch is always validated).")
    opset: int = Field(
        18, ge=17, le=23, description="ONNX opset of the export; 18 is the dynamo exporter's lowest native one."
    )
    mask_threshold: float = Field(
        0.5, gt=0.0, lt=1.0, description="Inference: mask probability above which pixels cast keypoint candidates."
    )
    det_threshold: float = Field(0.3, gt=0.0, lt=1.0, description="Inference: the detector's centre score threshold.")
    det_max_detections: int = Field(
        100, ge=1, le=1000, description="Most detections per image (a sized pile holds up to 60 parts)."
    )

    @model_validator(mode="after")
    def _some_training(self) -> TrainConfig:
        if self.keypoints.epochs == 0 and self.detector.epochs == 0:
            raise ValueError("keypoints.epochs and detector.epochs are both 0: nothing to train")
        return self
