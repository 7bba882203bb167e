"""`binsight cad`: a CAD file (or an embedded part) in, a BOP models/ folder out.

Everything is computed before anything is written; each file is written atomically.
"""

from __future__ import annotations

import hashlib
import io
import json
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
import trimesh

from binsight.cad.eval_model import EVAL_POINTS, eval_mesh
from binsight.cad.figures import Figures, figures
from binsight.cad.keypoints import keypoints
from binsight.cad.load import check_mesh, load_mesh
from binsight.cad.parts import PARTS, build_part
from binsight.cad.repair import RepairReport, repair_mesh
from binsight.cad.symmetry import Symmetries, detect_symmetries, load_declared
from binsight.cad.units import UnitDecision, decide_units
from binsight.config.schema import CadConfig
from binsight.io import atomic
from binsight.io.errors import BinsightError
from binsight.io.eval_files import eval_ply_path, eval_record, eval_record_path, made_from, sha256


@dataclass
class IntakeResult:
    obj_id: int
    source: str
    mesh: trimesh.Trimesh  # model frame, mm
    units: UnitDecision
    offset_mm: tuple[float, float, float]  # model = scaled file coordinates - offset
    repair: RepairReport
    figures: Figures
    keypoints: np.ndarray  # (n + 1, 3) mm, last = centre
    symmetries: Symmetries


def model_name(obj_id: int) -> str:
    return f"obj_{obj_id:06d}"


def intake(part: str, cfg: CadConfig, obj_id: int = 1, log=print) -> IntakeResult:
    path = Path(part)
    if not path.exists() and part in PARTS:
        mesh = build_part(part)
        source = f"embedded:{part}"
        check_mesh(mesh, source, cfg.max_faces)
        extent = float(np.ptp(mesh.vertices, axis=0).max())
        decision = decide_units(extent, "mm", cfg.plausible_size_mm, source)
    else:
        mesh = load_mesh(path, cfg.max_faces)
        source = str(path)
        extent = float(np.ptp(mesh.vertices, axis=0).max())
        decision = decide_units(extent, cfg.units, cfg.plausible_size_mm, path)
    log(f"units: {decision.reason}")
    mesh = mesh.copy()
    mesh.apply_scale(decision.scale_to_mm)
    mesh, rep = repair_mesh(mesh)
    check_mesh(mesh, source, cfg.max_faces)  # repairs may have removed everything
    log(
        f"repair: merged {rep.vertices_merged} vertices, removed {rep.degenerate_faces_removed} degenerate "
        f"and {rep.duplicate_faces_removed} duplicate faces"
        + (", fixed winding" if rep.winding_fixed else "")
    )
    for w in rep.warnings:
        log(f"warning: {w}")
    lo, hi = mesh.bounds
    centre = (lo + hi) / 2.0
    mesh.apply_translation(-centre)
    figs = figures(mesh)
    if cfg.symmetry == "auto":
        sym = detect_symmetries(
            mesh, figs.diameter, cfg.symmetry_tolerance, cfg.max_symmetry_order, cfg.surface_samples, cfg.seed
        )
    elif cfg.symmetry == "none":
        sym = Symmetries()
    else:
        sym = load_declared(cfg.symmetry)
    log(f"symmetry: {sym.summary}")
    kp = keypoints(mesh, cfg.n_keypoints, cfg.surface_samples, cfg.seed, sym)
    log(
        f"diameter {figs.diameter:.3f} mm, size "
        + " x ".join(f"{s:.2f}" for s in figs.bbox_size)
        + f" mm, area {figs.area:.1f} mm^2"
        + (f", volume {figs.volume:.1f} mm^3" if figs.volume is not None else ", volume n/a (not watertight)")
    )
    return IntakeResult(
        obj_id=obj_id,
        source=source,
        mesh=mesh,
        units=decision,
        offset_mm=tuple(float(x) for x in centre),
        repair=rep,
        figures=figs,
        keypoints=kp,
        symmetries=sym,
    )


def models_info_entry(res: IntakeResult) -> dict[str, Any]:
    f = res.figures
    entry: dict[str, Any] = {"diameter": f.diameter}
    for i, ax in enumerate("xyz"):
        entry[f"min_{ax}"] = f.bbox_min[i]
    for i, ax in enumerate("xyz"):
        entry[f"size_{ax}"] = f.bbox_size[i]
    entry.update(res.symmetries.to_bop())
    return entry


def ply_bytes(mesh: trimesh.Trimesh) -> bytes:
    buf = io.BytesIO()
    mesh.export(buf, file_type="ply", encoding="binary", vertex_normal=True)
    return buf.getvalue()


def eval_ply_bytes(model_ply: bytes) -> tuple[bytes, dict[str, Any]]:
    """models_eval/'s PLY for a model stored as `model_ply` (binsight/cad/eval_model.py), and how it was made.
    Sampled from the mesh as models/ stores it, so a dataset's even points are the same whether
    validation takes them from models_eval/ or draws them from models/."""
    mesh = trimesh.load(io.BytesIO(model_ply), file_type="ply", process=False)
    em, made = eval_mesh(mesh, EVAL_POINTS, seed=0)
    buf = io.BytesIO()
    em.export(buf, file_type="ply", encoding="binary", vertex_normal=False)
    return buf.getvalue(), made


def _read_json(path: Path) -> dict[str, Any]:
    try:
        return json.loads(path.read_text())
    except json.JSONDecodeError as e:
        raise BinsightError(f"existing file is not valid JSON: {e}", file=path) from None


def write_models(res: IntakeResult, out_dir: str | Path, cfg: CadConfig) -> Path:
    """DIR/models/ (the model, keypoints, intake report, models_info) and DIR/models_eval/.

    Everything is computed before anything is written, and models/models_info.json is written last:
    an object it lists has all its files. Objects already in models/ whose evaluation model is missing
    (a dataset from before models_eval/ existed) get theirs too."""
    out = Path(out_dir)
    models, evals = out / "models", out / "models_eval"
    name = model_name(res.obj_id)
    info_path = models / "models_info.json"
    info: dict[str, Any] = _read_json(info_path) if info_path.exists() else {}
    info[str(res.obj_id)] = models_info_entry(res)
    info = {k: info[k] for k in sorted(info, key=int)}
    src_hash = None
    if not res.source.startswith("embedded:"):
        src_hash = hashlib.sha256(Path(res.source).read_bytes()).hexdigest()
    model_ply = ply_bytes(res.mesh)
    records = {}  # objects whose evaluation model is (re)made: (its PLY, its record)
    # Every `binsight generate` runs the intake again; an evaluation model already made from these bytes stays.
    if not made_from(out, res.obj_id, sha256(model_ply)):
        eval_ply, made = eval_ply_bytes(model_ply)
        records[res.obj_id] = (eval_ply, eval_record(model_ply, eval_ply, res.obj_id, made))
    report = {
        "obj_id": res.obj_id,
        "source": res.source,
        "source_sha256": src_hash,
        "units": asdict(res.units),
        "offset_mm": list(res.offset_mm),
        "offset_note": "model-frame point = file point * scale_to_mm - offset_mm",
        "repair": asdict(res.repair),
        "figures": asdict(res.figures),
        "symmetry": res.symmetries.summary,
        "config": cfg.model_dump(mode="json"),
    }
    keypoints = {
        "obj_id": res.obj_id,
        "units": "mm",
        "frame": "BOP model frame (bounding-box centre at the origin)",
        "keypoints": res.keypoints.tolist(),
        "center_index": len(res.keypoints) - 1,
        "method": f"farthest point sampling of {cfg.surface_samples} surface samples (seed {cfg.seed}) + centre",
    }
    for key in info:  # other listed objects without an evaluation model (a dataset from before models_eval/)
        other = int(key)
        if other == res.obj_id or eval_ply_path(out, other).is_file():
            continue
        other_ply = models / f"{model_name(other)}.ply"
        try:
            other_bytes = other_ply.read_bytes()
        except OSError as e:
            raise BinsightError(f"model of object {other} listed in {info_path} cannot be read: {e}",
                                file=other_ply) from None
        other_eval, other_made = eval_ply_bytes(other_bytes)
        records[other] = (other_eval, eval_record(other_bytes, other_eval, other, other_made))
    for folder in (models, evals):
        try:
            folder.mkdir(parents=True, exist_ok=True)
        except OSError as e:
            raise BinsightError(f"cannot create output folder: {e}", file=folder) from None
    # models_eval/ first, each PLY before its record: an interruption anywhere up to models/models_info.json
    # leaves a record that does not match the files, which is refused, until the intake is run again.
    for obj_id, (ply, record) in sorted(records.items()):
        atomic.write_bytes(eval_ply_path(out, obj_id), ply)
        atomic.write_json(eval_record_path(out, obj_id), record)
    # The same models_info as models/ (the same diameters and symmetries: bop_toolkit's thresholds are ours).
    atomic.write_json(evals / "models_info.json", info)
    atomic.write_bytes(models / f"{name}.ply", model_ply)
    atomic.write_json(models / f"{name}_keypoints.json", keypoints)
    atomic.write_json(models / f"{name}_intake.json", report)
    atomic.write_json(info_path, info)  # last: a listed model has all its files
    return models
