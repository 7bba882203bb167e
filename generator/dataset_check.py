"""Validation of a whole BOP dataset folder with both readers (Python and rust_core)."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from generator import bop_io
from generator.errors import BinsightError


@dataclass
class DatasetSummary:
    models: list[int] = field(default_factory=list)
    scenes: dict[str, int] = field(default_factory=dict)  # split -> scene count
    images: int = 0
    instances: int = 0


def _rust_error(e: Exception) -> BinsightError:
    # rust_core messages already start with the file and the field.
    return BinsightError(str(e))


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
    eval_dir = root / "models_eval"  # optional in BOP; where present it must hold every listed model
    if eval_dir.is_dir():
        eval_info = eval_dir / "models_info.json"
        eval_ids = sorted(bop_io.read_models_info(eval_info))
        if eval_ids != s.models:
            raise BinsightError(f"lists objects {eval_ids}, models/ lists {s.models}", file=eval_info)
        for obj_id in s.models:
            ply = eval_dir / f"obj_{obj_id:06d}.ply"
            if not ply.is_file():
                raise BinsightError(f"evaluation model of object {obj_id} is missing", file=ply)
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
