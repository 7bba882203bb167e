"""CenterNet targets and decoding for the single-class detector.

Boxes are [x, y, w, h] in detector-input px, BOP style (a box covering pixel columns x..x+w−1 has that x
and w). Output cell a (stride S) is centred on input point (a + 0.5)·S − 0.5. A box centre
cx = x + w/2 − 0.5 lies at cell coordinate a_c = (cx + 0.5)/S − 0.5; its peak cell is round(a_c), the
offset head predicts a_c − round(a_c) ∈ [−0.5, 0.5], and the size head log(w), log(h) in input px.
"""

from __future__ import annotations

import cv2
import numpy as np


def centernet_targets(boxes: np.ndarray, out_w: int, out_h: int, stride: int, max_obj: int) -> dict[str, np.ndarray]:
    heat = np.zeros((1, out_h, out_w), np.float32)
    index = np.zeros(max_obj, np.int64)
    size = np.zeros((max_obj, 2), np.float32)
    offset = np.zeros((max_obj, 2), np.float32)
    present = np.zeros(max_obj, np.float32)
    xs, ys = np.arange(out_w, dtype=np.float32), np.arange(out_h, dtype=np.float32)
    for n, (x, y, w, h) in enumerate(boxes[:max_obj]):
        ac = np.array([(x + w / 2) / stride - 0.5, (y + h / 2) / stride - 0.5], np.float32)
        c = np.clip(np.round(ac), 0, [out_w - 1, out_h - 1]).astype(np.int64)
        sx, sy = max(0.6, w / stride / 6), max(0.6, h / stride / 6)
        g = np.exp(-0.5 * ((ys[:, None] - c[1]) / sy) ** 2 - 0.5 * ((xs[None, :] - c[0]) / sx) ** 2)
        heat[0] = np.maximum(heat[0], g)
        heat[0, c[1], c[0]] = 1.0  # exactly one positive per object (the focal loss counts them)
        index[n] = c[1] * out_w + c[0]
        size[n] = np.log(np.maximum([w, h], 1.0))
        offset[n] = ac - c
        present[n] = 1.0
    return {"heatmap": heat, "index": index, "size": size, "offset": offset, "present": present}


def decode(
    heat: np.ndarray, size: np.ndarray, offset: np.ndarray, stride: int, threshold: float, max_det: int
) -> tuple[np.ndarray, np.ndarray]:
    """One image's outputs (1, h, w) probabilities, (2, h, w) box size in input px, (2, h, w) offset →
    (n, 4) boxes [x, y, w, h] in input px and (n,) scores, best first (3×3 peak suppression)."""
    hm = heat[0].astype(np.float32)
    peaks = (hm == cv2.dilate(hm, np.ones((3, 3), np.uint8))) & (hm >= threshold)
    rows, cols = np.nonzero(peaks)
    scores = hm[rows, cols]
    order = np.argsort(-scores, kind="stable")[:max_det]
    rows, cols, scores = rows[order], cols[order], scores[order]
    cx = (cols + offset[0, rows, cols] + 0.5) * stride - 0.5
    cy = (rows + offset[1, rows, cols] + 0.5) * stride - 0.5
    w, h = size[0, rows, cols], size[1, rows, cols]
    boxes = np.stack([cx + 0.5 - w / 2, cy + 0.5 - h / 2, w, h], 1).astype(np.float32)
    return boxes.reshape(-1, 4), scores.astype(np.float32)


def box_iou(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """IoU matrix of [x, y, w, h] boxes (n, 4) × (m, 4)."""
    ax1, ay1, ax2, ay2 = a[:, 0], a[:, 1], a[:, 0] + a[:, 2], a[:, 1] + a[:, 3]
    bx1, by1, bx2, by2 = b[:, 0], b[:, 1], b[:, 0] + b[:, 2], b[:, 1] + b[:, 3]
    iw = np.clip(np.minimum(ax2[:, None], bx2[None]) - np.maximum(ax1[:, None], bx1[None]), 0, None)
    ih = np.clip(np.minimum(ay2[:, None], by2[None]) - np.maximum(ay1[:, None], by1[None]), 0, None)
    inter = iw * ih
    union = (a[:, 2] * a[:, 3])[:, None] + (b[:, 2] * b[:, 3])[None] - inter
    return inter / np.maximum(union, 1e-9)
