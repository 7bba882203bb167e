"""BOP test scenes as plain data for validation: the chosen views, their cameras and images, and the
ground-truth objects in the scene's world frame with their visibility per view."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from binsight.io import bop as bop_io
from binsight.io.errors import BinsightError


@dataclass
class View:
    im_id: int
    K: np.ndarray
    R_w2c: np.ndarray
    t_w2c: np.ndarray
    depth_scale: float

    def camera(self, width: int, height: int) -> dict:
        return {"cam_K": self.K, "cam_R_w2c": self.R_w2c, "cam_t_w2c": self.t_w2c, "width": width, "height": height}


IDEAL_DEPTH_MISSING = "validate.depth: ideal needs the renderer's depth (depth_gt/)"


@dataclass
class TestScene:
    scene_id: int
    dir: Path
    width: int
    height: int
    views: list[View]
    obj_ids: np.ndarray  # (G,)
    R_m2w: np.ndarray  # (G, 3, 3)
    t_m2w: np.ndarray  # (G, 3)
    visib: np.ndarray  # (V, G) visib_fract of each ground truth in each chosen view
    px_visib: np.ndarray  # (V, G)
    # The renderer's exact depth (depth_gt/) instead of the sensor's: what a perfect sensor would give.
    ideal_depth: bool = False
    _depth: dict[int, np.ndarray] = field(default_factory=dict, repr=False)
    _gray: dict[int, np.ndarray] = field(default_factory=dict, repr=False)

    def rgb(self, v: int) -> np.ndarray:
        return bop_io.read_rgb(bop_io.rgb_path(self.dir, self.views[v].im_id))

    def gray(self, v: int) -> np.ndarray:
        """The RGB image in grey levels (float32), kept: every method's refinement reads it."""
        if v not in self._gray:
            self._gray[v] = cv2.cvtColor(self.rgb(v), cv2.COLOR_RGB2GRAY).astype(np.float32)
        return self._gray[v]

    def depth_mm(self, v: int) -> np.ndarray:
        if v not in self._depth:
            view = self.views[v]
            if self.ideal_depth:
                path = bop_io.depth_gt_path(self.dir, view.im_id)
                if not path.is_file():
                    raise BinsightError(IDEAL_DEPTH_MISSING, file=path)
                self._depth[v] = bop_io.read_exr(path).astype(np.float32)
            else:
                self._depth[v] = bop_io.read_depth_png(bop_io.depth_path(self.dir, view.im_id), view.depth_scale)
        return self._depth[v]

    def mask_visib(self, v: int, gt: int) -> np.ndarray:
        return bop_io.read_mask(bop_io.mask_path(self.dir, self.views[v].im_id, gt, True))

    def cameras(self) -> list[dict]:
        return [v.camera(self.width, self.height) for v in self.views]

    def evaluated(self, obj_id: int, min_visib: float) -> np.ndarray:
        """Ground truths of obj_id visible >= min_visib in the majority of the chosen views."""
        seen = (self.visib >= min_visib).sum(axis=0)
        return (self.obj_ids == obj_id) & (seen * 2 > len(self.views))


def scene_dirs(data: Path, split: str, max_scenes: int = 0) -> list[Path]:
    root = Path(data) / split
    if not root.is_dir():
        raise BinsightError(f"no '{split}' split in the dataset", file=root)
    dirs = sorted(p for p in root.iterdir() if p.is_dir() and p.name.isdigit())
    if not dirs:
        raise BinsightError("no scenes", file=root)
    return dirs[:max_scenes] if max_scenes else dirs


def load_scene(scene_dir: Path, n_views: int = 0, ideal_depth: bool = False) -> TestScene:
    cams = bop_io.read_scene_camera(scene_dir / "scene_camera.json")
    gt = bop_io.read_scene_gt(scene_dir / "scene_gt.json")
    info = bop_io.read_scene_gt_info(scene_dir / "scene_gt_info.json")
    im_ids = sorted(cams)
    if n_views:
        im_ids = im_ids[:n_views]
    views = []
    for im_id in im_ids:
        c = cams[im_id]
        if "cam_R_w2c" not in c:
            raise BinsightError("multi-view validation needs cam_R_w2c/cam_t_w2c", file=scene_dir / "scene_camera.json",
                                field=str(im_id))
        views.append(View(im_id, c["cam_K"], c["cam_R_w2c"], c["cam_t_w2c"], c["depth_scale"]))
    first = gt[im_ids[0]]
    for im_id in im_ids:
        same = len(gt[im_id]) == len(first) and all(
            a["obj_id"] == b["obj_id"] for a, b in zip(gt[im_id], first, strict=True)
        )
        if not same:
            raise BinsightError("ground-truth lists differ between views (instances must keep their index)",
                                file=scene_dir / "scene_gt.json", field=str(im_id))
    v0 = views[0]
    R = np.array([v0.R_w2c.T @ p["cam_R_m2c"] for p in first]).reshape(-1, 3, 3)
    t = np.array([v0.R_w2c.T @ (p["cam_t_m2c"] - v0.t_w2c) for p in first]).reshape(-1, 3)
    visib = np.array([[e["visib_fract"] for e in info[im_id]] for im_id in im_ids]).reshape(len(im_ids), len(first))
    px = np.array([[e["px_count_visib"] for e in info[im_id]] for im_id in im_ids]).reshape(len(im_ids), len(first))
    depth0 = bop_io.read_depth_png(bop_io.depth_path(scene_dir, im_ids[0]), v0.depth_scale)
    h, w = depth0.shape
    scene = TestScene(
        scene_id=int(scene_dir.name), dir=scene_dir, width=w, height=h, views=views,
        obj_ids=np.array([p["obj_id"] for p in first], dtype=int), R_m2w=R, t_m2w=t, visib=visib, px_visib=px,
        ideal_depth=ideal_depth,
    )
    if not ideal_depth:
        scene._depth[0] = depth0
    return scene
