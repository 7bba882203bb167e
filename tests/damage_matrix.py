"""The damaged-file matrix: every file a command reads, each way it can be damaged, through each command
that reads it. A case is handled when the command exits 2 with one line naming the damaged file, no
traceback, and no output folder (nothing half-written); a missing optional file (BOP leaves it out) is
handled when the command goes on (exit 0). bench/bench_damaged_files.py prints the whole matrix;
tests/test_damaged_files.py runs a sample of it."""

from __future__ import annotations

import contextlib
import io
import json
import shutil
import traceback
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
from synthetic_bop import make_dataset

from binsight.cli.main import main

SCENE = "data/test/000000"
TRAIN = "data/train_pbr/000000"

# file kind -> its path in the fixture (a dataset at data/ with both splits, an exported run at run/)
FILES = {
    "rgb PNG": f"{SCENE}/rgb/000000.png",
    "depth PNG": f"{SCENE}/depth/000000.png",
    "depth_gt EXR": f"{SCENE}/depth_gt/000000.exr",
    "mask PNG": f"{SCENE}/mask/000000_000000.png",
    "mask_visib PNG": f"{SCENE}/mask_visib/000000_000000.png",
    "scene_camera.json": f"{SCENE}/scene_camera.json",
    "scene_gt.json": f"{SCENE}/scene_gt.json",
    "scene_gt_info.json": f"{SCENE}/scene_gt_info.json",
    "camera.json": "data/camera.json",
    "models_info.json": "data/models/models_info.json",
    "model PLY": "data/models/obj_000001.ply",
    "models_eval PLY": "data/models_eval/obj_000001.ply",
    "keypoints JSON": "data/models/obj_000001_keypoints.json",
    "train rgb PNG": f"{TRAIN}/rgb/000000.png",
    "train mask_visib PNG": f"{TRAIN}/mask_visib/000000_000000.png",
    "train scene_gt.json": f"{TRAIN}/scene_gt.json",
    "train scene_gt_info.json": f"{TRAIN}/scene_gt_info.json",
    "train scene_camera.json": f"{TRAIN}/scene_camera.json",
    "model_card.json": "run/model_card.json",
    "keypoints.onnx": "run/keypoints.onnx",
    "detector.onnx": "run/detector.onnx",
    "checkpoint.pt": "run/checkpoint.pt",
    "config YAML": "config.yaml",
}

# which commands read which files (a command not reading a file has no case for it)
TEST_FILES = [k for k in FILES if not k.startswith("train ") and k not in ("model_card.json", "keypoints.onnx",
                                                                            "detector.onnx", "checkpoint.pt")]
READS = {
    "check": [*TEST_FILES, *(k for k in FILES if k.startswith("train "))],
    # validate reads depth_gt only with validate.depth=ideal, and the part's keypoints from the run's card
    "validate": [k for k in TEST_FILES if k not in ("depth_gt EXR", "mask PNG", "camera.json", "keypoints JSON")]
    + ["model_card.json", "keypoints.onnx", "detector.onnx"],
    "estimate": ["rgb PNG", "depth PNG", "scene_camera.json", "models_info.json", "model PLY", "model_card.json",
                 "keypoints.onnx", "detector.onnx", "config YAML"],
    "train": ["train rgb PNG", "train mask_visib PNG", "train scene_gt.json", "train scene_gt_info.json",
              "train scene_camera.json", "models_info.json", "keypoints JSON", "config YAML"],
    "export": ["checkpoint.pt"],
}
for _c in READS.values():
    _c[:] = [k for k in _c if k != "config YAML"] + ["config YAML"]
READS["check"].remove("config YAML")  # check and export take no config
READS["export"].remove("config YAML")

# BOP leaves these folders out of a dataset (and a dataset from elsewhere has no keypoints file): a
# command must then go on without them
OPTIONAL = {"depth_gt EXR", "mask PNG", "mask_visib PNG", "models_eval PLY"}
# Damages a command reads correctly: a 16-bit RGB PNG is read as 8-bit, a depth EXR's first channel is
# its depth (Blender writes the Z pass into all three), a dataset without keypoints files or camera.json
# (scene_camera.json has each image's K) is a BOP one
TOLERATED = {("rgb PNG", "wrong dtype"), ("train rgb PNG", "wrong dtype"), ("depth_gt EXR", "wrong dtype"),
             ("keypoints JSON", "missing", "check"), ("camera.json", "missing", "check")}


def _rw_json(path: Path, edit: Callable[[dict], None]) -> None:
    d = json.loads(path.read_text())
    edit(d)
    path.write_text(json.dumps(d))  # json writes NaN as a bare NaN, as a careless writer would


def _first(d: dict) -> dict:
    return d[next(iter(d))]


def _image(path: Path, change: str) -> None:
    """Half the size, or another sample type: 8 <-> 16 bit PNG, a 3-channel EXR for a depth one."""
    img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if change == "size":
        img = img[: img.shape[0] // 2, : img.shape[1] // 2]
    elif img.dtype == np.uint8:
        img = img.astype(np.uint16) * 257
    elif img.dtype == np.uint16:
        img = (img // 257).astype(np.uint8)
    else:
        img = np.dstack([img] * 3).astype(np.float32)
    cv2.imwrite(str(path), img)


def _garbage(path: Path) -> None:
    n = max(path.stat().st_size, 64)
    path.write_bytes(np.random.default_rng(0).integers(0, 256, n, dtype=np.uint8).tobytes())


BYTES: dict[str, Callable[[Path], None]] = {
    "missing": lambda p: p.unlink(),
    "empty": lambda p: p.write_bytes(b""),
    "truncated": lambda p: p.write_bytes(p.read_bytes()[: p.stat().st_size // 2]),
    "garbage": _garbage,
}
IMAGE: dict[str, Callable[[Path], None]] = {"wrong size": lambda p: _image(p, "size"),
                                             "wrong dtype": lambda p: _image(p, "dtype")}
JSON: dict[str, dict[str, Callable[[Path], None]]] = {
    "scene_camera.json": {
        "K of 8 numbers": lambda p: _rw_json(p, lambda d: _first(d).update(cam_K=_first(d)["cam_K"][:8])),
        "NaN in K": lambda p: _rw_json(p, lambda d: _first(d)["cam_K"].__setitem__(0, float("nan"))),
        "depth_scale 0": lambda p: _rw_json(p, lambda d: _first(d).update(depth_scale=0)),
        "depth_scale < 0": lambda p: _rw_json(p, lambda d: _first(d).update(depth_scale=-1.0)),
        "inf in a camera pose": lambda p: _rw_json(p, lambda d: _first(d)["cam_t_w2c"].__setitem__(0, float("inf"))),
    },
    "scene_gt.json": {
        "NaN in a pose": lambda p: _rw_json(p, lambda d: _first(d)[0]["cam_t_m2c"].__setitem__(2, float("nan"))),
        "not a rotation": lambda p: _rw_json(p, lambda d: _first(d)[0].update(cam_R_m2c=[1, 0, 0, 0, 1, 0, 0, 0, 0])),
        "object id not in models": lambda p: _rw_json(p, lambda d: [g.update(obj_id=99) for v in d.values()
                                                                    for g in v]),
        "image ids not the camera's": lambda p: _rw_json(p, lambda d: d.update({"77": d.pop(next(iter(d)))})),
    },
    "scene_gt_info.json": {
        "fewer entries than scene_gt": lambda p: _rw_json(p, lambda d: _first(d).pop()),
        "NaN visib_fract": lambda p: _rw_json(p, lambda d: _first(d)[0].update(visib_fract=float("nan"))),
    },
    "camera.json": {
        "NaN fx": lambda p: _rw_json(p, lambda d: d.update(fx=float("nan"))),
        "width 0": lambda p: _rw_json(p, lambda d: d.update(width=0)),
    },
    "models_info.json": {
        "negative diameter": lambda p: _rw_json(p, lambda d: _first(d).update(diameter=-1.0)),
        "NaN in a symmetry": lambda p: _rw_json(p, lambda d: _first(d).update(
            symmetries_discrete=[[float("nan")] * 16])),
        "other object id": lambda p: _rw_json(p, lambda d: d.update({"7": d.pop(next(iter(d)))})),
    },
    "keypoints JSON": {
        "NaN keypoint": lambda p: _rw_json(p, lambda d: d["keypoints"][0].__setitem__(0, float("nan"))),
        "keypoints of 2 numbers": lambda p: _rw_json(p, lambda d: d.update(keypoints=[k[:2] for k in d["keypoints"]])),
    },
    "model_card.json": {
        "another part's diameter": lambda p: _rw_json(p, lambda d: d.update(diameter_mm=d["diameter_mm"] * 2)),
        "keypoints of another count": lambda p: _rw_json(p, lambda d: d.update(keypoints_mm=d["keypoints_mm"][:3])),
        "NaN threshold": lambda p: _rw_json(p, lambda d: d.update(thresholds={"accept": float("nan"), "review": 0.1})),
    },
    "config YAML": {
        "not UTF-8": lambda p: p.write_bytes(b"validate:\n  views: \xff\n"),
        "unknown key": lambda p: p.write_text("validate:\n  viewz: 3\n"),
        "out of range": lambda p: p.write_text("validate:\n  min_visib_fract: 7\n"),
    },
}
JSON["train scene_gt.json"] = JSON["scene_gt.json"]
JSON["train scene_camera.json"] = JSON["scene_camera.json"]
JSON["train scene_gt_info.json"] = JSON["scene_gt_info.json"]


def damages(kind: str) -> dict[str, Callable[[Path], None]]:
    """Every damage that applies to a file of this kind."""
    out = dict(BYTES)
    if kind == "config YAML":  # an empty YAML file is a valid config of defaults
        out = {k: v for k, v in out.items() if k not in ("empty", "truncated")}
    if kind.endswith(("PNG", "EXR")):
        out.update(IMAGE)
    if kind in OPTIONAL:
        out["folder left out"] = lambda p: shutil.rmtree(p.parent)
    out.update(JSON.get(kind, {}))
    return out


def cases() -> list[tuple[str, str, str]]:
    """(command, file kind, damage) of the whole matrix."""
    return [(cmd, kind, dmg) for cmd, kinds in READS.items() for kind in kinds for dmg in damages(kind)]


def make_fixture(root: Path) -> Path:
    """A dataset with a test and a train_pbr scene of the bracket, and the kept bracket network exported."""
    make_dataset(root / "data", n_scenes=1, n_views=2, size=(320, 256), split="test", n_instances=3, seed=4)
    make_dataset(root / "data", n_scenes=1, n_views=2, size=(320, 256), split="train_pbr", n_instances=3, seed=5)
    (root / "run").mkdir()
    kept = Path(__file__).resolve().parents[1] / "bench" / "networks" / "bracket_84" / "checkpoint.pt"
    shutil.copy(kept, root / "run" / "checkpoint.pt")
    from binsight.infer.export import export_run

    with contextlib.redirect_stdout(io.StringIO()):
        export_run(root / "run")
    (root / "config.yaml").write_text("validate:\n  views: 2\n")
    return root


@dataclass
class Outcome:
    command: str
    kind: str
    damage: str
    rc: int | None  # None: an exception escaped
    handled: bool
    why: str  # what was wrong, when not handled


def argv(cmd: str, root: Path, out: Path) -> list[str]:
    cfg = ["--config", str(root / "config.yaml")]
    return {
        "check": ["check", "--data", str(root / "data")],
        "validate": ["validate", "--data", str(root / "data"), "--run", str(root / "run"), "--out", str(out),
                     "--no-baselines", *cfg, "--set", "validate.write_thresholds=false"],
        "estimate": ["estimate", "--run", str(root / "run"), "--scene", str(root / SCENE), "--out", str(out), *cfg],
        "train": ["train", "--data", str(root / "data"), "--out", str(out), *cfg, "--set", "train.keypoints.steps=1",
                  "--set", "train.detector.steps=1", "--set", "train.keypoints.batch_size=2",
                  "--set", "train.detector.batch_size=2"],
        "export": ["export", "--run", str(root / "run")],
    }[cmd]


def _files(folder: Path) -> dict[str, tuple[int, int]]:
    return {p.name: (p.stat().st_size, p.stat().st_mtime_ns) for p in folder.iterdir()} if folder.is_dir() else {}


def run_case(fixture: Path, work: Path, cmd: str, kind: str, damage: str) -> Outcome:
    """The case on a fresh copy of the fixture."""
    shutil.rmtree(work, ignore_errors=True)
    shutil.copytree(fixture, work)
    path = work / FILES[kind]
    damages(kind)[damage](path)
    out = work / "out"
    run_before = _files(work / "run")
    err = io.StringIO()
    rc: int | None
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        try:
            rc = main(argv(cmd, work, out))
        except SystemExit as e:
            rc = int(e.code) if isinstance(e.code, int) else 1
        except Exception:  # an escaped exception is a traceback at the command line
            traceback.print_exc(file=err)
            rc = None
    text = err.getvalue()
    if damage == "folder left out" or {(kind, damage), (kind, damage, cmd)} & TOLERATED:
        ok = rc == 0 and "Traceback" not in text
        return Outcome(cmd, kind, damage, rc, ok, "" if ok else f"should go on: rc {rc}; {text.strip()[-300:]}")
    why = []
    if rc is None or "Traceback" in text:
        why.append("traceback: " + text.strip().splitlines()[-1][:200] if text.strip() else "traceback")
    elif rc == 0:
        why.append("exit 0")
    elif rc != 2:
        why.append(f"exit {rc}")
    if rc not in (None, 0) and path.name not in text:
        why.append("file not named: " + text.strip()[-200:])
    if rc not in (None, 0) and (out.exists() or _files(work / "run") != run_before):
        why.append("output written")
    return Outcome(cmd, kind, damage, rc, not why, "; ".join(why))
