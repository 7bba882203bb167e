"""BOP scenes as plain data: a capture (the chosen views, their cameras and images: what `estimate`
reads) and a test scene (a capture with the ground-truth objects in the scene's world frame and their
visibility per view: what `validate` reads)."""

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
    # False where scene_camera.json gives no cam_R_w2c/cam_t_w2c (optional in BOP): the view's pose is
    # then the identity, its world its own camera frame, and only single-view methods can use it.
    posed: bool = True

    def camera(self, width: int, height: int) -> dict:
        return {"cam_K": self.K, "cam_R_w2c": self.R_w2c, "cam_t_w2c": self.t_w2c, "width": width, "height": height}


IDEAL_DEPTH_MISSING = "validate.depth: ideal needs the renderer's depth (depth_gt/)"


@dataclass
class Capture:
    """Views of one bin: cameras, RGB and depth, read on first use (or given, for views in memory)."""

    scene_id: int
    dir: Path | None
    width: int
    height: int
    views: list[View]
    # The renderer's exact depth (depth_gt/) instead of the sensor's: what a perfect sensor would give.
    ideal_depth: bool = False
    _rgb: dict[int, np.ndarray] = field(default_factory=dict, repr=False)
    _depth: dict[int, np.ndarray] = field(default_factory=dict, repr=False)
    _gray: dict[int, np.ndarray] = field(default_factory=dict, repr=False)

    def rgb(self, v: int) -> np.ndarray:
        if v in self._rgb:
            return self._rgb[v]
        path = bop_io.rgb_path(self._folder(), self.views[v].im_id)
        return self._sized(bop_io.read_rgb(path), path)

    def gray(self, v: int) -> np.ndarray:
        """The RGB image in grey levels (float32), kept: every method's refinement reads it."""
        if v not in self._gray:
            self._gray[v] = cv2.cvtColor(self.rgb(v), cv2.COLOR_RGB2GRAY).astype(np.float32)
        return self._gray[v]

    def depth_mm(self, v: int) -> np.ndarray:
        if v not in self._depth:
            view = self.views[v]
            if self.ideal_depth:
                path = bop_io.depth_gt_path(self._folder(), view.im_id)
                if not path.is_file():
                    raise BinsightError(IDEAL_DEPTH_MISSING, file=path)
                self._depth[v] = self._sized(bop_io.read_exr(path).astype(np.float32), path)
            else:
                path = bop_io.depth_path(self._folder(), view.im_id)
                self._depth[v] = self._sized(bop_io.read_depth_png(path, view.depth_scale), path)
        return self._depth[v]

    def _sized(self, img: np.ndarray, path: Path) -> np.ndarray:
        """`img`, refused unless it has the capture's size (its first depth image's)."""
        if img.shape[:2] != (self.height, self.width):
            raise BinsightError(f"image of {img.shape[1]}x{img.shape[0]} px in a capture of "
                                f"{self.width}x{self.height} (its first depth image's)", file=path)
        return img

    def cameras(self) -> list[dict]:
        return [v.camera(self.width, self.height) for v in self.views]

    @property
    def posed(self) -> bool:
        """Whether every view has its camera pose (a world frame shared by the views)."""
        return all(v.posed for v in self.views)

    def _folder(self) -> Path:
        if self.dir is None:
            raise BinsightError("a capture held in memory has no files to read")
        return self.dir


def capture_of(views: list[View], rgbs: list[np.ndarray], depths_mm: list[np.ndarray], scene_id: int = 0) -> Capture:
    """A capture from images in memory (RGB uint8 (H, W, 3), depth in mm (H, W)), all of one size."""
    if not (len(views) == len(rgbs) == len(depths_mm)) or not views:
        raise BinsightError("a capture needs one RGB and one depth image per view, and at least one view")
    h, w = np.asarray(depths_mm[0]).shape[:2]
    for i, (rgb, d) in enumerate(zip(rgbs, depths_mm, strict=True)):
        if np.asarray(rgb).shape != (h, w, 3) or np.asarray(d).shape != (h, w):
            raise BinsightError(f"view {i}: RGB {np.asarray(rgb).shape} and depth {np.asarray(d).shape} must be "
                                f"({h}, {w}, 3) and ({h}, {w}) like view 0's", field=f"views[{i}]")
    return Capture(scene_id, None, w, h, list(views), _rgb=dict(enumerate(rgbs)),
                   _depth={i: np.asarray(d, np.float32) for i, d in enumerate(depths_mm)})


@dataclass
class TestScene(Capture):
    """A capture with its ground truth: the objects' poses in the world frame and how well each view sees them."""

    obj_ids: np.ndarray = field(default_factory=lambda: np.zeros(0, int))  # (G,)
    R_m2w: np.ndarray = field(default_factory=lambda: np.zeros((0, 3, 3)))  # (G, 3, 3)
    t_m2w: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))  # (G, 3)
    visib: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))  # (V, G) visib_fract per chosen view
    px_visib: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))  # (V, G)
    R_m2c: np.ndarray = field(default_factory=lambda: np.zeros((0, 0, 3, 3)))  # (V, G, 3, 3) per view, as given
    t_m2c: np.ndarray = field(default_factory=lambda: np.zeros((0, 0, 3)))  # (V, G, 3)

    def truth_in_view(self, v: int) -> tuple[np.ndarray, np.ndarray]:
        """The ground truth (R, t) in view v's world: the scene's world, or its camera frame if unposed."""
        if self.views[v].posed:
            return self.R_m2w, self.t_m2w
        return self.R_m2c[v], self.t_m2c[v]

    def mask_visib(self, v: int, gt: int) -> np.ndarray:
        path = bop_io.mask_path(self._folder(), self.views[v].im_id, gt, True)
        return self._sized(bop_io.read_mask(path), path)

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


def load_capture(scene_dir: Path, n_views: int = 0, ideal_depth: bool = False, require_pose: bool = True) -> Capture:
    """A BOP scene folder's views (scene_camera.json with cam_K, depth_scale and, unless not
    `require_pose`, cam_R_w2c/cam_t_w2c on every image; rgb/ and depth/); the first `n_views` (0 = all).
    Ground truth is not read."""
    scene_dir = Path(scene_dir)
    cams = bop_io.read_scene_camera(scene_dir / "scene_camera.json")
    im_ids = sorted(cams)
    if n_views:
        im_ids = im_ids[:n_views]
    views = []
    for im_id in im_ids:
        c = cams[im_id]
        if "cam_R_w2c" in c:
            views.append(View(im_id, c["cam_K"], c["cam_R_w2c"], c["cam_t_w2c"], c["depth_scale"]))
        elif require_pose:
            raise BinsightError("multi-view estimation needs cam_R_w2c/cam_t_w2c (the camera pose) on every image",
                                file=scene_dir / "scene_camera.json", field=f"{im_id}.cam_R_w2c")
        else:
            views.append(View(im_id, c["cam_K"], np.eye(3), np.zeros(3), c["depth_scale"], posed=False))
    depth0 = bop_io.read_depth_png(bop_io.depth_path(scene_dir, im_ids[0]), views[0].depth_scale)
    h, w = depth0.shape
    capture = Capture(int(scene_dir.name) if scene_dir.name.isdigit() else 0, scene_dir, w, h, views,
                      ideal_depth=ideal_depth)
    if not ideal_depth:
        capture._depth[0] = depth0
    return capture


def load_scene(scene_dir: Path, n_views: int = 0, ideal_depth: bool = False, require_pose: bool = True) -> TestScene:
    """A BOP test scene: its capture and its ground truth (scene_gt.json, scene_gt_info.json)."""
    cap = load_capture(scene_dir, n_views, ideal_depth, require_pose)
    gt = bop_io.read_scene_gt(scene_dir / "scene_gt.json")
    info = bop_io.read_scene_gt_info(scene_dir / "scene_gt_info.json")
    im_ids = [v.im_id for v in cap.views]
    for path, d in ((scene_dir / "scene_gt.json", gt), (scene_dir / "scene_gt_info.json", info)):
        if missing := [i for i in im_ids if i not in d]:
            raise BinsightError(f"no entry for image {missing[0]} of scene_camera.json", file=path,
                                field=str(missing[0]))
    first = gt[im_ids[0]]
    for im_id in im_ids:
        if len(info[im_id]) != len(gt[im_id]):
            raise BinsightError(f"{len(info[im_id])} entries but scene_gt.json has {len(gt[im_id])}",
                                file=scene_dir / "scene_gt_info.json", field=str(im_id))
        same = len(gt[im_id]) == len(first) and all(
            a["obj_id"] == b["obj_id"] for a, b in zip(gt[im_id], first, strict=True)
        )
        if not same:
            raise BinsightError("ground-truth lists differ between views (instances must keep their index)",
                                file=scene_dir / "scene_gt.json", field=str(im_id))
    v0 = cap.views[0]
    R = np.array([v0.R_w2c.T @ p["cam_R_m2c"] for p in first]).reshape(-1, 3, 3)
    t = np.array([v0.R_w2c.T @ (p["cam_t_m2c"] - v0.t_w2c) for p in first]).reshape(-1, 3)
    visib = np.array([[e["visib_fract"] for e in info[im_id]] for im_id in im_ids]).reshape(len(im_ids), len(first))
    px = np.array([[e["px_count_visib"] for e in info[im_id]] for im_id in im_ids]).reshape(len(im_ids), len(first))
    R_m2c = np.array([[p["cam_R_m2c"] for p in gt[im_id]] for im_id in im_ids]).reshape(len(im_ids), -1, 3, 3)
    t_m2c = np.array([[p["cam_t_m2c"] for p in gt[im_id]] for im_id in im_ids]).reshape(len(im_ids), -1, 3)
    return TestScene(cap.scene_id, cap.dir, cap.width, cap.height, cap.views, cap.ideal_depth, cap._rgb, cap._depth,
                     cap._gray, obj_ids=np.array([p["obj_id"] for p in first], dtype=int), R_m2w=R, t_m2w=t,
                     visib=visib, px_visib=px, R_m2c=R_m2c, t_m2c=t_m2c)
