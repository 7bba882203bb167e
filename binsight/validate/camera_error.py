"""Camera poses as a robot gives them: the true poses of a test scene's views with a fixed hand-eye
offset and per-view noise (validate.camera_error), applied in each camera's frame."""

from __future__ import annotations

from dataclasses import replace

import cv2
import numpy as np

from binsight.config.validate import CameraErrorConfig
from binsight.io.bop_scene import View


def _rotation(rotvec_deg: np.ndarray) -> np.ndarray:
    return cv2.Rodrigues(np.radians(np.asarray(rotvec_deg, float)).reshape(3, 1))[0]


def believed_views(views: list[View], cfg: CameraErrorConfig, scene_id: int) -> list[View]:
    """Each view's pose as the arm reports it: camera-to-world T_c2w . E_hand_eye . E_noise (seeded per
    scene and image, so every method and every run sees the same errors)."""
    if not cfg.active:
        return views
    R_he, t_he = _rotation(np.asarray(cfg.hand_eye_deg)), np.asarray(cfg.hand_eye_mm, float)
    out = []
    for v in views:
        rng = np.random.default_rng([cfg.seed, scene_id, v.im_id])
        R_n = _rotation(rng.normal(0.0, cfg.rotation_deg, 3))
        t_n = rng.normal(0.0, cfg.translation_mm, 3)
        R_c2w, t_c2w = v.R_w2c.T, -v.R_w2c.T @ v.t_w2c
        R_e, t_e = R_he @ R_n, R_he @ t_n + t_he  # E_hand_eye . E_noise
        R2, t2 = R_c2w @ R_e, R_c2w @ t_e + t_c2w
        out.append(replace(v, R_w2c=R2.T, t_w2c=-R2.T @ t2))
    return out
