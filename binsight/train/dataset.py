"""Training data from a BOP dataset: instance selection, the scene split, in-memory patch caches and
the two datasets (keypoint crops, detector images).

Each image is read once. Per selected instance a patch around bbox_visib, large enough for every scale
and shift jitter, is cached (RGB bilinear, depth and visible mask nearest, downscaled to at most
`cache_max_side`); crops are cut from it. Per image a letterboxed detector input is cached.
Samples are deterministic functions of (seed, stage, epoch, index), which makes `--resume` exact.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from binsight.cad.canonical import canonical_keypoints
from binsight.cad.rest import principal_axes, rests
from binsight.config.train import TrainConfig
from binsight.io import bop as bop_io
from binsight.io.boxes import pixel_span
from binsight.io.errors import BinsightError
from binsight.train import augment as aug
from binsight.train.crops import CropMap, box_centre_side, make_input, make_targets, project, warp

TRAIN_SPLIT = "train_pbr"


@dataclass
class ObjectInfo:
    obj_id: int
    keypoints: np.ndarray  # (K, 3) mm, model frame; the centre last
    center_index: int
    diameter: float
    symmetries_discrete: list[list[float]]
    symmetries_continuous: list[dict[str, list[float]]]

    @cached_property
    def _group(self) -> list[np.ndarray]:
        """The discrete symmetries as 4x4 matrices, made once rather than per crop."""
        return [np.asarray(m, np.float64).reshape(4, 4) for m in self.symmetries_discrete]

    def canonical_keypoints(self, R_m2c: np.ndarray) -> np.ndarray:
        """The keypoints as the canonical one of the symmetric-equivalent poses places them
        (binsight/cad/canonical.py): the training labels of a crop with rotation R_m2c."""
        return canonical_keypoints(self.keypoints, np.asarray(R_m2c), self._group, self.symmetries_continuous)


def load_object(root: Path, obj_id: int) -> ObjectInfo:
    """The object's keypoints and figures; obj_id 0 picks the only object."""
    info_path = root / "models" / "models_info.json"
    if not info_path.is_file():
        raise BinsightError("not a BOP dataset: models/models_info.json is missing", file=info_path)
    infos = bop_io.read_models_info(info_path)
    if obj_id == 0:
        if len(infos) != 1:
            raise BinsightError(
                f"several objects {sorted(infos)}; choose one with --set train.data.obj_id=N",
                file=info_path,
                field="train.data.obj_id",
            )
        obj_id = next(iter(infos))
    if obj_id not in infos:
        raise BinsightError(
            f"unknown object id {obj_id}; models_info.json has {sorted(infos)}",
            file=info_path,
            field="train.data.obj_id",
        )
    kp_path = bop_io.keypoints_path(root, obj_id)
    if not kp_path.is_file():
        raise BinsightError(f"object {obj_id} of models_info.json has no keypoints file (`binsight cad` writes it)",
                            file=kp_path)
    kps, center = bop_io.read_keypoints(kp_path)
    e = infos[obj_id]
    return ObjectInfo(
        obj_id=obj_id,
        keypoints=kps,
        center_index=center,
        diameter=float(e["diameter"]),
        symmetries_discrete=[np.asarray(m).reshape(-1).tolist() for m in e["symmetries_discrete"]],
        symmetries_continuous=[
            {"axis": np.asarray(s["axis"]).tolist(), "offset": np.asarray(s["offset"]).tolist()}
            for s in e["symmetries_continuous"]
        ],
    )


# What training reads. The rest of a dataset (test splits, dataset_info.json, which every `generate`
# call rewrites with its whole config, validation settings included) may change under a run without
# changing what it learns from, so it stays out of the hash that guards a resumed run.
TRAINING_INPUTS = ("models", TRAIN_SPLIT)


def dataset_hash(root: Path) -> str:
    """sha256 over the training inputs (models/ and train_pbr/): every file's relative path and size and
    the content of every JSON file. It changes when annotations, models or the file set change (image
    bytes are not read, for speed); other splits and dataset_info.json do not count."""
    h = hashlib.sha256()
    files = (q for d in TRAINING_INPUTS for q in (root / d).rglob("*"))
    for p in sorted(q for q in files if q.is_file() and not q.name.startswith(".")):
        rel = p.relative_to(root).as_posix()
        h.update(f"{rel}\0{p.stat().st_size}\0".encode())
        if p.suffix == ".json":
            h.update(p.read_bytes())
    return h.hexdigest()


@dataclass
class Instance:
    scene_id: int
    im_id: int
    gt_idx: int
    bbox_visib: list[int]
    R: np.ndarray
    t: np.ndarray
    K: np.ndarray
    R_w2c: np.ndarray | None = None  # the image's camera in the scene's world frame, when given


@dataclass
class Image:
    scene_id: int
    im_id: int
    K: np.ndarray
    depth_scale: float
    boxes: list[list[int]]  # bbox_visib of the detector's targets (this object, visible enough)
    instances: list[Instance] = field(default_factory=list)  # keypoint-net instances


def scan(root: Path, obj: ObjectInfo, cfg: TrainConfig) -> list[Image]:
    """Images of train_pbr with their selected instances, in scene/image order."""
    split = root / TRAIN_SPLIT
    scenes = sorted(p for p in split.iterdir() if p.is_dir() and p.name.isdigit()) if split.is_dir() else []
    if not scenes:
        raise BinsightError(f"no BOP scenes: expected {TRAIN_SPLIT}/NNNNNN/ folders with scene_gt.json", file=split)
    dc = cfg.data
    images: list[Image] = []
    n_obj = 0
    for sc in scenes:
        cams = bop_io.read_scene_camera(sc / "scene_camera.json")
        gts = bop_io.read_scene_gt(sc / "scene_gt.json")
        infos = bop_io.read_scene_gt_info(sc / "scene_gt_info.json")
        for im_id in sorted(gts):
            if im_id not in cams:
                raise BinsightError("image of scene_gt.json not in scene_camera.json", file=sc / "scene_camera.json",
                                    field=str(im_id))
            if len(infos.get(im_id, [])) != len(gts[im_id]):
                raise BinsightError(f"{len(infos.get(im_id, []))} entries but scene_gt.json has {len(gts[im_id])}",
                                    file=sc / "scene_gt_info.json", field=str(im_id))
            cam = cams[im_id]
            img = Image(int(sc.name), im_id, cam["cam_K"], cam["depth_scale"], [])
            for g, (gt, info) in enumerate(zip(gts[im_id], infos[im_id], strict=True)):
                if gt["obj_id"] != obj.obj_id:
                    continue
                n_obj += 1
                if info["visib_fract"] >= dc.det_min_visib_fract and info["px_count_visib"] > 0:
                    img.boxes.append(pixel_span(info["bbox_visib"]))
                if info["visib_fract"] >= dc.min_visib_fract and info["px_count_visib"] >= dc.min_px_visib:
                    box = pixel_span(info["bbox_visib"])
                    inst = Instance(img.scene_id, im_id, g, box, gt["cam_R_m2c"], gt["cam_t_m2c"], cam["cam_K"],
                                    cam.get("cam_R_w2c"))
                    img.instances.append(inst)
            images.append(img)
    if n_obj == 0:
        raise BinsightError(f"object {obj.obj_id} does not occur in any scene_gt.json", file=split)
    if not any(img.instances for img in images):
        raise BinsightError(
            f"no instance of object {obj.obj_id} passes visib_fract >= {dc.min_visib_fract} and "
            f"px_count_visib >= {dc.min_px_visib}",
            file=split,
            field="train.data.min_visib_fract",
        )
    if dc.max_instances:
        left = dc.max_instances
        for img in images:
            img.instances = img.instances[: max(left, 0)]
            left -= len(img.instances)
    return images


def split_scenes(images: list[Image], cfg: TrainConfig) -> tuple[list[int], list[int]]:
    """(train scene ids, val scene ids), chosen by the seed; a single scene is used for both."""
    scenes = sorted({im.scene_id for im in images})
    n_val = round(cfg.data.val_fraction * len(scenes))
    if cfg.data.val_fraction > 0 and len(scenes) >= 2:
        n_val = min(max(n_val, 1), len(scenes) - 1)
    if n_val == 0:
        return scenes, scenes
    perm = np.random.default_rng([cfg.seed, 7]).permutation(len(scenes))
    val = sorted(scenes[i] for i in perm[:n_val])
    return [s for s in scenes if s not in val], val


@dataclass
class Patch:
    """A cached instance patch: its image map, RGB uint8, depth mm, visible mask, and keypoints."""

    cmap: CropMap
    rgb: np.ndarray
    depth: np.ndarray
    mask: np.ndarray
    kp_uv: np.ndarray  # (K, 2) image points
    kp_z: np.ndarray  # (K,) camera z mm
    box: tuple[float, float, float]  # centre x, centre y, unpadded side (image px)
    scene_id: int


@dataclass
class DetImage:
    """A cached detector input (letterboxed to det_width × det_height) and its boxes in input px."""

    rgb: np.ndarray
    depth: np.ndarray
    boxes: np.ndarray  # (n, 4) x, y, w, h in detector input px (same convention as BOP boxes)
    scene_id: int


def letterbox_scale(width: int, height: int, det_w: int, det_h: int) -> float:
    """Image px per detector input px (the image is shrunk to fit and padded right/bottom)."""
    return max(width / det_w, height / det_h)


def letterbox(rgb: np.ndarray, depth: np.ndarray, det_w: int, det_h: int) -> tuple[np.ndarray, np.ndarray, float]:
    """Image → detector input, shrunk by s = letterbox_scale (top-left aligned, zero padding right and
    bottom): detector pixel (i, j) is image point CropMap(0, 0, s) of (i, j)."""
    h, w = depth.shape
    s = letterbox_scale(w, h, det_w, det_h)
    if s > 1:  # anti-alias before point sampling
        rgb = cv2.GaussianBlur(rgb, (0, 0), 0.5 * s)
    cmap = CropMap(0.0, 0.0, s)
    size = max(det_w, det_h)
    rgb_d = warp(rgb, cmap, size, nearest=False)[:det_h, :det_w]
    depth_d = warp(depth, cmap, size, nearest=True)[:det_h, :det_w]
    return rgb_d, depth_d, s


def _read_image(root: Path, img: Image) -> tuple[np.ndarray, np.ndarray]:
    sc = root / TRAIN_SPLIT / f"{img.scene_id:06d}"
    rgb = bop_io.read_rgb(bop_io.rgb_path(sc, img.im_id))
    depth = bop_io.read_depth_png(bop_io.depth_path(sc, img.im_id), img.depth_scale)
    if rgb.shape[:2] != depth.shape:
        raise BinsightError(
            f"RGB {rgb.shape[:2]} and depth {depth.shape} sizes differ", file=bop_io.depth_path(sc, img.im_id)
        )
    return rgb, depth


def on_edge(root: Path, obj: ObjectInfo, instances: list[Instance]) -> np.ndarray:
    """(N,) bool: which instances stand on edge (binsight/cad/rest.py), by the model's principal axes and
    each image's cam_R_w2c (the world's z is the bin floor's normal)."""
    ply = root / "models" / f"obj_{obj.obj_id:06d}.ply"
    if not ply.is_file():
        raise BinsightError("model file missing", file=ply)
    missing = next((i for i in instances if i.R_w2c is None), None)
    if missing is not None:
        raise BinsightError(
            "cam_R_w2c is needed to tell how the parts lie (train.data.on_edge_repeat > 1)",
            file=root / TRAIN_SPLIT / f"{missing.scene_id:06d}" / "scene_camera.json",
            field=str(missing.im_id),
        )
    from binsight.cad.load import read_model
    from binsight.cad.model_points import eval_points

    axes = principal_axes(eval_points(root, obj.obj_id, read_model(ply)))
    if not instances:
        return np.zeros(0, bool)
    R_m2w = np.array([np.asarray(i.R_w2c).T @ np.asarray(i.R) for i in instances])
    return np.array([r == "on edge" for r in rests(R_m2w, axes)], bool)


def build_caches(
    root: Path, images: list[Image], obj: ObjectInfo, cfg: TrainConfig, log=None
) -> tuple[list[Patch], list[DetImage]]:
    dc = cfg.data
    margin = (1 + dc.crop_pad) * (1 + dc.scale_jitter) * (1 + 2 * dc.shift_jitter) * 1.05
    patches: list[Patch] = []
    dets: list[DetImage] = []
    it = images
    if log is not None:
        from tqdm import tqdm

        it = tqdm(images, desc="reading images", unit="img", disable=not cfg.progress)
    for img in it:
        rgb, depth = _read_image(root, img)
        sc = root / TRAIN_SPLIT / f"{img.scene_id:06d}"
        for inst in img.instances:
            cx, cy, side = box_centre_side(inst.bbox_visib, 0.0)
            pside = side * margin
            n = int(min(dc.cache_max_side, np.ceil(pside)))
            cmap = CropMap.around(cx, cy, pside, n)
            mask = bop_io.read_mask(bop_io.mask_path(sc, img.im_id, inst.gt_idx, visib=True))
            if mask.shape != depth.shape:
                raise BinsightError(
                    f"mask size {mask.shape} != image size {depth.shape}",
                    file=bop_io.mask_path(sc, img.im_id, inst.gt_idx, visib=True),
                )
            uv, z = project(obj.canonical_keypoints(inst.R), inst.R, inst.t, inst.K)
            patches.append(
                Patch(
                    cmap,
                    warp(rgb, cmap, n, nearest=False),
                    warp(depth, cmap, n, nearest=True),
                    warp(mask.astype(np.uint8), cmap, n, nearest=True).astype(bool),
                    uv,
                    z,
                    (cx, cy, side),
                    img.scene_id,
                )
            )
        if cfg.detector.epochs > 0:
            rgb_d, depth_d, s = letterbox(rgb, depth, dc.det_width, dc.det_height)
            boxes = np.array([[b[0] / s, b[1] / s, b[2] / s, b[3] / s] for b in img.boxes], np.float32).reshape(-1, 4)
            dets.append(DetImage(rgb_d, depth_d, boxes, img.scene_id))
    return patches, dets


def sample_rng(seed: int, stage: int, epoch: int, index: int) -> np.random.Generator:
    return np.random.default_rng([seed, stage, epoch, index])


class KeypointData:
    """Crops of cached patches; `item(i, epoch, train)` → dict of numpy arrays."""

    def __init__(self, patches: list[Patch], cfg: TrainConfig, n_kp: int):
        self.patches = patches
        self.cfg = cfg
        self.n_kp = n_kp

    def __len__(self) -> int:
        return len(self.patches)

    def item(self, i: int, epoch: int, train: bool) -> dict[str, Any]:
        dc, size = self.cfg.data, self.cfg.data.crop_size
        p = self.patches[i]
        rng = sample_rng(self.cfg.seed, 0, epoch, i)
        cx, cy, side = p.box
        side *= 1 + dc.crop_pad
        jitter = train and self.cfg.augment.enabled
        if jitter:
            side *= rng.uniform(1 - dc.scale_jitter, 1 + dc.scale_jitter)
            cx += rng.uniform(-dc.shift_jitter, dc.shift_jitter) * side
            cy += rng.uniform(-dc.shift_jitter, dc.shift_jitter) * side
        cmap = CropMap.around(cx, cy, side, size)  # in image px
        inner = CropMap(
            (cmap.x0 - p.cmap.x0) / p.cmap.s, (cmap.y0 - p.cmap.y0) / p.cmap.s, cmap.s / p.cmap.s
        )  # the same crop in patch px
        rgb = warp(p.rgb, inner, size, nearest=False).astype(np.float32) / 255.0
        depth = warp(p.depth, inner, size, nearest=True)
        mask = warp(p.mask.astype(np.uint8), inner, size, nearest=True).astype(bool)
        if jitter:
            rgb, depth, mask = aug.augment(rgb, depth, mask, self.cfg.augment, rng)
        t = make_targets(cmap, size, mask, depth, p.kp_uv, p.kp_z, dc.heatmap_sigma_px)
        return {
            "input": make_input(rgb, depth, dc.depth_norm_mm),
            "mask": t.mask,
            "votes": t.votes,
            "depth_valid": t.depth_valid,
            "heatmaps": t.heatmaps,
            "kp_inside": t.kp_inside,
            "kp_crop": t.kp_crop,
        }


class DetectorData:
    """Letterboxed full images with CenterNet targets at output stride `stride`."""

    def __init__(self, images: list[DetImage], cfg: TrainConfig, stride: int):
        self.images = images
        self.cfg = cfg
        self.stride = stride

    def __len__(self) -> int:
        return len(self.images)

    def item(self, i: int, epoch: int, train: bool) -> dict[str, Any]:
        from binsight.train.det_targets import centernet_targets

        d = self.images[i]
        rng = sample_rng(self.cfg.seed, 1, epoch, i)
        rgb = d.rgb.astype(np.float32) / 255.0
        depth, boxes = d.depth, d.boxes
        if train and self.cfg.augment.enabled:
            rgb, depth, boxes = aug.flip_boxes(rgb, depth, boxes, self.cfg.augment, rng)
            rgb = aug.blur_and_noise(aug.colour(rgb, self.cfg.augment, rng), self.cfg.augment, rng)
            depth = aug.depth_dropout(depth, self.cfg.augment, rng)
        h, w = depth.shape
        tg = centernet_targets(boxes, w // self.stride, h // self.stride, self.stride, self.cfg.det_max_detections)
        return {"input": make_input(rgb, depth, self.cfg.data.depth_norm_mm), **tg}


def stack(items: list[dict[str, Any]]) -> dict[str, np.ndarray]:
    return {k: np.stack([it[k] for it in items]) for k in items[0]}


def describe(images: list[Image], train_scenes: list[int], val_scenes: list[int]) -> dict[str, Any]:
    return {
        "n_images": len(images),
        "n_instances": sum(len(im.instances) for im in images),
        "train_scenes": train_scenes,
        "val_scenes": val_scenes,
    }
