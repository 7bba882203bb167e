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

from binsight.config.train import LossConfig
from binsight.train.nets import pixel_grid


def keypoint_loss(
    out: tuple[torch.Tensor, torch.Tensor, torch.Tensor], batch: dict[str, torch.Tensor], cfg: LossConfig
) -> tuple[torch.Tensor, dict[str, float]]:
    mask_logit, votes, heat = (o.float() for o in out)  # votes: the net's keypoint positions
    m = batch["mask"]  # (N, S, S)
    ml = mask_logit[:, 0]
    bce = nnf.binary_cross_entropy_with_logits(ml, m)
    p = torch.sigmoid(ml)
    dice = 1 - (2 * (p * m).sum((1, 2)) + 1) / (p.sum((1, 2)) + m.sum((1, 2)) + 1)
    dice = dice.mean()

    # Votes: smooth L1 over the mask for (dx, dy), over the mask's valid depth for dz. The net gives
    # keypoint positions, so the target is the offset + the pixel grid (the same difference). One
    # loss over all three channels, summed over keypoints before the per-pixel weights: slicing or
    # broadcasting over these (N, K, 3, S, S) tensors is what a CPU training step spent most on.
    tv = batch["votes"]  # (N, K, 3, S, S), physical units
    k_votes, h, w_px = votes.shape[1], votes.shape[-2], votes.shape[-1]
    inv_scale = votes.new_tensor([1 / cfg.vote_scale_px, 1 / cfg.vote_scale_px, 1 / cfg.vote_depth_scale_mm])
    target = torch.addcmul(pixel_grid(h, w_px, cfg.vote_scale_px, votes.device), tv, inv_scale.view(1, 1, 3, 1, 1))
    w_z = m * batch["depth_valid"]  # (N, S, S)
    n_xy = (m.sum() * k_votes * 2).clamp(min=1)
    n_z = (w_z.sum() * k_votes).clamp(min=1)
    wgt = torch.stack([m / n_xy, m / n_xy, w_z / n_z], 1)  # (N, 3, S, S)
    per_channel = (nnf.smooth_l1_loss(votes, target, reduction="none").sum(1) * wgt).sum((0, 2, 3))
    l_xy = per_channel[0] + per_channel[1]
    l_z = per_channel[2]
    l_votes = cfg.votes * l_xy + cfg.vote_depth * l_z

    n, k = heat.shape[:2]
    logp = torch.log_softmax(heat.reshape(n, k, -1), dim=-1)
    ce = -(batch["heatmaps"].reshape(n, k, -1) * logp).sum(-1)  # (N, K)
    inside = batch["kp_inside"]
    l_h = (ce * inside).sum() / inside.sum().clamp(min=1)

    total = cfg.mask * bce + cfg.mask_dice * dice + l_votes + cfg.heatmap * l_h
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
