"""From Blender's raw passes and the settled poses to a BOP scene folder: ideal depth, visible masks
from the object-index pass, amodal masks by rasterising each instance, ground truth and its info."""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np
import trimesh

import rust_core
from binsight.io import atomic
from binsight.io import bop as bop_io
from binsight.render.gt_info import canvas_silhouettes, gt_info_entry, touches_border
from binsight.stereo.matching import depth_quality, stereo_depth, to_gray, view_seed


@dataclass
class Model:
    obj_id: int
    vertices: np.ndarray  # mm, model frame
    faces: np.ndarray
    diameter: float


@dataclass
class StageTimes:
    seconds: dict[str, float] = field(default_factory=dict)

    def add(self, stage: str, dt: float) -> None:
        self.seconds[stage] = self.seconds.get(stage, 0.0) + dt


def quat_to_R(q_wxyz) -> np.ndarray:
    w, x, y, z = q_wxyz
    n = np.sqrt(w * w + x * x + y * y + z * z)
    w, x, y, z = w / n, x / n, y / n, z / n
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def read_pass(path: str | Path) -> np.ndarray:
    img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if img is None:
        raise RuntimeError(f"{path}: Blender pass could not be read")
    return img[:, :, 0] if img.ndim == 3 else img


def apply_sensor_noise(rgb: np.ndarray, noise_std: float, blur: float, exposure: float, seed: int) -> np.ndarray:
    img = rgb.astype(np.float32) * exposure
    if blur > 0.05:
        img = cv2.GaussianBlur(img, (0, 0), blur)
    if noise_std > 0:
        img += np.random.default_rng(seed).normal(0.0, noise_std, size=img.shape).astype(np.float32)
    return np.clip(np.round(img), 0, 255).astype(np.uint8)


@dataclass(frozen=True)
class Intrinsics:
    """The rendered images' camera: K, size and the depth PNGs' scale (mm per unit)."""

    K: np.ndarray
    width: int
    height: int
    depth_scale: float


def write_scene(scene_dir: Path, result: dict, plan: dict, models: dict[int, Model], cam: Intrinsics,
                times: StageTimes, stereo=None, rgb: tuple[str, int] = (".png", 95)) -> dict:
    """Writes the BOP files of one scene into `scene_dir` (a staging folder), RGB as rgb = (suffix,
    JPEG quality). Returns per-scene stats.

    With a StereoConfig and IR renders in `result`, depth/ holds the stereo depth and
    stereo_meta.json (beside the BOP files) its quality per image; otherwise depth/ is the ideal depth.
    """
    kept = [p for p in result["parts"] if p["kept"]]
    gt_parts = [p for p in kept if p["obj_id"] in models]
    world_poses = [(quat_to_R(p["quat_wxyz"]), np.asarray(p["location_mm"])) for p in gt_parts]
    cams, gts, infos = {}, {}, {}
    stats: dict = {"visib_outside_amodal_px": 0}
    for v, (view_plan, view) in enumerate(zip(plan["cameras"], result["views"], strict=True)):
        R_w2c = np.asarray(view_plan["R_w2c"]).reshape(3, 3)
        t_w2c = np.asarray(view_plan["t_w2c"])
        t0 = time.time()
        z = read_pass(view["z"]).astype(np.float64) * 1000.0  # Blender metres -> mm
        depth_gt = np.where(z < 1e8, z, 0.0).astype(np.float32)
        index = np.rint(read_pass(view["index"])).astype(np.int32)
        times.add("depth", time.time() - t0)
        t0 = time.time()
        instances, poses = [], []
        for p, (R_m2w, t_m2w) in zip(gt_parts, world_poses, strict=True):
            R = R_w2c @ R_m2w
            t = R_w2c @ t_m2w + t_w2c
            m = models[p["obj_id"]]
            instances.append((m.vertices @ R.T + t, m.faces))
            poses.append({"cam_R_m2c": R, "cam_t_m2c": t, "obj_id": p["obj_id"]})
        ras = rust_core.rasterize(instances, cam.K, cam.width, cam.height, amodal=True) if instances else None
        times.add("masks", time.time() - t0)
        depth_mm = _sensor_depth(scene_dir, view, v, plan, cam, depth_gt, times, stereo)
        t0 = time.time()
        _write_images(scene_dir, view, v, plan, cam, depth_mm, depth_gt, rgb)
        infos[v] = _write_masks(scene_dir, v, gt_parts, ras, index, depth_mm, stats, instances, cam)
        if stereo is not None and "ir_left" in view:
            parts_px = np.isin(index, [p["inst"] + 1 for p in gt_parts])
            stats.setdefault("stereo", {})[str(v)] = depth_quality(depth_mm, depth_gt, parts_px)
        cams[v] = {"cam_K": cam.K, "depth_scale": cam.depth_scale, "cam_R_w2c": R_w2c, "cam_t_w2c": t_w2c}
        gts[v] = poses
        times.add("write", time.time() - t0)
    t0 = time.time()
    if "stereo" in stats:
        atomic.write_json(scene_dir / "stereo_meta.json", {"per_image": stats["stereo"]})
    bop_io.write_scene_camera(scene_dir / "scene_camera.json", cams)
    bop_io.write_scene_gt(scene_dir / "scene_gt.json", gts)
    # Written last: its presence marks a complete scene even before the folder rename.
    bop_io.write_scene_gt_info(scene_dir / "scene_gt_info.json", infos)
    times.add("write", time.time() - t0)
    stats["parts_kept"] = len(kept)
    stats["parts_dropped"] = len(result["parts"])
    return stats


def _sensor_depth(scene_dir: Path, view: dict, v: int, plan: dict, cam: Intrinsics, depth_gt: np.ndarray,
                  times: StageTimes, stereo) -> np.ndarray:
    """The view's sensor depth: the IR pair matched (its images kept if asked), else the ideal depth."""
    t0 = time.time()
    if stereo is None or "ir_left" not in view:
        times.add("depth", time.time() - t0)
        return depth_gt
    ir_l, ir_r = bop_io.read_rgb(view["ir_left"]), bop_io.read_rgb(view["ir_right"])
    depth_mm = stereo_depth(ir_l, ir_r, float(cam.K[0, 0]), stereo, seed=view_seed(plan["noise"]["seed"], v))
    if stereo.keep_ir:
        for side, img in (("left", ir_l), ("right", ir_r)):
            path = scene_dir / f"ir_{side}" / f"{v:06d}.png"
            ok, buf = cv2.imencode(".png", to_gray(img))
            if not ok:
                raise RuntimeError(f"{path}: encoding failed")
            atomic.write_bytes(path, buf.tobytes())
    times.add("stereo", time.time() - t0)
    return depth_mm


def _write_images(scene_dir: Path, view: dict, v: int, plan: dict, cam: Intrinsics, depth_mm: np.ndarray,
                  depth_gt: np.ndarray, rgb_format: tuple[str, int]) -> None:
    """RGB with the sensor's noise, the sensor depth and the ideal depth of one view."""
    n = plan["noise"]
    rgb = apply_sensor_noise(bop_io.read_rgb(view["rgb"]), n["noise_std"][v], n["blur_sigma_px"][v],
                             n["exposure"][v], n["seed"] + v)
    bop_io.write_rgb(bop_io.rgb_path(scene_dir, v, rgb_format[0]), rgb, rgb_format[1])
    bop_io.write_depth_png(bop_io.depth_path(scene_dir, v), depth_mm, cam.depth_scale)
    bop_io.write_exr(bop_io.depth_gt_path(scene_dir, v), depth_gt)


def _write_masks(scene_dir: Path, v: int, gt_parts: list[dict], ras: dict | None, index: np.ndarray,
                 depth_mm: np.ndarray, stats: dict, instances: list, cam: Intrinsics) -> list[dict]:
    """Each part's full and visible mask of one view; returns their scene_gt_info entries."""
    amodals = [ras["amodal"][i] for i in range(len(gt_parts))] if ras is not None else []
    # Only silhouettes the border cuts (or hides entirely) need the toolkit's larger canvas.
    cut = [i for i, m in enumerate(amodals) if touches_border(m) or not m.any()]
    canvas = dict(zip(cut, canvas_silhouettes([instances[i] for i in cut], cam.K, cam.width, cam.height),
                      strict=True)) if cut else {}
    info = []
    for i, p in enumerate(gt_parts):
        amodal = amodals[i]
        visible = index == p["inst"] + 1
        stats["visib_outside_amodal_px"] += int(np.count_nonzero(visible & ~amodal))
        visible &= amodal  # BOP: visible is a subset of the full silhouette
        bop_io.write_mask(bop_io.mask_path(scene_dir, v, i, False), amodal)
        bop_io.write_mask(bop_io.mask_path(scene_dir, v, i, True), visible)
        info.append(gt_info_entry(amodal, visible, depth_mm, canvas.get(i)))
    return info


def max_interpenetration_mm(
    models: dict[int, Model], parts: list[dict], samples: int = 1500, seed: int = 0
) -> float | None:
    """Deepest point of any part inside another, measured on the meshes (None if a mesh is not
    watertight, where inside is undefined)."""
    meshes = {}
    for oid, m in models.items():
        tm = trimesh.Trimesh(m.vertices, m.faces, process=False)
        if not tm.is_watertight:
            return None
        meshes[oid] = tm
    placed = []
    for p in parts:
        R = quat_to_R(p["quat_wxyz"])
        t = np.asarray(p["location_mm"])
        tm = meshes[p["obj_id"]]
        pts, _ = trimesh.sample.sample_surface(tm, samples, seed=seed)
        pts = np.vstack([pts, tm.vertices])
        world = pts @ R.T + t
        placed.append((R, t, tm, world, world.min(0), world.max(0)))
    deepest = 0.0
    for i, (_, _, _, wi, lo_i, hi_i) in enumerate(placed):
        for j, (Rj, tj, tmj, _, lo_j, hi_j) in enumerate(placed):
            if i == j or np.any(hi_i < lo_j) or np.any(hi_j < lo_i):
                continue
            local = (wi - tj) @ Rj  # into j's model frame
            inside = tmj.contains(local)
            if inside.any():
                _, dist, _ = trimesh.proximity.closest_point(tmj, local[inside])
                deepest = max(deepest, float(dist.max()))
    return deepest
