"""Validation metrics, RUN/metrics.json and RUN/metrics.png.

Keypoint net, per validation crop (no jitter, no augmentation): mask IoU of probability > 0.5 against
the visible mask; keypoint error in crop px (for keypoints projecting inside the crop) of the heatmap
argmax and of the votes (per-coordinate median of pixel + offset over the predicted mask, or over the
true mask when nothing is predicted). Detector: precision and recall at IoU ≥ 0.5.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from binsight.io import atomic
from binsight.train.det_targets import box_iou, decode


class KeypointMetrics:
    def __init__(self, mask_threshold: float = 0.5):
        self.thr = mask_threshold
        self.iou: list[float] = []
        self.err_heat: list[float] = []
        self.err_vote: list[float] = []

    def add(self, mask_prob: np.ndarray, votes: np.ndarray, heat: np.ndarray, batch: dict[str, np.ndarray]) -> None:
        """mask_prob (N, S, S), votes (N, K, 3, S, S) in crop px / mm, heat (N, K, S, S) probabilities."""
        n, k, s, _ = heat.shape
        jj, ii = np.meshgrid(np.arange(s), np.arange(s))
        for b in range(n):
            pred, gt = mask_prob[b] > self.thr, batch["mask"][b] > 0.5
            union = (pred | gt).sum()
            self.iou.append(float((pred & gt).sum() / union) if union else 1.0)
            use = pred if pred.any() else gt
            inside = batch["kp_inside"][b] > 0.5
            kp = batch["kp_crop"][b]
            am = heat[b].reshape(k, -1).argmax(1)
            hm_xy = np.stack([am % s, am // s], 1)
            self.err_heat += np.linalg.norm(hm_xy - kp, axis=1)[inside].tolist()
            if use.any():
                vx = votes[b, :, 0][:, use] + jj[use][None]
                vy = votes[b, :, 1][:, use] + ii[use][None]
                est = np.stack([np.median(vx, 1), np.median(vy, 1)], 1)
                self.err_vote += np.linalg.norm(est - kp, axis=1)[inside].tolist()

    def result(self) -> dict[str, float]:
        def mean(v: list[float]) -> float:
            return float(np.mean(v)) if v else float("nan")

        return {
            "mask_iou": mean(self.iou),
            "kp_err_heatmap_px": mean(self.err_heat),
            "kp_err_vote_px": mean(self.err_vote),
            "kp_err_vote_median_px": float(np.median(self.err_vote)) if self.err_vote else float("nan"),
            "n_crops": len(self.iou),
        }


class DetectorMetrics:
    def __init__(self, stride: int, threshold: float, max_det: int):
        self.stride, self.thr, self.max_det = stride, threshold, max_det
        self.tp = self.fp = self.fn = 0

    def add(self, heat: np.ndarray, size: np.ndarray, offset: np.ndarray, gt_boxes: list[np.ndarray]) -> None:
        for b, gt in enumerate(gt_boxes):
            boxes, _ = decode(heat[b], size[b], offset[b], self.stride, self.thr, self.max_det)
            matched = np.zeros(len(gt), bool)
            if len(boxes) and len(gt):
                iou = box_iou(boxes, gt)
                for d in range(len(boxes)):  # boxes come best first: greedy matching
                    cand = np.where(~matched & (iou[d] >= 0.5))[0]
                    if cand.size:
                        matched[cand[np.argmax(iou[d, cand])]] = True
                        self.tp += 1
                    else:
                        self.fp += 1
            else:
                self.fp += len(boxes)
            self.fn += int((~matched).sum())

    def result(self) -> dict[str, float]:
        return {
            "precision": self.tp / max(self.tp + self.fp, 1),
            "recall": self.tp / max(self.tp + self.fn, 1),
            "n_boxes": self.tp + self.fn,
        }


def write_metrics(run: Path, history: list[dict[str, Any]]) -> None:
    """metrics.json (one entry per stage and epoch) and a plot of losses and validation metrics."""
    atomic.write_json(run / "metrics.json", {"epochs": history})
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 3, figsize=(13, 3.6))
    for stage, ax in zip(("keypoints", "detector"), axes[:2], strict=True):
        rows = [h for h in history if h["stage"] == stage]
        ax.set_title(f"{stage}: loss")
        if rows:
            ax.plot([r["epoch"] for r in rows], [r["train_loss"] for r in rows], "o-", label="train loss")
            ax.set_yscale("log")
            ax.set_xlabel("epoch")
            ax.legend()
    ax = axes[2]
    rows = [h for h in history if h["stage"] == "keypoints"]
    ax.set_title("keypoints: validation")
    if rows:
        ep = [r["epoch"] for r in rows]
        ax.plot(ep, [r["val"]["kp_err_heatmap_px"] for r in rows], "o-", label="kp err heatmap px")
        ax.plot(ep, [r["val"]["kp_err_vote_px"] for r in rows], "s-", label="kp err votes px")
        ax.set_xlabel("epoch")
        ax2 = ax.twinx()
        ax2.plot(ep, [r["val"]["mask_iou"] for r in rows], "g^-", label="mask IoU")
        ax2.set_ylim(0, 1)
        ax.legend(loc="upper left")
        ax2.legend(loc="upper right")
    fig.tight_layout()
    import io

    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=80)
    plt.close(fig)
    atomic.write_bytes(run / "metrics.png", buf.getvalue())
