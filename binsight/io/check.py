"""Validation of a whole BOP dataset folder: every JSON file, image, depth map and mask read, their sizes compared."""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from binsight.io import bop as bop_io
from binsight.io.errors import BinsightError
from binsight.io.eval_files import current_eval_model, eval_ply_path


@dataclass
class DatasetSummary:
    models: list[int] = field(default_factory=list)
    scenes: dict[str, int] = field(default_factory=dict)  # split -> scene count
    images: int = 0
    instances: int = 0
    unposed: int = 0  # images without cam_R_w2c/cam_t_w2c (optional in BOP): single-view methods only


@dataclass
class SceneSummary:
    im_ids: list[int]
    n_gt: int
    width: int
    height: int


def _raw_info(path: Path) -> dict[int, Any]:
    bop_io.read_models_info(path)  # refuses a malformed one, naming the field
    return {int(k): v for k, v in bop_io.read_json(path).items()}


def check_eval_models(root: Path, obj_ids: list[int]) -> None:
    """models_eval/ (optional in BOP) must hold every object models/ lists, with the same models_info
    entry, each PLY made from models/'s current one where binsight's record says what it was made from."""
    folder = root / "models_eval"
    if not folder.is_dir():
        return
    info_path = folder / "models_info.json"
    info, own = _raw_info(info_path), _raw_info(root / "models" / "models_info.json")
    for obj_id in obj_ids:
        if current_eval_model(root, obj_id) is None:
            raise BinsightError(f"evaluation model of object {obj_id} is missing", file=eval_ply_path(root, obj_id))
        if info.get(obj_id) != own.get(obj_id):
            raise BinsightError("differs from models/models_info.json", file=info_path, field=str(obj_id))


def _gt_info_agrees(sc: Path, gt: dict[int, list[dict[str, Any]]]) -> None:
    """scene_gt_info.json (training and validation read visib_fract and the boxes) has each image's entries."""
    path = sc / "scene_gt_info.json"
    if not path.exists():
        raise BinsightError("file not found (bop_toolkit's calc_gt_info.py writes it from scene_gt.json)", file=path)
    info = bop_io.read_scene_gt_info(path)
    for im_id, poses in gt.items():
        n = len(info.get(im_id, []))
        if n != len(poses):
            raise BinsightError(f"{n} entries but scene_gt.json has {len(poses)}", file=path, field=str(im_id))


def _scene_images(sc: Path, cams: dict[int, dict[str, Any]],
                  gt: dict[int, list[dict[str, Any]]]) -> Iterator[tuple[Path, np.ndarray]]:
    """(path, image) of every RGB image (PNG or JPEG), depth map, ideal depth map and mask of the scene."""
    for im_id, cam in cams.items():
        rgb = bop_io.rgb_path(sc, im_id)
        yield rgb, bop_io.read_rgb(rgb)
        yield bop_io.depth_path(sc, im_id), bop_io.read_depth_png(bop_io.depth_path(sc, im_id), cam["depth_scale"])
        exr = bop_io.depth_gt_path(sc, im_id)
        if exr.parent.is_dir():  # the folders BOP makes optional: all of one or none of it
            yield exr, bop_io.read_exr(exr)
        for gt_idx in range(len(gt.get(im_id, []))):
            for visib in (False, True):
                path = bop_io.mask_path(sc, im_id, gt_idx, visib)
                if path.parent.is_dir():
                    yield path, bop_io.read_mask(path)


def check_scene(sc: Path) -> SceneSummary:
    """Reads one scene folder's JSON files and images and checks that they agree with each other."""
    cams_path, gt_path = sc / "scene_camera.json", sc / "scene_gt.json"
    cams = bop_io.read_scene_camera(cams_path)
    if not cams:
        raise BinsightError("no images", file=cams_path)
    gt = bop_io.read_scene_gt(gt_path)
    for im_id in gt:
        if im_id not in cams:
            raise BinsightError("image id not in scene_camera.json", file=gt_path, field=str(im_id))
    _gt_info_agrees(sc, gt)
    first: tuple[int, int, Path] | None = None
    for path, img in _scene_images(sc, cams, gt):
        h, w = img.shape[:2]
        if first is None:
            first = (w, h, path)
        elif (w, h) != first[:2]:
            raise BinsightError(f"{w}x{h}, but {first[2]} is {first[0]}x{first[1]}", file=path, field="size")
    assert first is not None  # every image has an RGB image
    return SceneSummary(sorted(cams), sum(len(v) for v in gt.values()), first[0], first[1])


def check_dataset(root: str | Path) -> DatasetSummary:
    root = Path(root)
    if not root.is_dir():
        raise BinsightError("dataset folder not found", file=root)
    s = DatasetSummary()
    info_path = root / "models" / "models_info.json"
    s.models = sorted(bop_io.read_models_info(info_path))
    for obj_id in s.models:
        ply = root / "models" / f"obj_{obj_id:06d}.ply"
        if not ply.is_file():
            raise BinsightError(f"model of object {obj_id} listed in {info_path} is missing", file=ply)
    check_eval_models(root, s.models)
    for obj_id in s.models:  # binsight's own file (`binsight cad`): a BOP dataset from elsewhere has none
        if bop_io.keypoints_path(root, obj_id).exists():
            bop_io.read_keypoints(bop_io.keypoints_path(root, obj_id))
    if (root / "camera.json").exists():
        bop_io.read_camera(root / "camera.json")
    for split in sorted(p for p in root.iterdir() if p.is_dir() and p.name not in ("models", "models_eval")):
        scenes = sorted(p for p in split.iterdir() if p.is_dir() and p.name.isdigit())
        if not scenes:
            continue
        s.scenes[split.name] = len(scenes)
        for sc in scenes:
            cams = bop_io.read_scene_camera(sc / "scene_camera.json")
            gt = bop_io.read_scene_gt(sc / "scene_gt.json")
            s.unposed += sum("cam_R_w2c" not in c for c in cams.values())
            for poses in gt.values():
                for i, p in enumerate(poses):
                    if p["obj_id"] not in s.models:
                        raise BinsightError(
                            f"obj_id {p['obj_id']} is not in models_info.json", file=sc / "scene_gt.json", field=str(i)
                        )
            r = check_scene(sc)
            s.images += len(r.im_ids)
            s.instances += r.n_gt
    return s
