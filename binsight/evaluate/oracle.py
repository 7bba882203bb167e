"""Oracle detections: heatmaps, votes and masks made from the ground truth, in the format the
fusion consumes. Running the same geometry on them gives its upper bound.

Per view and visible instance: a square crop around bbox_visib; heatmaps are normalised Gaussians at
the projected keypoints; every visible-mask pixel with valid sensor depth votes for the exact keypoint
positions (camera frame), its source point being its own measured 3D point.
"""

from __future__ import annotations

import numpy as np

from binsight.config.validate import OracleConfig
from binsight.io.bop_scene import TestScene


def _crop(bbox_mask: np.ndarray, size: int, pad: float) -> tuple[float, float, float, float]:
    ys, xs = np.nonzero(bbox_mask)
    x0, x1, y0, y1 = xs.min(), xs.max() + 1, ys.min(), ys.max() + 1
    side = max(x1 - x0, y1 - y0) * (1 + pad)
    # Pixel j spans [j - 0.5, j + 0.5]; cell a's centre is at u = X0 + (a + 0.5) s - 0.5, so the crop's
    # left edge is at X0 - 0.5. Centring the crop on the box puts X0 at (x0 + x1) / 2 - side / 2.
    return ((x0 + x1) / 2.0 - side / 2.0, (y0 + y1) / 2.0 - side / 2.0, side / size, side / size)


def oracle_detections(
    scene: TestScene, v: int, keypoints_mm: np.ndarray, obj_id: int, cfg: OracleConfig, max_pixels: int, seed: int
) -> list[dict]:
    view = scene.views[v]
    depth = scene.depth_mm(v)
    w = depth.shape[1]
    Kinv = np.linalg.inv(view.K)
    rng = np.random.default_rng([seed, scene.scene_id, v])
    dets = []
    for g in np.nonzero(scene.obj_ids == obj_id)[0]:
        if scene.visib[v, g] < cfg.min_visib_fract or scene.px_visib[v, g] < cfg.min_px_visib:
            continue
        mask = scene.mask_visib(v, int(g))
        if not mask.any():
            continue
        x0, y0, sx, sy = _crop(mask, cfg.crop_size, cfg.crop_pad)
        R_m2c = view.R_w2c @ scene.R_m2w[g]
        t_m2c = view.R_w2c @ scene.t_m2w[g] + view.t_w2c
        kp_cam = keypoints_mm @ R_m2c.T + t_m2c
        uv = kp_cam @ view.K.T
        uv = uv[:, :2] / uv[:, 2:]
        a = (uv[:, 0] - x0 + 0.5) / sx - 0.5  # crop cell coordinates of each keypoint
        b = (uv[:, 1] - y0 + 0.5) / sy - 0.5
        cells = np.arange(cfg.crop_size, dtype=np.float64)
        sig2 = 2 * cfg.heatmap_sigma_cells**2
        gx = np.exp(-((cells[None, :] - a[:, None]) ** 2) / sig2)
        gy = np.exp(-((cells[None, :] - b[:, None]) ** 2) / sig2)
        hm = gy[:, :, None] * gx[:, None, :]
        sums = hm.sum(axis=(1, 2), keepdims=True)
        hm = np.where(sums > 1e-12, hm / np.maximum(sums, 1e-300), 1.0 / cfg.crop_size**2).astype(np.float32)
        rows, cols = np.nonzero(mask & (depth > 0))
        if len(rows) == 0:
            continue
        if len(rows) > max_pixels:
            keep = np.sort(rng.choice(len(rows), max_pixels, replace=False))
            rows, cols = rows[keep], cols[keep]
        z = depth[rows, cols].astype(np.float64)
        src = (np.stack([cols, rows, np.ones_like(cols)], axis=1) @ Kinv.T) * z[:, None]
        n_kp = len(keypoints_mm)
        dets.append(
            {
                "view": v,
                "gt": int(g),
                "heatmaps": hm,
                "crop": (x0, y0, sx, sy),
                "candidates": np.repeat(kp_cam[None], len(rows), axis=0).reshape(-1, 3),
                "kp_index": np.tile(np.arange(n_kp), len(rows)),
                "pixels": np.repeat(rows * w + cols, n_kp),
                "points": np.repeat(src, n_kp, axis=0),
            }
        )
    return dets
