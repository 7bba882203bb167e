"""Validation of a whole BOP dataset folder with both readers (Python and rust_core)."""

from __future__ import annotations

import hashlib
import json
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


def _sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def check_eval_models(root: Path, obj_ids: list[int]) -> None:
    """models_eval/ (optional in BOP) must hold every object models/ lists, with the same models_info
    entry, and, where the intake report names the pair, the PLY made from models/'s current one."""
    folder = root / "models_eval"
    if not folder.is_dir():
        return
    info_path = folder / "models_info.json"
    bop_io.read_models_info(info_path)  # refuses a malformed one, naming the field
    info, own = json.loads(info_path.read_text()), json.loads((root / "models" / "models_info.json").read_text())
    for obj_id in obj_ids:
        ply = folder / f"obj_{obj_id:06d}.ply"
        if not ply.is_file():
            raise BinsightError(f"evaluation model of object {obj_id} is missing", file=ply)
        report = root / "models" / f"obj_{obj_id:06d}_intake.json"
        try:
            rec = json.loads(report.read_text()).get("eval_model") if report.is_file() else None
        except json.JSONDecodeError as e:
            raise BinsightError(f"not valid JSON: {e}", file=report) from None
        if isinstance(rec, dict) and (
            rec.get("sha256") != _sha256(ply) or rec.get("model_sha256") != _sha256(root / "models" / ply.name)
        ):
            raise BinsightError(
                f"was not made from models/{ply.name} as it is now (an interrupted or older intake); run "
                "`binsight cad` for the object again", file=ply)
        if info.get(str(obj_id)) != own[str(obj_id)]:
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
