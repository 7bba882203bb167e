"""The entry bop_toolkit's `bop_toolkit_lib/dataset_params.py` needs for a binsight dataset: its object ids,
symmetric ids, scene ids per split, image size and the test split's camera-object distances."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from binsight.io import bop as bop_io
from binsight.io.errors import BinsightError


def _scene_ids(root: Path, split: str) -> list[int]:
    folder = root / split
    return sorted(int(p.name) for p in folder.iterdir() if p.is_dir() and p.name.isdigit()) if folder.is_dir() else []


def _distances(root: Path, scene_ids: list[int]) -> tuple[float, float] | None:
    """Smallest and largest camera-object distance (mm) over the test split's ground truth."""
    d = [float(np.linalg.norm(g["cam_t_m2c"])) for s in scene_ids
         for poses in bop_io.read_scene_gt(root / "test" / f"{s:06d}" / "scene_gt.json").values() for g in poses]
    return (min(d), max(d)) if d else None


def dataset_params_entry(root: str | Path, name: str) -> str:
    """Python lines to paste into dataset_params.py: two dict entries and one branch of get_split_params."""
    root = Path(root)
    info = bop_io.read_models_info(root / "models" / "models_info.json")
    cam = bop_io.read_camera(root / "camera.json")
    symmetric = [i for i, e in sorted(info.items()) if len(e["symmetries_discrete"]) or len(e["symmetries_continuous"])]
    splits = {"train": _scene_ids(root, "train_pbr"), "test": _scene_ids(root, "test")}
    if not any(splits.values()):
        raise BinsightError("no scenes in train_pbr/ or test/", file=root)
    dist = _distances(root, splits["test"])
    lines = [
        "# get_model_params(): one entry in each of the two dicts",
        f'    "{name}": {sorted(info)},  # obj_ids',
        f'    "{name}": {symmetric},  # symmetric_obj_ids',
        "",
        "# get_split_params(): one branch before its final `else`",
        f'    elif dataset_name == "{name}":',
        f"        p[\"scene_ids\"] = {{\"train\": {splits['train']}, \"test\": {splits['test']}}}[split]",
        f"        p[\"im_size\"] = ({cam['width']}, {cam['height']})",
    ]
    if dist is not None:
        lines += [
            '        if split == "test":',
            f'            p["depth_range"] = ({dist[0]:.2f}, {dist[1]:.2f})  # camera-object distances (mm)',
            '            p["azimuth_range"] = (0, 2 * math.pi)',
            '            p["elev_range"] = (0, 0.5 * math.pi)  # the views look down into the bin',
        ]
    return "\n".join(lines) + "\n"
