"""A contact sheet of one scene's views with each instance's visible mask outlined."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from binsight.io import atomic
from binsight.io import bop as bop_io


def contact_sheet(scene_dir: Path, out_png: Path, cols: int = 4, width: int = 320) -> Path:
    cams = bop_io.read_scene_camera(scene_dir / "scene_camera.json")
    gt = bop_io.read_scene_gt(scene_dir / "scene_gt.json")
    tiles = []
    for im_id in sorted(cams):
        rgb = bop_io.read_rgb(bop_io.rgb_path(scene_dir, im_id))
        canvas = cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR)
        for i in range(len(gt.get(im_id, []))):
            m = bop_io.read_mask(bop_io.mask_path(scene_dir, im_id, i, True)).astype(np.uint8)
            contours, _ = cv2.findContours(m, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
            hue = int(180 * ((i * 0.618) % 1.0))
            colour = cv2.cvtColor(np.uint8([[[hue, 255, 255]]]), cv2.COLOR_HSV2BGR)[0, 0].tolist()
            cv2.drawContours(canvas, contours, -1, colour, 1)
        scale = width / canvas.shape[1]
        canvas = cv2.resize(canvas, (width, round(canvas.shape[0] * scale)), interpolation=cv2.INTER_AREA)
        cv2.putText(canvas, f"view {im_id}", (4, 14), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (255, 255, 255), 1)
        tiles.append(canvas)
    rows = []
    for r in range(0, len(tiles), cols):
        row = tiles[r : r + cols]
        row += [np.zeros_like(tiles[0])] * (cols - len(row))
        rows.append(np.hstack(row))
    sheet = np.vstack(rows)
    ok, buf = cv2.imencode(".png", sheet)
    if not ok:
        raise RuntimeError("PNG encoding failed")
    atomic.write_bytes(out_png, buf.tobytes())
    return out_png
