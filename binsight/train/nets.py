"""Networks, trained from scratch (nothing can be downloaded).

KeypointNet: a ResNet18-like encoder (BasicBlocks [2, 2, 2, 2], channels 64·w … 512·w, output stride
32) and a U-Net decoder with skips to half resolution, as in PVNet, upsampled bilinearly to the crop
size where the 1×1 heads run, plus (net.full_res_channels > 0) a thin full-resolution stage
whose head output is added (full-resolution convolutions cost most on a CPU). Heads, at the crop size: 1 mask logit,
3 channels per keypoint (its x, y in the crop / vote_scale and dz / vote_depth_scale; the votes are
these minus each pixel's position), 1 heatmap logit per keypoint (softmax over the pixels of the crop).

Detector: CenterNet-style single-class detector on the letterboxed full image: a small ResNet encoder
to stride 16, upsampled with skips to stride 4; heads: centre logit, log box size (w, h in input px),
sub-cell centre offset.
"""

from __future__ import annotations

import torch
import torch.nn.functional as nnf
from torch import nn

DET_STRIDE = 4


def _ch(c: int, width: float) -> int:
    return max(8, round(c * width / 8) * 8)


def conv_bn(cin: int, cout: int, k: int = 3, stride: int = 1) -> nn.Sequential:
    return nn.Sequential(
        nn.Conv2d(cin, cout, k, stride, k // 2, bias=False), nn.BatchNorm2d(cout), nn.ReLU(inplace=True)
    )


class BasicBlock(nn.Module):
    def __init__(self, cin: int, cout: int, stride: int = 1):
        super().__init__()
        self.c1 = nn.Conv2d(cin, cout, 3, stride, 1, bias=False)
        self.b1 = nn.BatchNorm2d(cout)
        self.c2 = nn.Conv2d(cout, cout, 3, 1, 1, bias=False)
        self.b2 = nn.BatchNorm2d(cout)
        self.down = None
        if stride != 1 or cin != cout:
            self.down = nn.Sequential(nn.Conv2d(cin, cout, 1, stride, bias=False), nn.BatchNorm2d(cout))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        y = nnf.relu(self.b1(self.c1(x)), inplace=True)
        y = self.b2(self.c2(y))
        return nnf.relu(y + (x if self.down is None else self.down(x)), inplace=True)


def layer(cin: int, cout: int, stride: int, blocks: int = 2) -> nn.Sequential:
    return nn.Sequential(BasicBlock(cin, cout, stride), *[BasicBlock(cout, cout) for _ in range(blocks - 1)])


class Up(nn.Module):
    """×2 bilinear upsampling, concatenation with the skip, one 3×3 conv."""

    def __init__(self, cin: int, cskip: int, cout: int):
        super().__init__()
        self.conv = conv_bn(cin + cskip, cout)

    def forward(self, x: torch.Tensor, skip: torch.Tensor) -> torch.Tensor:
        if x.shape[-2:] != skip.shape[-2:]:
            x = nnf.interpolate(x, size=skip.shape[-2:], mode="bilinear", align_corners=False)
        return self.conv(torch.cat([x, skip], 1))


def with_coords(x: torch.Tensor) -> torch.Tensor:
    """x with two more channels, the pixel's column and row in [-1, 1] (CoordConv): votes are offsets
    to a point, i.e. linear in the pixel position, which plain convolutions can only infer from padding."""
    n, _, h, w = x.shape
    xs = torch.linspace(-1.0, 1.0, w, dtype=x.dtype, device=x.device).view(1, 1, 1, w).expand(n, 1, h, w)
    ys = torch.linspace(-1.0, 1.0, h, dtype=x.dtype, device=x.device).view(1, 1, h, 1).expand(n, 1, h, w)
    return torch.cat([x, xs, ys], 1)


class KeypointNet(nn.Module):
    def __init__(
        self, n_kp: int, width: float = 0.5, in_ch: int = 5, full_res_channels: int = 16, vote_scale_px: float = 8.0
    ):
        super().__init__()
        self.n_kp = n_kp
        self.vote_scale_px = vote_scale_px
        c = [_ch(v, width) for v in (64, 64, 128, 256, 512)]
        self.stem = conv_bn(in_ch + 2, c[0], 7, 2)  # /2
        self.pool = nn.MaxPool2d(3, 2, 1)  # /4
        self.l1 = layer(c[0], c[1], 1)
        self.l2 = layer(c[1], c[2], 2)  # /8
        self.l3 = layer(c[2], c[3], 2)  # /16
        self.l4 = layer(c[3], c[4], 2)  # /32
        d = [_ch(v, width) for v in (256, 128, 64, 64, 32)]
        self.u3 = Up(c[4], c[3], d[0])
        self.u2 = Up(d[0], c[2], d[1])
        self.u1 = Up(d[1], c[1], d[2])
        self.u0 = Up(d[2], c[0], d[3])
        # The heads read the half-resolution features (upsampled: rank d[3] for 1 + 4K outputs) plus a
        # thin full-resolution stage with the raw input as the skip, for sharp boundaries and peaks.
        self.head = nn.Conv2d(d[3], 1 + 4 * n_kp, 1)
        self.uf = Up(d[3], in_ch + 2, full_res_channels) if full_res_channels else None
        self.head_full = nn.Conv2d(full_res_channels, 1 + 4 * n_kp, 1) if full_res_channels else None

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """→ mask logits (N, 1, S, S), keypoint positions (N, K, 3, S, S) fp32, heatmap logits (N, K, S, S).

        Positions: (x, y) of the keypoint in the crop, from its centre, / vote_scale_px, and the
        keypoint's depth relative to the pixel / vote_depth_scale; `offsets` turns them into votes."""
        x = with_coords(x)
        s0 = self.stem(x)
        s1 = self.l1(self.pool(s0))
        s2 = self.l2(s1)
        s3 = self.l3(s2)
        s4 = self.l4(s3)
        y = self.u0(self.u1(self.u2(self.u3(s4, s3), s2), s1), s0)
        # The head is 1×1 (linear, and bilinear weights sum to 1), so head(up(y)) = up(head(y)):
        # upsampling y's fewer channels is cheaper (the backward of bilinear upsampling is among
        # the costliest ops on a CPU), and the full-resolution stage reuses it.
        y = nnf.interpolate(y, size=x.shape[-2:], mode="bilinear", align_corners=False)
        out = self.head(y)
        if self.uf is not None:
            out = out + self.head_full(self.uf(y, x))
        n, _, h, w = out.shape
        k = self.n_kp
        # split, not slicing: the backward of a slice fills a zero tensor of the whole output per
        # part, which took a third of a training step on this CPU.
        mask, pos, heat = torch.split(out, [1, 3 * k, k], dim=1)
        return mask, pos.reshape(n, k, 3, h, w).float(), heat

    def offsets(self, pos: torch.Tensor) -> torch.Tensor:
        """Normalised votes (dx, dy, dz) of every pixel from forward()'s keypoint positions."""
        return pos - pixel_grid(pos.shape[-2], pos.shape[-1], self.vote_scale_px, pos.device)


def pixel_grid(h: int, w: int, scale_px: float, device: torch.device | str = "cpu") -> torch.Tensor:
    """(3, h, w) fp32: each pixel's (x, y) from the crop centre / scale_px, and 0 (depth).

    The net predicts each keypoint's position in the crop (constant over the object, easy for a
    CNN) rather than the per-pixel offset (linear in the pixel position); offset = position − this
    grid. Training compares positions with target offsets + grid, which is the same smooth L1."""
    xs = (torch.arange(w, dtype=torch.float32, device=device) - (w - 1) / 2) / scale_px
    ys = (torch.arange(h, dtype=torch.float32, device=device) - (h - 1) / 2) / scale_px
    return torch.stack([xs.view(1, w).expand(h, w), ys.view(h, 1).expand(h, w), torch.zeros(h, w, device=device)])


class KeypointExport(nn.Module):
    """What keypoints.onnx computes: probabilities and votes in physical units."""

    def __init__(self, net: KeypointNet, vote_scale_px: float, vote_depth_scale_mm: float):
        super().__init__()
        self.net = net
        self.register_buffer(
            "scale", torch.tensor([vote_scale_px, vote_scale_px, vote_depth_scale_mm]).view(1, 1, 3, 1, 1)
        )

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        mask, pos, heat = self.net(x)
        votes = self.net.offsets(pos)
        n, k, h, w = heat.shape
        prob = torch.softmax(heat.reshape(n, k, h * w), dim=-1).reshape(n, k, h, w)
        return torch.sigmoid(mask), votes * self.scale, prob


class Detector(nn.Module):
    def __init__(self, width: float = 0.25, in_ch: int = 5):
        super().__init__()
        c = [_ch(v, width) for v in (64, 64, 128, 256)]
        self.stem = conv_bn(in_ch, c[0], 5, 2)  # /2
        self.l1 = layer(c[0], c[1], 2, 1)  # /4
        self.l2 = layer(c[1], c[2], 2, 1)  # /8
        self.l3 = layer(c[2], c[3], 2, 2)  # /16
        self.u2 = Up(c[3], c[2], c[2])
        self.u1 = Up(c[2], c[1], c[1])
        self.head = nn.Sequential(conv_bn(c[1], c[1]), nn.Conv2d(c[1], 5, 1))
        with torch.no_grad():  # CenterNet's prior: few centres
            self.head[1].bias[0] = -2.19

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """→ centre logits (N, 1, H/4, W/4), log size (N, 2, ...), offset (N, 2, ...)."""
        s1 = self.l1(self.stem(x))
        s2 = self.l2(s1)
        y = self.u1(self.u2(self.l3(s2), s2), s1)
        out = self.head(y)
        return out[:, :1], out[:, 1:3], out[:, 3:5]


class DetectorExport(nn.Module):
    """What detector.onnx computes: centre probability, box size in input px, offset in cells."""

    def __init__(self, net: Detector):
        super().__init__()
        self.net = net

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        heat, size, offset = self.net(x)
        return torch.sigmoid(heat), torch.exp(size.clamp(max=12.0)), offset
