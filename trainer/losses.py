"""Losses (computed in fp32 whatever the autocast precision).

Keypoint net: BCE + Dice on the mask; smooth L1 on the normalised votes (dx, dy / vote_scale_px) inside
the visible mask (PVNet) and on dz / vote_depth_scale_mm inside the mask where the depth is valid;
cross-entropy between the per-pixel softmax of each heatmap and its normalised Gaussian target (for
keypoints that project inside the crop). Detector: CenterNet's penalty-reduced focal loss on the centre
heatmap, L1 on log size and offset at the centre cells.
"""

from __future__ import annotations

import torch
import torch.nn.functional as nnf

from trainer.config_schema import LossConfig


def keypoint_loss(
    out: tuple[torch.Tensor, torch.Tensor, torch.Tensor], batch: dict[str, torch.Tensor], cfg: LossConfig
) -> tuple[torch.Tensor, dict[str, float]]:
    mask_logit, votes, heat = (o.float() for o in out)
    m = batch["mask"]  # (N, S, S)
    ml = mask_logit[:, 0]
    bce = nnf.binary_cross_entropy_with_logits(ml, m)
    p = torch.sigmoid(ml)
    dice = 1 - (2 * (p * m).sum((1, 2)) + 1) / (p.sum((1, 2)) + m.sum((1, 2)) + 1)
    dice = dice.mean()

    tv = batch["votes"]  # (N, K, 3, S, S), physical units
    w_xy = m[:, None, None]  # (N, 1, 1, S, S)
    n_xy = (w_xy.sum() * votes.shape[1] * 2).clamp(min=1)
    l_xy = (nnf.smooth_l1_loss(votes[:, :, :2], tv[:, :, :2] / cfg.vote_scale_px, reduction="none") * w_xy).sum() / n_xy
    w_z = (m * batch["depth_valid"])[:, None]  # (N, 1, S, S)
    n_z = (w_z.sum() * votes.shape[1]).clamp(min=1)
    dz = nnf.smooth_l1_loss(votes[:, :, 2], tv[:, :, 2] / cfg.vote_depth_scale_mm, reduction="none")
    l_z = (dz * w_z).sum() / n_z

    n, k = heat.shape[:2]
    logp = torch.log_softmax(heat.reshape(n, k, -1), dim=-1)
    ce = -(batch["heatmaps"].reshape(n, k, -1) * logp).sum(-1)  # (N, K)
    inside = batch["kp_inside"]
    l_h = (ce * inside).sum() / inside.sum().clamp(min=1)

    total = cfg.mask * bce + cfg.mask_dice * dice + cfg.votes * l_xy + cfg.vote_depth * l_z + cfg.heatmap * l_h
    parts = {"mask": bce.item(), "dice": dice.item(), "votes": l_xy.item(), "dz": l_z.item(), "heatmap": l_h.item()}
    return total, parts


def _gather(x: torch.Tensor, index: torch.Tensor) -> torch.Tensor:
    """(N, C, H, W) at flat cell indices (N, M) → (N, M, C)."""
    n, c = x.shape[:2]
    flat = x.reshape(n, c, -1)
    return flat.gather(2, index[:, None, :].expand(n, c, index.shape[1])).transpose(1, 2)


def detector_loss(
    out: tuple[torch.Tensor, torch.Tensor, torch.Tensor], batch: dict[str, torch.Tensor], cfg: LossConfig
) -> tuple[torch.Tensor, dict[str, float]]:
    logit, size, offset = (o.float() for o in out)
    gt = batch["heatmap"]
    p = torch.sigmoid(logit).clamp(1e-4, 1 - 1e-4)
    pos = gt.eq(1).float()
    pos_loss = -(torch.log(p) * (1 - p) ** 2 * pos).sum()
    neg_loss = -(torch.log(1 - p) * p**2 * (1 - gt) ** 4 * (1 - pos)).sum()
    n_pos = pos.sum().clamp(min=1)
    focal = (pos_loss + neg_loss) / n_pos
    present = batch["present"][..., None]  # (N, M, 1)
    n_obj = (present.sum() * 2).clamp(min=1)
    l_size = (nnf.l1_loss(_gather(size, batch["index"]), batch["size"], reduction="none") * present).sum() / n_obj
    l_off = (nnf.l1_loss(_gather(offset, batch["index"]), batch["offset"], reduction="none") * present).sum() / n_obj
    total = cfg.det_heatmap * focal + cfg.det_size * l_size + cfg.det_offset * l_off
    return total, {"focal": focal.item(), "size": l_size.item(), "offset": l_off.item()}
