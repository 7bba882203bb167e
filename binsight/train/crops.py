"""Crops of an image around an instance, the network input built from them, and training targets.

Crop-to-image mapping (the convention of rust_core's fusion `CropBox` and of cv2.resize): a crop of
S×S pixels covers the image square with top-left corner (x0, y0) and sx = sy = s image pixels per crop
pixel; with OpenCV pixel centres at integer coordinates, crop pixel (row i, col j) is the image point

    u = x0 + (j + 0.5)·s − 0.5,    v = y0 + (i + 0.5)·s − 0.5,

so a BOP box [x, y, w, w] maps to x0 = x, y0 = y, s = w / S. RGB is resampled bilinearly; depth and
masks with nearest neighbour, so every crop depth value is one real sensor pixel's measurement.

Network input (5, S, S) float32, channels:
  0–2  RGB: (value/255 − 0.5) / 0.25
  3    depth: (z − median of the crop's valid z) / depth_norm_mm, 0 where invalid
  4    validity: 1 where the sensor depth is valid (z > 0), else 0
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

RGB_MEAN = 0.5
RGB_STD = 0.25
N_INPUT_CHANNELS = 5


@dataclass(frozen=True)
class CropMap:
    """Image point of crop pixel (i, j): (x0 + (j + 0.5)·s − 0.5, y0 + (i + 0.5)·s − 0.5)."""

    x0: float
    y0: float
    s: float

    @staticmethod
    def around(cx: float, cy: float, side: float, size: int) -> CropMap:
        """A square of `side` image px centred on the image point (cx, cy) (pixel-centre coordinates)."""
        return CropMap(cx + 0.5 - side / 2, cy + 0.5 - side / 2, side / size)

    def matrix(self) -> np.ndarray:
        """2×3 crop→image affine map for cv2.warpAffine(..., WARP_INVERSE_MAP)."""
        s = self.s
        return np.array([[s, 0, self.x0 + 0.5 * s - 0.5], [0, s, self.y0 + 0.5 * s - 0.5]], np.float64)

    def to_crop(self, uv: np.ndarray) -> np.ndarray:
        """Image points (..., 2) → crop (col, row) coordinates."""
        return (np.asarray(uv) + 0.5 - np.array([self.x0, self.y0])) / self.s - 0.5

    def to_image(self, ji: np.ndarray) -> np.ndarray:
        """Crop (col, row) coordinates (..., 2) → image points."""
        return np.array([self.x0, self.y0]) + (np.asarray(ji) + 0.5) * self.s - 0.5

    def compose(self, inner: CropMap) -> CropMap:
        """The map of a crop `inner` taken from this crop's pixels, expressed in image pixels."""
        return CropMap(self.x0 + inner.x0 * self.s, self.y0 + inner.y0 * self.s, self.s * inner.s)

    def as_dict(self) -> dict[str, float]:
        return {"x0": float(self.x0), "y0": float(self.y0), "sx": float(self.s), "sy": float(self.s)}


def box_centre_side(bbox: list[int] | np.ndarray, pad: float) -> tuple[float, float, float]:
    """Centre (pixel-centre coordinates) and padded square side of a BOP box [x, y, w, h]."""
    x, y, w, h = (float(v) for v in bbox)
    return x + w / 2 - 0.5, y + h / 2 - 0.5, max(w, h, 1.0) * (1.0 + pad)


def warp(img: np.ndarray, cmap: CropMap, size: int, nearest: bool) -> np.ndarray:
    flags = (cv2.INTER_NEAREST if nearest else cv2.INTER_LINEAR) | cv2.WARP_INVERSE_MAP
    return cv2.warpAffine(img, cmap.matrix(), (size, size), flags=flags, borderMode=cv2.BORDER_CONSTANT, borderValue=0)


def make_input(rgb: np.ndarray, depth_mm: np.ndarray, depth_norm_mm: float) -> np.ndarray:
    """(H, W, 3) RGB (uint8, or float in [0, 1]) and (H, W) depth in mm → (5, H, W) float32 input."""
    rgb = rgb.astype(np.float32) / 255.0 if rgb.dtype == np.uint8 else rgb.astype(np.float32)
    valid = depth_mm > 0
    out = np.empty((N_INPUT_CHANNELS, *depth_mm.shape), np.float32)
    out[:3] = ((rgb - RGB_MEAN) / RGB_STD).transpose(2, 0, 1)
    ref = np.median(depth_mm[valid]) if valid.any() else 0.0
    out[3] = np.where(valid, (depth_mm - ref) / depth_norm_mm, 0.0)
    out[4] = valid
    return out


def project(points_m: np.ndarray, R: np.ndarray, t: np.ndarray, K: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Model points (N, 3) mm → image points (N, 2) and camera z (N,) mm."""
    pc = points_m @ np.asarray(R).T + np.asarray(t).reshape(1, 3)
    z = pc[:, 2]
    uvw = pc @ np.asarray(K).T
    return uvw[:, :2] / uvw[:, 2:3], z


@dataclass
class Targets:
    mask: np.ndarray  # (S, S) float32 0/1: the visible mask
    votes: np.ndarray  # (K, 3, S, S) float32: dx, dy crop px to the keypoint; dz = z_kp − z_pixel mm
    depth_valid: np.ndarray  # (S, S) float32 0/1: dz is defined (valid sensor depth)
    heatmaps: np.ndarray  # (K, S, S) float32, each sums to 1 (or 0 when the keypoint is outside)
    kp_inside: np.ndarray  # (K,) float32 0/1: the keypoint projects inside the crop
    kp_crop: np.ndarray  # (K, 2) float32: keypoint (col, row) in crop px


def make_targets(
    cmap: CropMap,
    size: int,
    mask: np.ndarray,
    depth_mm: np.ndarray,
    kp_uv: np.ndarray,
    kp_z: np.ndarray,
    sigma: float,
) -> Targets:
    """Targets of one crop from its visible mask, its (nearest-sampled) depth and the keypoints'
    image points and camera depths."""
    kp = cmap.to_crop(kp_uv).astype(np.float32)  # (K, 2) col, row
    n = kp.shape[0]
    jj = np.arange(size, dtype=np.float32)
    votes = np.empty((n, 3, size, size), np.float32)
    votes[:, 0] = kp[:, 0, None, None] - jj[None, None, :]
    votes[:, 1] = kp[:, 1, None, None] - jj[None, :, None]
    valid = depth_mm > 0
    votes[:, 2] = np.where(valid[None], kp_z.astype(np.float32)[:, None, None] - depth_mm[None], 0.0)
    # Separable Gaussians, normalised over the crop; a keypoint outside the crop has no heatmap target.
    gx = np.exp(-0.5 * ((jj[None, :] - kp[:, :1]) / sigma) ** 2)
    gy = np.exp(-0.5 * ((jj[None, :] - kp[:, 1:]) / sigma) ** 2)
    heat = gy[:, :, None] * gx[:, None, :]
    inside = (kp >= -0.5).all(1) & (kp <= size - 0.5).all(1)
    tot = heat.reshape(n, -1).sum(1)
    heat = np.where((inside & (tot > 0))[:, None, None], heat / np.maximum(tot, 1e-12)[:, None, None], 0.0)
    return Targets(
        mask=mask.astype(np.float32),
        votes=votes,
        depth_valid=valid.astype(np.float32),
        heatmaps=heat.astype(np.float32),
        kp_inside=inside.astype(np.float32),
        kp_crop=kp,
    )
