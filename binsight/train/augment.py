"""Domain randomisation of a crop or a detector image (RGB float in [0, 1], depth mm, visible mask).

Every draw comes from the `rng` passed in, which the dataset seeds per (seed, stage, epoch, sample):
the same sample gets the same augmentation after a resume.
"""

from __future__ import annotations

import cv2
import numpy as np

from binsight.config.train import AugmentConfig


def colour(rgb: np.ndarray, cfg: AugmentConfig, rng: np.random.Generator) -> np.ndarray:
    """Brightness, contrast, saturation and a per-channel colour cast."""
    out = rgb * rng.uniform(1 - cfg.brightness, 1 + cfg.brightness)
    mean = out.mean()
    out = (out - mean) * rng.uniform(1 - cfg.contrast, 1 + cfg.contrast) + mean
    grey = out.mean(axis=2, keepdims=True)
    out = grey + (out - grey) * rng.uniform(1 - cfg.saturation, 1 + cfg.saturation)
    out = out * rng.uniform(1 - cfg.channel_gain, 1 + cfg.channel_gain, size=3)
    return np.clip(out, 0.0, 1.0).astype(np.float32)


def blur_and_noise(rgb: np.ndarray, cfg: AugmentConfig, rng: np.random.Generator) -> np.ndarray:
    if rng.random() < cfg.blur_prob:
        rgb = cv2.GaussianBlur(rgb, (0, 0), rng.uniform(0.3, cfg.blur_sigma_max))
    if cfg.noise_std > 0:
        rgb = rgb + rng.normal(0.0, rng.uniform(0, cfg.noise_std), size=rgb.shape).astype(np.float32)
    return np.clip(rgb, 0.0, 1.0).astype(np.float32)


def depth_dropout(depth: np.ndarray, cfg: AugmentConfig, rng: np.random.Generator) -> np.ndarray:
    """Blob-shaped holes (upsampled coarse noise, like sensor shadows and specular drop-outs) and noise."""
    depth = depth.copy()
    valid = depth > 0
    if cfg.depth_noise_mm > 0:
        noise = rng.normal(0.0, rng.uniform(0, cfg.depth_noise_mm), size=depth.shape).astype(np.float32)
        depth = np.where(valid, depth + noise, 0.0).astype(np.float32)
    if rng.random() < cfg.depth_dropout_prob and cfg.depth_dropout_fract > 0:
        h, w = depth.shape
        coarse = rng.random((max(2, h // 8), max(2, w // 8))).astype(np.float32)
        field = cv2.resize(coarse, (w, h), interpolation=cv2.INTER_LINEAR)
        depth[field < np.quantile(field, rng.uniform(0, cfg.depth_dropout_fract))] = 0.0
    return depth


def cutout(
    rgb: np.ndarray, depth: np.ndarray, mask: np.ndarray, cfg: AugmentConfig, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """An occluder in front of the object: a rectangle of random colour, nearer depth (or none), and
    the visible mask cleared under it."""
    if rng.random() >= cfg.cutout_prob or cfg.cutout_max_fract <= 0:
        return rgb, depth, mask
    h, w = mask.shape
    rh = max(1, int(h * rng.uniform(0.1, cfg.cutout_max_fract)))
    rw = max(1, int(w * rng.uniform(0.1, cfg.cutout_max_fract)))
    y, x = int(rng.integers(0, h - rh + 1)), int(rng.integers(0, w - rw + 1))
    rgb, depth, mask = rgb.copy(), depth.copy(), mask.copy()
    rgb[y : y + rh, x : x + rw] = rng.random(3)
    valid = depth[depth > 0]
    near = (valid.min() if valid.size else 500.0) - rng.uniform(5.0, 50.0)
    depth[y : y + rh, x : x + rw] = near if rng.random() < 0.7 else 0.0
    mask[y : y + rh, x : x + rw] = False
    return rgb, depth, mask


def flip_boxes(
    rgb: np.ndarray, depth: np.ndarray, boxes: np.ndarray, cfg: AugmentConfig, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Detector images only: mirror left-right and/or up-down, each with probability flip_prob, with
    their [x, y, w, h] boxes (a mirrored part is still a part to the box detector)."""
    boxes = boxes.copy()
    h, w = depth.shape
    if rng.random() < cfg.flip_prob:
        rgb, depth = rgb[:, ::-1], depth[:, ::-1]
        boxes[:, 0] = w - boxes[:, 0] - boxes[:, 2]
    if rng.random() < cfg.flip_prob:
        rgb, depth = rgb[::-1], depth[::-1]
        boxes[:, 1] = h - boxes[:, 1] - boxes[:, 3]
    return np.ascontiguousarray(rgb), np.ascontiguousarray(depth), boxes


def augment(
    rgb: np.ndarray, depth: np.ndarray, mask: np.ndarray, cfg: AugmentConfig, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """All of the above; `rgb` float32 in [0, 1]. Returns new arrays."""
    rgb, depth, mask = cutout(rgb, depth, mask, cfg, rng)
    rgb = blur_and_noise(colour(rgb, cfg, rng), cfg, rng)
    return rgb, depth_dropout(depth, cfg, rng), mask
