"""The part a run estimates, as every method needs it: mesh, keypoints, symmetries, ICP samples and
the evaluation points, read from a dataset's models/ (BOP models_info.json and obj_OBJ_ID.ply)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import trimesh

import rust_core
from binsight.cad.load import read_model
from binsight.cad.model_points import eval_points
from binsight.io import bop as bop_io
from binsight.io.errors import BinsightError


@dataclass
class ObjectModel:
    """One part of a dataset's models/, with what estimation and scoring read of it."""

    obj_id: int
    diameter: float
    keypoints: np.ndarray
    points: np.ndarray  # evenly spread over the surface, for ADD and the principal axes (binsight/cad/model_points.py)
    index: rust_core.ModelIndex  # dense samples with normals, for ICP
    symmetries: dict | None
    error_type: str
    mesh: trimesh.Trimesh


def load_object(data: Path, obj_id: int, keypoints: np.ndarray | None, error_pref: str) -> ObjectModel:
    """Object `obj_id` of DATA/models; `keypoints` None: the dataset's own keypoints file."""
    info = bop_io.read_models_info(data / "models" / "models_info.json")
    if obj_id not in info:
        raise BinsightError(f"object {obj_id} not in models_info.json", file=data / "models" / "models_info.json")
    mesh = read_model(data / "models" / f"obj_{obj_id:06d}.ply")
    if keypoints is None:
        keypoints = bop_io.read_keypoints(bop_io.keypoints_path(data, obj_id))[0]
    pts, fi = trimesh.sample.sample_surface_even(mesh, 20_000, seed=0)
    normals = mesh.face_normals[fi]
    e = info[obj_id]
    sym = None
    if e["symmetries_discrete"] or e["symmetries_continuous"]:
        sym = {
            "symmetries_discrete": [m.reshape(-1).tolist() for m in e["symmetries_discrete"]],
            "symmetries_continuous": [{"axis": s["axis"].tolist(), "offset": s["offset"].tolist()}
                                      for s in e["symmetries_continuous"]],
        }
    error_type = error_pref if error_pref != "auto" else auto_error_type(e)
    return ObjectModel(obj_id, e["diameter"], np.asarray(keypoints, float), eval_points(data, obj_id, mesh),
                       rust_core.ModelIndex(pts, normals), sym, error_type, mesh)


def auto_error_type(info: dict) -> str:
    """ADD for a part without symmetry, ADD minimised over the group for discrete symmetries (ADI
    forgives the gear upside down, its hub on the wrong face), ADI where a continuous symmetry makes
    the group infinite."""
    if info["symmetries_continuous"]:
        return "adi"
    return "add_sym" if info["symmetries_discrete"] else "add"




def load_run_object(data: Path, card: dict, error_pref: str, card_file: Path | None = None) -> ObjectModel:
    """The part of a run's model card, from DATA/models; a dataset of another part is refused (the card
    records the object id and the diameter the network was trained for)."""
    obj = load_object(data, int(card["obj_id"]), np.asarray(card["keypoints_mm"], float), error_pref)
    want = float(card["diameter_mm"])
    if abs(obj.diameter - want) > 1e-3 * max(want, 1.0):
        info = data / "models" / "models_info.json"
        raise BinsightError(f"the run was trained for another part: object {obj.obj_id} is {want:.3f} mm across "
                            f"here and {obj.diameter:.3f} mm in {info}",
                            file=card_file or info, field="diameter_mm" if card_file else f"{obj.obj_id}.diameter")
    return obj
