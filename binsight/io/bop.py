"""BOP dataset files in Python (bop_toolkit's docs/bop_datasets_format.md): mm, OpenCV camera frame.

In memory a pose or camera is a dict of numpy arrays: cam_K (3, 3), cam_R_w2c (3, 3), cam_t_w2c (3,),
cam_R_m2c (3, 3), cam_t_m2c (3,). Readers check every field and raise BinsightError naming the file
and the field; writers are atomic. rust_core reads and writes the same files with the same checks.
"""

from __future__ import annotations

import json
import re
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from binsight.io import atomic
from binsight.io.errors import BinsightError

RESULTS_HEADER = "scene_id,im_id,obj_id,score,R,t,time"


# --- paths ------------------------------------------------------------------------------------
RGB_SUFFIXES = (".png", ".jpg", ".jpeg")  # BOP: PNG, or JPEG for the PBR splits


def rgb_path(scene_dir: Path, im_id: int, suffix: str | None = None) -> Path:
    """rgb/IM_ID with `suffix`; without one, the file there is (PNG, else JPEG), else the PNG's name."""
    base = Path(scene_dir) / "rgb" / f"{im_id:06d}"
    if suffix is not None:
        return base.with_suffix(suffix)
    return next((base.with_suffix(s) for s in RGB_SUFFIXES if base.with_suffix(s).is_file()), base.with_suffix(".png"))


def depth_path(scene_dir: Path, im_id: int) -> Path:
    return Path(scene_dir) / "depth" / f"{im_id:06d}.png"


def depth_gt_path(scene_dir: Path, im_id: int) -> Path:
    return Path(scene_dir) / "depth_gt" / f"{im_id:06d}.exr"


def mask_path(scene_dir: Path, im_id: int, gt_idx: int, visib: bool) -> Path:
    return Path(scene_dir) / ("mask_visib" if visib else "mask") / f"{im_id:06d}_{gt_idx:06d}.png"


# --- checked JSON -------------------------------------------------------------------------------
def read_utf8(path: Path) -> str:
    """A text file's content; refused, naming the first bad byte, unless it is UTF-8."""
    try:
        return path.read_text(encoding="utf-8")
    except UnicodeDecodeError as e:
        raise BinsightError(f"not UTF-8 text: byte 0x{e.object[e.start]:02x} at offset {e.start}", file=path) from None


def read_json(path: str | Path) -> Any:
    path = Path(path)
    if not path.is_file():
        raise BinsightError("file not found", file=path)
    text = read_utf8(path)
    try:
        return json.loads(text)
    except json.JSONDecodeError as e:
        # The parser stops at the end of the text for a cut file; an open string also means cut.
        cut = e.pos >= len(text.rstrip()) or e.msg.startswith("Unterminated string")
        what = "truncated JSON" if cut else "malformed JSON"
        raise BinsightError(f"{what}: {e.msg} at line {e.lineno} column {e.colno}", file=path) from None


class _Checker:
    def __init__(self, file: Path):
        self.file = file

    def fail(self, field: str, msg: str) -> BinsightError:
        return BinsightError(msg, file=self.file, field=field)

    def obj(self, v: Any, field: str) -> dict:
        if not isinstance(v, dict):
            raise self.fail(field, f"expected an object, got {type(v).__name__}")
        return v

    def get(self, d: dict, key: str, field: str) -> Any:
        if key not in d:
            raise self.fail(f"{field}.{key}" if field else key, "missing")
        return d[key]

    def number(self, v: Any, field: str) -> float:
        if isinstance(v, bool) or not isinstance(v, int | float):
            raise self.fail(field, f"expected a number, got {v!r}")
        if not np.isfinite(v):
            raise self.fail(field, "not finite")
        return float(v)

    def uint(self, v: Any, field: str) -> int:
        if isinstance(v, bool) or not isinstance(v, int) or v < 0:
            raise self.fail(field, f"expected a non-negative integer, got {v!r}")
        return int(v)

    def numbers(self, v: Any, field: str, n: int) -> np.ndarray:
        if not isinstance(v, list):
            raise self.fail(field, f"expected {n} numbers, got {type(v).__name__}")
        if len(v) != n:
            raise self.fail(field, f"expected {n} numbers, got {len(v)}")
        return np.array([self.number(x, f"{field}[{i}]") for i, x in enumerate(v)])

    def rotation(self, v: Any, field: str) -> np.ndarray:
        R = self.numbers(v, field, 9).reshape(3, 3)
        if np.abs(R.T @ R - np.eye(3)).max() > 1e-4 or np.linalg.det(R) < 0:
            raise self.fail(field, "not a rotation matrix (R^T R != I or det < 0)")
        return R

    def ids(self, root: Any) -> list[tuple[int, Any]]:
        d = self.obj(root, "")
        out = []
        for k, v in d.items():
            if not k.isdigit():
                raise self.fail(k, f"key '{k}' is not a non-negative integer id")
            out.append((int(k), v))
        return sorted(out, key=lambda kv: kv[0])


def _flat(a: np.ndarray) -> list[float]:
    return [float(x) for x in np.asarray(a, dtype=np.float64).reshape(-1)]


# --- camera.json ---------------------------------------------------------------------------------
def read_camera(path: str | Path) -> dict[str, Any]:
    c = _Checker(Path(path))
    d = c.obj(read_json(path), "")
    out: dict[str, Any] = {}
    for k in ("width", "height"):
        v = c.uint(c.get(d, k, ""), k)
        if not 0 < v <= 65536:
            raise c.fail(k, f"image size {v} out of range 1..65536")
        out[k] = v
    for k in ("fx", "fy", "cx", "cy", "depth_scale"):
        out[k] = c.number(c.get(d, k, ""), k)
    if out["fx"] <= 0 or out["fy"] <= 0:
        raise c.fail("fx", "focal lengths must be positive")
    if out["depth_scale"] <= 0:
        raise c.fail("depth_scale", "must be positive")
    return out


def write_camera(path: str | Path, cam: dict[str, Any]) -> None:
    keys = ("width", "height", "fx", "fy", "cx", "cy", "depth_scale")
    atomic.write_json(path, {k: (int(cam[k]) if k in ("width", "height") else float(cam[k])) for k in keys})


# --- scene_camera.json ---------------------------------------------------------------------------
def read_scene_camera(path: str | Path) -> dict[int, dict[str, Any]]:
    c = _Checker(Path(path))
    out = {}
    for im_id, v in c.ids(read_json(path)):
        f = str(im_id)
        d = c.obj(v, f)
        e: dict[str, Any] = {"cam_K": c.numbers(c.get(d, "cam_K", f), f"{f}.cam_K", 9).reshape(3, 3)}
        e["depth_scale"] = c.number(d.get("depth_scale", 1.0), f"{f}.depth_scale")
        if e["depth_scale"] <= 0:
            raise c.fail(f"{f}.depth_scale", "must be positive")
        if ("cam_R_w2c" in d) != ("cam_t_w2c" in d):
            raise c.fail(f, "cam_R_w2c and cam_t_w2c must be given together")
        if "cam_R_w2c" in d:
            e["cam_R_w2c"] = c.rotation(d["cam_R_w2c"], f"{f}.cam_R_w2c")
            e["cam_t_w2c"] = c.numbers(d["cam_t_w2c"], f"{f}.cam_t_w2c", 3)
        out[im_id] = e
    return out


def write_scene_camera(path: str | Path, cams: dict[int, dict[str, Any]]) -> None:
    root = {}
    for im_id in sorted(cams):
        e = cams[im_id]
        d: dict[str, Any] = {"cam_K": _flat(e["cam_K"]), "depth_scale": float(e["depth_scale"])}
        if "cam_R_w2c" in e:
            d["cam_R_w2c"] = _flat(e["cam_R_w2c"])
            d["cam_t_w2c"] = _flat(e["cam_t_w2c"])
        root[str(im_id)] = d
    atomic.write_json(path, root)


# --- scene_gt.json / scene_gt_info.json ----------------------------------------------------------
def read_scene_gt(path: str | Path) -> dict[int, list[dict[str, Any]]]:
    c = _Checker(Path(path))
    out = {}
    for im_id, v in c.ids(read_json(path)):
        if not isinstance(v, list):
            raise c.fail(str(im_id), "expected a list of poses")
        poses = []
        for i, p in enumerate(v):
            f = f"{im_id}[{i}]"
            d = c.obj(p, f)
            poses.append(
                {
                    "cam_R_m2c": c.rotation(c.get(d, "cam_R_m2c", f), f"{f}.cam_R_m2c"),
                    "cam_t_m2c": c.numbers(c.get(d, "cam_t_m2c", f), f"{f}.cam_t_m2c", 3),
                    "obj_id": c.uint(c.get(d, "obj_id", f), f"{f}.obj_id"),
                }
            )
        out[im_id] = poses
    return out


def write_scene_gt(path: str | Path, gt: dict[int, list[dict[str, Any]]]) -> None:
    root = {
        str(im_id): [
            {"cam_R_m2c": _flat(p["cam_R_m2c"]), "cam_t_m2c": _flat(p["cam_t_m2c"]), "obj_id": int(p["obj_id"])}
            for p in gt[im_id]
        ]
        for im_id in sorted(gt)
    }
    atomic.write_json(path, root)


GT_INFO_COUNTS = ("px_count_all", "px_count_valid", "px_count_visib")


def read_scene_gt_info(path: str | Path) -> dict[int, list[dict[str, Any]]]:
    c = _Checker(Path(path))
    out = {}
    for im_id, v in c.ids(read_json(path)):
        if not isinstance(v, list):
            raise c.fail(str(im_id), "expected a list of entries")
        entries = []
        for i, p in enumerate(v):
            f = f"{im_id}[{i}]"
            d = c.obj(p, f)
            e: dict[str, Any] = {}
            for k in ("bbox_obj", "bbox_visib"):
                b = c.numbers(c.get(d, k, f), f"{f}.{k}", 4)
                if np.any(b != np.round(b)):
                    raise c.fail(f"{f}.{k}", "expected integers")
                e[k] = [int(x) for x in b]
            for k in GT_INFO_COUNTS:
                e[k] = c.uint(c.get(d, k, f), f"{f}.{k}")
            e["visib_fract"] = c.number(c.get(d, "visib_fract", f), f"{f}.visib_fract")
            if not 0.0 <= e["visib_fract"] <= 1.0:
                raise c.fail(f"{f}.visib_fract", "outside [0, 1]")
            entries.append(e)
        out[im_id] = entries
    return out


def write_scene_gt_info(path: str | Path, info: dict[int, list[dict[str, Any]]]) -> None:
    root = {}
    for im_id in sorted(info):
        root[str(im_id)] = [
            {
                "bbox_obj": [int(x) for x in e["bbox_obj"]],
                "bbox_visib": [int(x) for x in e["bbox_visib"]],
                **{k: int(e[k]) for k in GT_INFO_COUNTS},
                "visib_fract": float(e["visib_fract"]),
            }
            for e in info[im_id]
        ]
    atomic.write_json(path, root)


# --- models_info.json ----------------------------------------------------------------------------
def read_models_info(path: str | Path) -> dict[int, dict[str, Any]]:
    c = _Checker(Path(path))
    out = {}
    for obj_id, v in c.ids(read_json(path)):
        f = str(obj_id)
        d = c.obj(v, f)
        e: dict[str, Any] = {}
        for k in ("diameter", "min_x", "min_y", "min_z", "size_x", "size_y", "size_z"):
            e[k] = c.number(c.get(d, k, f), f"{f}.{k}")
        if e["diameter"] <= 0:
            raise c.fail(f"{f}.diameter", "must be positive")
        syms = d.get("symmetries_discrete", [])
        if not isinstance(syms, list):
            raise c.fail(f"{f}.symmetries_discrete", "expected a list")
        e["symmetries_discrete"] = [
            c.numbers(m, f"{f}.symmetries_discrete[{i}]", 16).reshape(4, 4) for i, m in enumerate(syms)
        ]
        cont = d.get("symmetries_continuous", [])
        if not isinstance(cont, list):
            raise c.fail(f"{f}.symmetries_continuous", "expected a list")
        e["symmetries_continuous"] = []
        for i, s in enumerate(cont):
            fs = f"{f}.symmetries_continuous[{i}]"
            so = c.obj(s, fs)
            axis = c.numbers(c.get(so, "axis", fs), f"{fs}.axis", 3)
            if np.linalg.norm(axis) < 1e-9:
                raise c.fail(f"{fs}.axis", "zero axis")
            e["symmetries_continuous"].append(
                {"axis": axis, "offset": c.numbers(c.get(so, "offset", fs), f"{fs}.offset", 3)}
            )
        out[obj_id] = e
    return out


# --- results CSV -----------------------------------------------------------------------------------
def keypoints_path(root: str | Path, obj_id: int) -> Path:
    return Path(root) / "models" / f"obj_{obj_id:06d}_keypoints.json"


def read_keypoints(path: str | Path) -> tuple[np.ndarray, int]:
    """(K, 3) keypoints in mm (model frame) and the centre's index, from binsight's keypoints file."""
    path = Path(path)
    d = read_json(path)
    try:
        kps = np.asarray(d["keypoints"], np.float64)
        center = int(d.get("center_index", len(kps) - 1))
    except (KeyError, TypeError, ValueError, AttributeError) as e:
        raise BinsightError(f"bad keypoints file: {e}", file=path, field="keypoints") from None
    if kps.ndim != 2 or kps.shape[1] != 3 or len(kps) < 3 or not np.isfinite(kps).all():
        raise BinsightError(f"expected (K >= 3, 3) finite keypoints, got {kps.shape}", file=path, field="keypoints")
    if not 0 <= center < len(kps):
        raise BinsightError(f"center_index {center} outside 0..{len(kps) - 1}", file=path, field="center_index")
    return kps, center


def dataset_name(root: str | Path, given: str | None = None, field: str = "validate.bop_dataset") -> str:
    """A dataset's name for bop_toolkit: `given`, else the folder's name in letters and digits; refused
    when the toolkit would misparse it ('_' and '-' separate the parts of a results file's name)."""
    name = given or re.sub(r"[^A-Za-z0-9]", "", Path(root).resolve().name) or "binsight"
    if not re.fullmatch(r"[A-Za-z0-9]+", name):
        raise BinsightError(f"dataset name '{name}': use letters and digits only", field=field)
    return name


def results_filename(method: str, dataset: str, split: str) -> str:
    """bop_toolkit's METHOD_DATASET-SPLIT[-TYPE].csv: '_' and '-' separate the parts, so the method may hold
    '-', the dataset neither; a split folder train_pbr is split train of type pbr."""
    if not re.fullmatch(r"[A-Za-z0-9-]+", method):
        raise BinsightError(f"method name '{method}': use letters, digits and '-' only", field="validate.bop_method")
    if not re.fullmatch(r"[A-Za-z0-9]+", dataset):
        raise BinsightError(f"dataset name '{dataset}': use letters and digits only", field="validate.bop_dataset")
    return f"{method}_{dataset}-{split.replace('_', '-')}.csv"


def write_results_csv(path: str | Path, rows: list[dict[str, Any]]) -> None:
    lines = [RESULTS_HEADER]
    for r in rows:
        R = " ".join(repr(float(x)) for x in np.asarray(r["R"]).reshape(-1))
        t = " ".join(repr(float(x)) for x in np.asarray(r["t"]).reshape(-1))
        lines.append(
            f"{int(r['scene_id'])},{int(r['im_id'])},{int(r['obj_id'])},{float(r['score'])!r},{R},{t},"
            f"{float(r['time'])!r}"
        )
    atomic.write_text(path, "\n".join(lines) + "\n")


def read_results_csv(path: str | Path) -> list[dict[str, Any]]:
    path = Path(path)
    if not path.is_file():
        raise BinsightError("file not found", file=path)
    lines = read_utf8(path).splitlines()
    if not lines or lines[0].strip() != RESULTS_HEADER:
        got = lines[0].strip() if lines else "(empty file)"
        raise BinsightError(f"expected header '{RESULTS_HEADER}', got '{got}'", file=path, field="header")
    rows = []
    for n, line in enumerate(lines[1:], start=2):
        if not line.strip():
            continue
        cols = line.split(",")
        if len(cols) != 7:
            raise BinsightError(f"expected 7 columns, got {len(cols)}", file=path, field=f"line {n}")

        def num(s: str, name: str, n: int = n) -> float:
            try:
                x = float(s)
            except ValueError:
                raise BinsightError("not a number", file=path, field=f"line {n}.{name}") from None
            if not np.isfinite(x):
                raise BinsightError("not finite", file=path, field=f"line {n}.{name}")
            return x

        def nums(s: str, name: str, k: int, n: int = n) -> np.ndarray:
            parts = s.split()
            if len(parts) != k:
                raise BinsightError(f"expected {k} numbers, got {len(parts)}", file=path, field=f"line {n}.{name}")
            return np.array([num(p, name) for p in parts])

        ints = []
        for i, name in enumerate(("scene_id", "im_id", "obj_id")):
            if not cols[i].strip().isdigit():
                raise BinsightError("not an integer", file=path, field=f"line {n}.{name}")
            ints.append(int(cols[i]))
        rows.append(
            {
                "scene_id": ints[0],
                "im_id": ints[1],
                "obj_id": ints[2],
                "score": num(cols[3], "score"),
                "R": nums(cols[4], "R", 9).reshape(3, 3),
                "t": nums(cols[5], "t", 3),
                "time": num(cols[6], "time"),
            }
        )
    return rows


# --- images -----------------------------------------------------------------------------------------
def _encode(path: Path, img: np.ndarray, params: list[int] | None = None) -> None:
    ok, buf = cv2.imencode(path.suffix, img, params or [])
    if not ok:
        raise BinsightError("image encoding failed", file=path)
    atomic.write_bytes(path, buf.tobytes())


def _read(path: Path, flags: int) -> np.ndarray:
    if not path.is_file():
        raise BinsightError("file not found", file=path)
    data = np.frombuffer(path.read_bytes(), dtype=np.uint8)
    img = cv2.imdecode(data, flags) if data.size else None
    if img is None:
        raise BinsightError("not a readable image (truncated or corrupt)", file=path)
    return img


def write_rgb(path: str | Path, rgb: np.ndarray, jpeg_quality: int = 95) -> None:
    """PNG or JPEG by the path's suffix."""
    rgb = np.asarray(rgb)
    if rgb.ndim != 3 or rgb.shape[2] != 3 or rgb.dtype != np.uint8:
        raise BinsightError(f"expected an (H, W, 3) uint8 image, got {rgb.shape} {rgb.dtype}", file=path)
    params = [cv2.IMWRITE_JPEG_QUALITY, jpeg_quality] if Path(path).suffix.lower() in (".jpg", ".jpeg") else None
    _encode(Path(path), cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR), params)


def read_rgb(path: str | Path) -> np.ndarray:
    img = _read(Path(path), cv2.IMREAD_COLOR)
    return cv2.cvtColor(img, cv2.COLOR_BGR2RGB)


def write_mask(path: str | Path, mask: np.ndarray) -> None:
    m = np.asarray(mask)
    if m.ndim != 2:
        raise BinsightError(f"expected an (H, W) mask, got shape {m.shape}", file=path)
    _encode(Path(path), np.where(m > 0, 255, 0).astype(np.uint8))


def read_mask(path: str | Path) -> np.ndarray:
    img = _read(Path(path), cv2.IMREAD_UNCHANGED)
    if img.ndim != 2 or img.dtype != np.uint8:
        raise BinsightError(f"expected an 8-bit single-channel mask, got {img.shape} {img.dtype}", file=path)
    return img > 127


def write_depth_png(path: str | Path, depth_mm: np.ndarray, depth_scale: float) -> None:
    """uint16 PNG with value * depth_scale = mm; 0 = no depth."""
    d = np.asarray(depth_mm, dtype=np.float64)
    if d.ndim != 2:
        raise BinsightError(f"expected an (H, W) depth map, got shape {d.shape}", file=path)
    v = np.where(np.isfinite(d) & (d > 0), np.round(d / depth_scale), 0)
    if v.max(initial=0) > 65535:
        raise BinsightError(
            f"depth {d[np.isfinite(d)].max():.1f} mm does not fit uint16 at depth_scale {depth_scale}",
            file=path,
            field="depth_scale",
        )
    _encode(Path(path), v.astype(np.uint16))


def read_depth_png(path: str | Path, depth_scale: float) -> np.ndarray:
    img = _read(Path(path), cv2.IMREAD_UNCHANGED)
    if img.ndim != 2 or img.dtype != np.uint16:
        raise BinsightError(f"expected a 16-bit single-channel PNG, got {img.shape} {img.dtype}", file=path)
    return img.astype(np.float32) * np.float32(depth_scale)


def write_exr(path: str | Path, depth_mm: np.ndarray) -> None:
    d = np.asarray(depth_mm, dtype=np.float32)
    if d.ndim != 2:
        raise BinsightError(f"expected an (H, W) depth map, got shape {d.shape}", file=path)
    _encode(Path(path), d, [cv2.IMWRITE_EXR_TYPE, cv2.IMWRITE_EXR_TYPE_FLOAT])


def read_exr(path: str | Path) -> np.ndarray:
    img = _read(Path(path), cv2.IMREAD_UNCHANGED)
    if img.ndim == 3:
        img = img[:, :, 0]  # Blender writes the Z pass into every colour channel
    return img.astype(np.float32)
