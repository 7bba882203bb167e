"""Validation of a whole BOP dataset folder with both readers (Python and rust_core)."""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from generator import bop_io
from generator.errors import BinsightError
from generator.eval_files import current_eval_model, eval_ply_path


@dataclass
class DatasetSummary:
    models: list[int] = field(default_factory=list)
    scenes: dict[str, int] = field(default_factory=dict)  # split -> scene count
    images: int = 0
    instances: int = 0


def _rust_error(e: Exception) -> BinsightError:
    # rust_core messages already start with the file and the field.
    return BinsightError(str(e))


def _raw_info(path: Path) -> dict[int, Any]:
    bop_io.read_models_info(path)  # refuses a malformed one, naming the field
    return {int(k): v for k, v in json.loads(path.read_text()).items()}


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


def check_dataset(root: str | Path) -> DatasetSummary:
    import rust_core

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
            for im_id in cams:
                if "cam_R_w2c" not in cams[im_id]:
                    raise BinsightError("no cam_R_w2c/cam_t_w2c", file=sc / "scene_camera.json", field=str(im_id))
            for poses in gt.values():
                for i, p in enumerate(poses):
                    if p["obj_id"] not in s.models:
                        raise BinsightError(
                            f"obj_id {p['obj_id']} is not in models_info.json", file=sc / "scene_gt.json", field=str(i)
                        )
            try:
                r = rust_core.check_scene(sc)
            except (ValueError, OSError) as e:
                raise _rust_error(e) from None
            s.images += len(r["im_ids"])
            s.instances += r["n_gt"]
    return s
