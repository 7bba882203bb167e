"""Stereo matching of the simulated IR pair: OpenCV StereoSGBM with its uniqueness and speckle filters,
disparity -> depth in the left (= RGB) camera, invalid = 0. (Its left-right check, disp12MaxDiff, is
passed on, but on these images it changed nothing measurable in any mode: the filters do the work.)

The pair is rectified by construction (same K and orientation, right camera at +baseline along x).
Both images are padded on the left by min + num disparities, otherwise SGBM blanks the leftmost
columns; pixels whose match would fall outside the right image are invalid.
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from binsight.config.schema import StereoConfig

MODES = {"SGBM": cv2.STEREO_SGBM_MODE_SGBM, "HH": cv2.STEREO_SGBM_MODE_HH,
         "3WAY": cv2.STEREO_SGBM_MODE_SGBM_3WAY, "HH4": cv2.STEREO_SGBM_MODE_HH4}


def disparity_range(fx: float, baseline_mm: float, depth_range_mm: tuple[float, float]) -> tuple[int, int]:
    """(minDisparity, numDisparities) covering the depth range; num is a multiple of 16."""
    d_min = fx * baseline_mm / depth_range_mm[1]
    d_max = fx * baseline_mm / depth_range_mm[0]
    lo = max(0, math.floor(d_min) - 2)
    num = math.ceil((d_max - lo + 2) / 16.0) * 16
    return lo, max(16, num)


def to_gray(img: np.ndarray) -> np.ndarray:
    return cv2.cvtColor(img, cv2.COLOR_RGB2GRAY) if img.ndim == 3 else img


def stereo_depth(
    left: np.ndarray, right: np.ndarray, fx: float, cfg: StereoConfig, seed: int = 0
) -> np.ndarray:
    """Depth in mm (float32, 0 = invalid) in the left camera from a rectified 8-bit pair."""
    L, R = to_gray(left), to_gray(right)
    h, w = L.shape
    s = cfg.sgbm
    lo, num = disparity_range(fx, cfg.baseline_mm, cfg.depth_range_mm)
    pad = lo + num
    Lp = cv2.copyMakeBorder(L, 0, 0, pad, 0, cv2.BORDER_CONSTANT, value=0)
    Rp = cv2.copyMakeBorder(R, 0, 0, pad, 0, cv2.BORDER_CONSTANT, value=0)
    matcher = cv2.StereoSGBM_create(
        minDisparity=lo,
        numDisparities=num,
        blockSize=s.block_size,
        P1=int(s.p1_factor * s.block_size**2),
        P2=int(s.p2_factor * s.block_size**2),
        disp12MaxDiff=s.disp12_max_diff,
        uniquenessRatio=s.uniqueness_ratio,
        speckleWindowSize=s.speckle_window_size,
        speckleRange=s.speckle_range,
        preFilterCap=s.pre_filter_cap,
        mode=MODES[s.mode],
    )
    disp = matcher.compute(Lp, Rp).astype(np.float32)[:, pad:] / 16.0
    valid = disp > lo - 0.5
    cols = np.arange(w, dtype=np.float32)[None, :]
    valid &= cols - disp >= 0  # the match must lie inside the right image
    rng = np.random.default_rng(seed)
    n = cfg.noise
    if n.disparity_noise_px > 0:
        disp = disp + rng.normal(0.0, n.disparity_noise_px, size=disp.shape).astype(np.float32)
        valid &= disp > 0
    depth = np.zeros((h, w), np.float32)
    depth[valid] = fx * cfg.baseline_mm / disp[valid]
    if n.flying_pixel_prob > 0:
        depth = add_flying_pixels(depth, n.flying_pixel_prob, rng)
    if n.quantization_mm > 0:
        depth = np.where(depth > 0, np.round(depth / n.quantization_mm) * n.quantization_mm, 0).astype(np.float32)
    return depth


def view_seed(scene_noise_seed: int, view: int) -> int:
    """The seed of one view's depth noise: one stream per view, apart from the scene's RGB noise."""
    return scene_noise_seed + 1000 + view


def add_flying_pixels(depth: np.ndarray, prob: float, rng: np.random.Generator) -> np.ndarray:
    """At depth discontinuities real sensors return points between the two surfaces."""
    d = depth.copy()
    valid = d > 0
    near = cv2.erode(np.where(valid, d, 1e9).astype(np.float32), np.ones((3, 3), np.uint8))
    far = cv2.dilate(d, np.ones((3, 3), np.uint8))
    edge = valid & (far - near > 10.0)
    pick = edge & (rng.uniform(size=d.shape) < prob)
    t = rng.uniform(size=d.shape).astype(np.float32)
    d[pick] = (near * t + far * (1 - t))[pick]
    return d


def depth_quality(depth: np.ndarray, depth_gt: np.ndarray, part_mask: np.ndarray) -> dict[str, float]:
    """Valid fraction on part pixels, the error of valid part pixels against the ideal depth, and the
    shares of part pixels whose depth is usable (within 2 mm) or misleading (more than 5 mm off)."""
    n = int(part_mask.sum())
    valid = part_mask & (depth > 0) & (depth_gt > 0)
    err = np.abs(depth[valid] - depth_gt[valid])
    share = (lambda k: float(k / n)) if n else (lambda k: float("nan"))
    return {
        "part_pixels": n,
        "valid_fraction": share(valid.sum()),
        "median_abs_error_mm": float(np.median(err)) if err.size else float("nan"),
        "p90_abs_error_mm": float(np.quantile(err, 0.9)) if err.size else float("nan"),
        "within_2mm_fraction": share((err <= 2.0).sum()),
        "beyond_5mm_fraction": share((err > 5.0).sum()),
    }
