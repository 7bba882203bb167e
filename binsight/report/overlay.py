"""Estimates drawn on a view: each pose's outline, coloured by its decision (accept, review, reject)."""

from __future__ import annotations

import cv2
import numpy as np

import rust_core

# BGR; rejected estimates are drawn thin and grey so the accepted ones read at a glance.
DECISION_COLOURS = {"accept": (0, 200, 0), "review": (0, 200, 255), "reject": (150, 150, 150)}


def outline_overlay(rgb: np.ndarray, K: np.ndarray, R_w2c: np.ndarray, t_w2c: np.ndarray, poses, verts: np.ndarray,
                    faces: np.ndarray) -> np.ndarray:
    """BGR image of `rgb` with the outline of every (R_m2w, t_m2w, decision) in `poses`; rejected first."""
    img = cv2.cvtColor(np.ascontiguousarray(rgb), cv2.COLOR_RGB2BGR)
    h, w = img.shape[:2]
    order = sorted(poses, key=lambda p: p[2] != "reject")  # the accepted and reviewed are drawn on top
    for R, t, decision in order:
        ras = rust_core.rasterize([(verts @ (R_w2c @ R).T + (R_w2c @ t + t_w2c), faces)], K, w, h)
        m = (np.asarray(ras["index"]) >= 0).astype(np.uint8)
        contours, _ = cv2.findContours(m, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
        cv2.drawContours(img, contours, -1, DECISION_COLOURS[decision], 1 if decision == "reject" else 2)
    return img
