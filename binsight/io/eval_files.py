"""models_eval/'s files and whether they still belong to models/'s.

Beside each evaluation model binsight writes a record (`obj_NNNNNN_eval.json`: how it was made, the
SHA-256 of its PLY and of the models/ PLY it was made from), so a pair left unmatched by an
interrupted re-intake is refused rather than scored. A models_eval/ PLY without a record (a BOP
dataset made elsewhere) is taken as it is, as bop_toolkit takes it.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path
from typing import Any

from binsight.io.errors import BinsightError


def eval_ply_path(root: Path, obj_id: int) -> Path:
    return Path(root) / "models_eval" / f"obj_{obj_id:06d}.ply"


def eval_record_path(root: Path, obj_id: int) -> Path:
    return Path(root) / "models_eval" / f"obj_{obj_id:06d}_eval.json"


def sha256(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def eval_record(model_ply: bytes, eval_ply: bytes, obj_id: int, made: dict[str, Any]) -> dict[str, Any]:
    return {
        "obj_id": obj_id,
        "model": f"models/obj_{obj_id:06d}.ply",
        "model_sha256": sha256(model_ply),
        "sha256": sha256(eval_ply),
        **made,
    }


def made_from(root: Path, obj_id: int, model_sha256: str) -> bool:
    """Whether models_eval/ holds the object's PLY as binsight's record says it made it from a models/ PLY
    with this SHA-256 (False without a PLY or a record)."""
    ply, rec_path = eval_ply_path(root, obj_id), eval_record_path(root, obj_id)
    if not (ply.is_file() and rec_path.is_file()):
        return False
    try:
        rec = json.loads(rec_path.read_text())
        if not isinstance(rec, dict):
            raise BinsightError("expected a JSON object", file=rec_path)
        return rec.get("model_sha256") == model_sha256 and rec.get("sha256") == sha256(ply.read_bytes())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
        raise BinsightError(f"cannot read the evaluation model's record: {e}", file=rec_path) from None


def current_eval_model(root: Path, obj_id: int) -> Path | None:
    """models_eval/'s PLY of the object if the dataset has one, refusing one that binsight's record says
    was made from another models/ PLY than the one there now; None without one."""
    ply = eval_ply_path(root, obj_id)
    if not ply.is_file():
        if (Path(root) / "models_eval" / "models_info.json").is_file():  # the folder is there: every model must be
            raise BinsightError(f"evaluation model of object {obj_id} is missing (models_eval/ lists it)", file=ply)
        return None
    if not eval_record_path(root, obj_id).is_file():
        return ply
    model = Path(root) / "models" / f"obj_{obj_id:06d}.ply"
    try:
        model_sha = sha256(model.read_bytes())
    except OSError:
        model_sha = ""
    if not made_from(root, obj_id, model_sha):
        raise BinsightError(
            f"was not made from models/obj_{obj_id:06d}.ply as it is now (an interrupted intake?); run "
            "`binsight cad` or `binsight generate` for the dataset again", file=ply)
    return ply
