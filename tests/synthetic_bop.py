"""A tiny synthetic BOP dataset rendered with rust_core.rasterize (no Blender), for tests.

Several instances of one embedded part lie at random poses above a plane (world z = 0, z up); each view
looks at the pile from a random direction, so all views of a scene share one world frame
(cam_R_w2c / cam_t_w2c). Written: models/ (via CAD intake), camera.json, and per scene rgb/ (Lambert
shading of depth-derived normals, one tint per instance), depth/ (sensor-like: holes and noise),
depth_gt/ (EXR, exact), mask/ (amodal), mask_visib/, scene_camera.json, scene_gt.json, scene_gt_info.json.
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENCV_IO_ENABLE_OPENEXR", "1")  # before cv2 is imported anywhere

from pathlib import Path

import numpy as np
import trimesh

import rust_core
from binsight.cad.intake import intake, write_models
from binsight.config.schema import CadConfig
from binsight.io import bop as bop_io
from binsight.io.boxes import mask_bbox

DEPTH_SCALE = 0.1  # mm per depth PNG unit


def look_at(eye: np.ndarray, target: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """R_w2c, t_w2c of an OpenCV camera (x right, y down, z forward) at `eye` looking at `target`."""
    z = target - eye
    z = z / np.linalg.norm(z)
    up = np.array([0.0, 0.0, 1.0]) if abs(z[2]) < 0.99 else np.array([0.0, 1.0, 0.0])
    x = np.cross(z, up)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    R = np.stack([x, y, z])  # rows: camera axes in world coordinates
    return R, -R @ eye


def _random_rotation(rng: np.random.Generator) -> np.ndarray:
    q = rng.normal(size=4)
    q /= np.linalg.norm(q)
    return trimesh.transformations.quaternion_matrix(q)[:3, :3]


def _shade(depth: np.ndarray, index: np.ndarray, K: np.ndarray, tints: np.ndarray, rng) -> np.ndarray:
    """Lambert shading from normals of the back-projected depth map, tinted per instance."""
    h, w = depth.shape
    jj, ii = np.meshgrid(np.arange(w), np.arange(h))
    pts = np.stack([(jj - K[0, 2]) / K[0, 0] * depth, (ii - K[1, 2]) / K[1, 1] * depth, depth], -1)
    n = np.cross(np.gradient(pts, axis=1), np.gradient(pts, axis=0))
    n /= np.linalg.norm(n, axis=-1, keepdims=True) + 1e-9
    light = np.array([0.3, -0.5, -0.8])
    light /= np.linalg.norm(light)
    lam = np.clip(np.abs(n @ light), 0.0, 1.0)
    col = tints[np.where(index >= 0, index, len(tints) - 1)]
    img = col * (0.25 + 0.75 * lam[..., None]) + rng.normal(0, 0.01, size=col.shape)
    img[index < 0] = 0.05
    return (np.clip(img, 0, 1) * 255).astype(np.uint8)


def _sensor_depth(depth: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Exact depth with a few rectangular holes and 0.3 mm noise (0 = invalid)."""
    d = depth + rng.normal(0, 0.3, size=depth.shape).astype(np.float32) * (depth > 0)
    h, w = d.shape
    for _ in range(3):
        y, x = rng.integers(0, h), rng.integers(0, w)
        d[y : y + rng.integers(2, max(3, h // 12)), x : x + rng.integers(2, max(3, w // 12))] = 0
    return d


def make_dataset(
    root: str | Path,
    n_scenes: int = 2,
    n_views: int = 3,
    size: tuple[int, int] = (160, 128),
    seed: int = 0,
    part: str = "bracket",
    n_instances: int = 4,
    distance_mm: tuple[float, float] = (600.0, 800.0),
    split: str = "train_pbr",
    obj_id: int = 1,
) -> Path:
    """Writes a BOP dataset under `root` and returns `root`. `size` is (width, height); the focal
    length is the default 640x512 camera's (fx = fy = 1083) scaled to the width."""
    root = Path(root)
    rng = np.random.default_rng(seed)
    cad_cfg = CadConfig(surface_samples=2000)
    if not (root / "models" / f"obj_{obj_id:06d}.ply").is_file():
        write_models(intake(part, cad_cfg, obj_id=obj_id, log=lambda *a: None), root, cad_cfg)
    mesh = trimesh.load(root / "models" / f"obj_{obj_id:06d}.ply", process=False)
    verts, faces = np.asarray(mesh.vertices, np.float64), np.asarray(mesh.faces, np.int64)
    diameter = float(np.linalg.norm(verts.max(0) - verts.min(0)))

    w, h = size
    f = 1083.0 * w / 640.0
    K = np.array([[f, 0, (w - 1) / 2], [0, f, (h - 1) / 2], [0, 0, 1]])
    bop_io.write_camera(
        root / "camera.json",
        {"width": w, "height": h, "fx": f, "fy": f, "cx": K[0, 2], "cy": K[1, 2], "depth_scale": DEPTH_SCALE},
    )
    half = 3 * diameter
    plane_v = np.array([[-half, -half, 0], [half, -half, 0], [half, half, 0], [-half, half, 0]], float)
    plane_f = np.array([[0, 1, 2], [0, 2, 3]])

    for scene_id in range(n_scenes):
        sc = root / split / f"{scene_id:06d}"
        # Grid slots (one diameter apart) keep instances from interpenetrating; heights stack a little.
        slots = [(x, y) for x in (-1, 0, 1) for y in (-1, 0, 1)]
        picks = rng.permutation(len(slots))[:n_instances]
        poses_w = []
        for k in picks:
            R = _random_rotation(rng)
            v = verts @ R.T
            t = np.array([slots[k][0] * 0.8 * diameter, slots[k][1] * 0.8 * diameter, -v[:, 2].min()])
            t[:2] += rng.uniform(-0.1, 0.1, 2) * diameter
            t[2] += rng.uniform(0, 0.3) * diameter
            poses_w.append((R, t))
        tints = np.vstack([rng.uniform(0.3, 1.0, size=(len(poses_w), 3)), [[0.4, 0.4, 0.45]]])
        cams, gts, infos = {}, {}, {}
        for im_id in range(n_views):
            az, el = rng.uniform(0, 2 * np.pi), np.deg2rad(rng.uniform(50, 85))
            dist = rng.uniform(*distance_mm)
            eye = dist * np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])
            R_w2c, t_w2c = look_at(eye, rng.uniform(-0.1, 0.1, 3) * diameter)
            inst, gt = [], []
            for R, t in poses_w:
                R_m2c, t_m2c = R_w2c @ R, R_w2c @ t + t_w2c
                inst.append((verts @ R_m2c.T + t_m2c, faces))
                gt.append({"cam_R_m2c": R_m2c, "cam_t_m2c": t_m2c, "obj_id": obj_id})
            inst.append((plane_v @ R_w2c.T + t_w2c, plane_f))
            r = rust_core.rasterize(inst, K, w, h, amodal=True)
            depth, index, amodal = r["depth"], r["index"], r["amodal"]
            sensor = _sensor_depth(depth, rng)
            bop_io.write_rgb(bop_io.rgb_path(sc, im_id), _shade(depth, index, K, tints, rng))
            bop_io.write_depth_png(bop_io.depth_path(sc, im_id), sensor, DEPTH_SCALE)
            bop_io.write_exr(bop_io.depth_gt_path(sc, im_id), depth)
            info = []
            for g in range(len(poses_w)):
                visib = index == g
                bop_io.write_mask(bop_io.mask_path(sc, im_id, g, visib=False), amodal[g])
                bop_io.write_mask(bop_io.mask_path(sc, im_id, g, visib=True), visib)
                n_all = int(amodal[g].sum())
                info.append(
                    {
                        "bbox_obj": mask_bbox(amodal[g]),
                        "bbox_visib": mask_bbox(visib),
                        "px_count_all": n_all,
                        "px_count_valid": int((amodal[g] & (sensor > 0)).sum()),
                        "px_count_visib": int(visib.sum()),
                        "visib_fract": float(visib.sum() / n_all) if n_all else 0.0,
                    }
                )
            cams[im_id] = {"cam_K": K, "depth_scale": DEPTH_SCALE, "cam_R_w2c": R_w2c, "cam_t_w2c": t_w2c}
            gts[im_id], infos[im_id] = gt, info
        bop_io.write_scene_camera(sc / "scene_camera.json", cams)
        bop_io.write_scene_gt(sc / "scene_gt.json", gts)
        bop_io.write_scene_gt_info(sc / "scene_gt_info.json", infos)
    return root
