"""Per-scene results of a validation kept beside its report while it runs, so that a killed run resumes at
the scene it was on: each scene's estimates in OUT's sibling `.NAME.scenes/SCENE.json`, under a key of all
that decides them (the validation config, the run's networks and card, the scene's files); the folder is
removed once the report is written. JSON, not pickle: floats round-trip exactly, and nothing runs on load."""

from __future__ import annotations

import hashlib
import json
import shutil
from pathlib import Path
from typing import Any

import numpy as np

from binsight.io import atomic
from binsight.pose.fusion import Estimate

# The card's entries validate itself writes at the end (a run killed after that must still resume).
CARD_WRITTEN_BY_VALIDATE = ("thresholds", "calibration")


def cache_dir(out: Path) -> Path:
    """The folder beside the report that holds the finished scenes."""
    out = out.resolve()  # `--out .` has no name of its own
    return out.with_name(f".{out.name}.scenes")


def _digest(parts: list[Any]) -> str:
    return hashlib.sha256(json.dumps(parts, sort_keys=True, default=str).encode()).hexdigest()


def run_key(settings: dict[str, Any], run: Path | None) -> str:
    """A key for everything of the run but the scenes: the settings and the network files' bytes."""
    files: list[Any] = []
    if run is not None and run.is_dir():
        for f in sorted(run.glob("*.onnx")):
            files.append((f.name, hashlib.sha256(f.read_bytes()).hexdigest()))
        card = run / "model_card.json"
        if card.is_file():
            files.append({k: v for k, v in json.loads(card.read_text()).items() if k not in CARD_WRITTEN_BY_VALIDATE})
    return _digest([settings, files])


def scene_key(key: str, scene_dir: Path) -> str:
    """The run's key and the scene's files (name, size, modification time)."""
    stats = [(str(f.relative_to(scene_dir)), f.stat().st_size, f.stat().st_mtime_ns)
             for f in sorted(scene_dir.rglob("*")) if f.is_file()]
    return _digest([key, stats])


def _estimate(e: Estimate) -> dict[str, Any]:
    return {"R": np.asarray(e.R, float).tolist(), "t": np.asarray(e.t, float).tolist(),
            "confidence": float(e.confidence), "uncertainty": float(e.uncertainty), "rmse": float(e.rmse),
            "inlier_fraction": float(e.inlier_fraction), "views": [int(v) for v in e.views],
            "detections": [int(d) for d in e.detections],
            "support": None if e.support is None else float(e.support)}


def _estimates(items: list[dict[str, Any]]) -> list[Estimate]:
    return [Estimate(**{**d, "R": np.array(d["R"], float), "t": np.array(d["t"], float)}) for d in items]


def save(folder: Path, scene_id: int, key: str, parts: dict[str, Any]) -> None:
    """One finished scene: `parts` maps names to lists of Estimates, dicts of such lists, or floats."""
    def enc(v: Any) -> Any:
        if isinstance(v, list):
            return [_estimate(e) for e in v]
        return {str(k): enc(x) if isinstance(x, list) else float(x) for k, x in v.items()}

    folder.mkdir(parents=True, exist_ok=True)
    atomic.write_json(folder / f"{scene_id:06d}.json", {"key": key, **{k: enc(v) for k, v in parts.items()}})


def load(folder: Path, scene_id: int, key: str) -> dict[str, Any] | None:
    """The scene's parts as saved, or None when absent, unreadable or saved under another key."""
    path = folder / f"{scene_id:06d}.json"
    try:
        saved = json.loads(path.read_text())
    except (OSError, ValueError):
        return None
    if not isinstance(saved, dict) or saved.pop("key", None) != key:
        return None
    try:
        return {"estimates": {m: _estimates(v) for m, v in saved["estimates"].items()},
                "single_view": {int(v): _estimates(x) for v, x in saved["single_view"].items()},
                "ours_by_views": {int(n): _estimates(x) for n, x in saved["ours_by_views"].items()},
                "seconds": {k: float(s) for k, s in saved["seconds"].items()}}
    except (KeyError, TypeError, ValueError, AttributeError):
        return None  # a file of another version: the scene is estimated again


def remove(folder: Path) -> None:
    """The finished scenes, once the report they went into is written."""
    shutil.rmtree(folder, ignore_errors=True)
