"""`binsight generate`: a resumable, deterministic BOP dataset of physics-dropped bins.

Scene k depends only on (seed, k, config). Each scene is built in a staging folder (Blender renders
in a fresh subprocess, so memory stays flat) and renamed into place when complete; re-running skips
complete scenes, and a larger --scenes extends the dataset.
"""

from __future__ import annotations

import errno
import json
import math
import os
import shutil
import subprocess
import sys
import time
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path

import numpy as np
from tqdm import tqdm

from binsight.cad.intake import intake, write_models
from binsight.cad.load import read_model
from binsight.config.schema import Config, GenerateConfig, config_to_dict
from binsight.io import atomic
from binsight.io import bop as bop_io
from binsight.io.errors import BinsightError
from binsight.io.targets import write_test_targets
from binsight.render.outputs import Intrinsics, Model, StageTimes, max_interpenetration_mm, write_scene
from binsight.scene.plan import load_view_file, plan_scene
from binsight.scene.sizing import sized

SPLITS = ("train_pbr", "test")


@dataclass
class SceneReport:
    scene_id: int
    status: str  # "done", "skipped" (already complete), "failed"
    attempts: int
    stats: dict
    seconds: float


def camera_K(cfg: Config) -> tuple[np.ndarray, int, int]:
    c = cfg.generate.camera
    cx = (c.width - 1) / 2.0 if c.cx is None else c.cx
    cy = (c.height - 1) / 2.0 if c.cy is None else c.cy
    return np.array([[c.fx, 0.0, cx], [0.0, c.fy, cy], [0.0, 0.0, 1.0]]), c.width, c.height


def _check_out_dir(out: Path) -> None:
    try:
        out.mkdir(parents=True, exist_ok=True)
        probe = out / ".write_probe"
        probe.write_text("ok")
        probe.unlink()
    except OSError as e:
        raise BinsightError(f"output folder is not writable: {e}", file=out) from None


def prepare_models(cfg: Config, out: Path, log=print) -> dict[int, Model]:
    """CAD intake of the part (obj 1) and the distractors (obj 2, 3, ...) into out/models."""
    sources = [cfg.generate.part, *cfg.generate.parts.distractors]
    models = {}
    for obj_id, src in enumerate(sources, start=1):
        res = intake(src, cfg.cad, obj_id=obj_id, log=lambda s, i=obj_id: log(f"[obj {i}] {s}"))
        write_models(res, out, cfg.cad)
        models[obj_id] = Model(obj_id, np.asarray(res.mesh.vertices), np.asarray(res.mesh.faces), res.figures.diameter)
    return models


def load_models(out: Path, obj_ids) -> dict[int, Model]:
    info = bop_io.read_models_info(out / "models" / "models_info.json")
    models = {}
    for oid in obj_ids:
        m = read_model(out / "models" / f"obj_{oid:06d}.ply")
        models[oid] = Model(oid, np.asarray(m.vertices), np.asarray(m.faces), info[oid]["diameter"])
    return models


def _job(cfg: Config, plan: dict, out_dir: Path, models_dir: Path, K: np.ndarray, w: int, h: int) -> dict:
    g = cfg.generate
    return {
        "out_dir": str(out_dir),
        "models": {
            str(oid): str(models_dir / f"obj_{oid:06d}.ply") for oid in {p["obj_id"] for p in plan["parts"]}
        },
        "bin": plan["bin"],
        "ground": plan["ground"],
        "parts": plan["parts"],
        "physics": g.physics.model_dump(),
        "cameras": plan["cameras"],
        "K": K.reshape(-1).tolist(),
        "width": w,
        "height": h,
        "lights": plan["lights"],
        "world": plan["world"],
        "render": {**g.render.model_dump(), "seed": plan["render_seed"]},
        "stereo": _stereo_job(g) if g.stereo.enabled else None,
    }


def _stereo_job(g) -> dict:
    st = g.stereo
    c = g.camera
    # The pattern spans +-fov_tan on both axes; the worker uses the same margin of 15%.
    fov_tan = 1.15 * max(c.width / 2 / c.fx, c.height / 2 / c.fy)
    side = math.ceil(2 * fov_tan * c.fx * st.projector.pattern_scale)
    projector = st.projector.model_dump()
    projector["pattern_px"] = [side, side]
    return {
        "baseline_mm": st.baseline_mm,
        "projector_offset_mm": st.baseline_mm / 2 if st.projector_offset_mm is None else st.projector_offset_mm,
        "samples": st.samples,
        "denoise": st.denoise,
        "shared_left": st.shared_left_render,
        "ambient": st.ambient,
        "projector": projector,
    }


def run_blender(job: dict, job_dir: Path, log_path: Path) -> dict:
    job_path = job_dir / "job.json"
    job_path.write_text(json.dumps(job))
    env = dict(os.environ)
    repo_root = str(Path(__file__).resolve().parents[2])
    env["PYTHONPATH"] = repo_root + os.pathsep + env.get("PYTHONPATH", "")
    with open(log_path, "w") as logf:
        r = subprocess.run(
            [sys.executable, "-m", "binsight.render.blender.worker", str(job_path)],
            stdout=logf,
            stderr=subprocess.STDOUT,
            env=env,
            cwd=repo_root,
        )
    result_path = job_dir / "result.json"
    if r.returncode != 0 or not result_path.exists():
        if shutil.disk_usage(job_dir).free < 64 * 2**20:  # Blender's own writes ran out of disk: say so, not its log
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(job_dir))
        tail = log_path.read_text()[-2000:]
        raise RuntimeError(f"Blender worker failed (exit {r.returncode}); log tail:\n{tail}")
    return json.loads(result_path.read_text())


def rgb_format(g: GenerateConfig, split: str) -> tuple[str, int]:
    """(suffix, JPEG quality) of a split's RGB files."""
    fmt = g.rgb_format if g.rgb_format != "auto" else ("jpg" if split == "train_pbr" else "png")
    return f".{fmt}", g.jpeg_quality


def build_scene(
    cfg: Config, out: Path, split: str, scene_id: int, models: dict[int, Model], fixed_views
) -> SceneReport:
    final = out / split / f"{scene_id:06d}"
    if (final / "scene_gt_info.json").exists():
        return SceneReport(scene_id, "skipped", 0, {}, 0.0)
    g = cfg.generate
    K, w, h = camera_K(cfg)
    diameters = {oid: m.diameter for oid, m in models.items()}
    t_start = time.time()
    last_error = ""
    for attempt in range(g.retries + 1):
        plan = plan_scene(g, scene_id, attempt, diameters, fixed_views, SPLITS.index(split)).to_dict()
        times = StageTimes()
        try:
            with atomic.staged_dir(final) as stage:
                raw = stage / ".blender"
                raw.mkdir()
                result = run_blender(_job(cfg, plan, raw, out / "models", K, w, h), raw, stage / "blender.log")
                times.add("physics", result["timings"]["physics"])
                times.add("rgb", result["timings"]["render"])
                times.add("build", result["timings"]["build"])
                cpu = {("rgb" if k == "render" else k) + "_cpu": v for k, v in result["cpu"].items()}
                if cpu.get("ir_cpu") == 0.0:
                    del cpu["ir_cpu"]
                kept = [p for p in result["parts"] if p["kept"] and p["target"]]
                # Reaching the time limit unsettled is accepted (the parts are at rest within the
                # threshold's noise, typically MESH shapes jittering); losing parts or overlapping is not.
                if len(kept) < g.physics.min_parts_kept:
                    raise _PhysicsFailedError(f"{len(kept)} target parts in the bin")
                t0 = time.time()
                pen = max_interpenetration_mm(models, [p for p in result["parts"] if p["kept"]], seed=scene_id)
                times.add("physics", time.time() - t0)
                if pen is not None and pen > g.physics.max_interpenetration_mm:
                    raise _PhysicsFailedError(f"interpenetration {pen:.2f} mm")
                times.add("ir", result["timings"].get("ir", 0.0))
                stereo = g.stereo if g.stereo.enabled else None
                cam = Intrinsics(K, w, h, g.camera.depth_scale)
                stats = write_scene(stage, result, plan, models, cam, times, stereo, rgb_format(g, split))
                stats.update(
                    {
                        "attempt": attempt,
                        "settle_time_s": result["physics"]["settle_time_s"],
                        "settled": result["physics"]["settled"],
                        "max_interpenetration_mm": pen,
                        "stage_seconds": times.seconds,
                        "blender_cpu_seconds": cpu,
                        "blender_peak_rss_mb": result["peak_rss_mb"],
                    }
                )
                atomic.write_json(stage / "scene_meta.json", {"plan": plan, "stats": stats})
                shutil.rmtree(raw)
            return SceneReport(scene_id, "done", attempt + 1, stats, time.time() - t_start)
        except _PhysicsFailedError as e:
            last_error = str(e)
            continue
    return SceneReport(scene_id, "failed", g.retries + 1, {"error": last_error}, time.time() - t_start)


class _PhysicsFailedError(Exception):
    pass


def package_versions() -> dict[str, str]:
    out = {}
    for name in ("binsight", "bpy", "numpy", "opencv-python-headless", "trimesh", "torch", "onnxruntime"):
        try:
            out[name] = version(name)
        except PackageNotFoundError:
            out[name] = "not installed"
    return out


def generate(
    cfg: Config,
    out: str | Path,
    split: str,
    preview: bool = False,
    on_scene: Callable[[SceneReport], None] | None = None,
) -> list[SceneReport]:
    """Builds the split's scenes; `on_scene` is called with each scene's report, in scene order."""
    out = Path(out).absolute()  # the Blender worker runs in the repository, so its job's paths must not be relative
    if split not in SPLITS:
        raise BinsightError(f"unknown split '{split}' (allowed: {', '.join(SPLITS)})", field="--split")
    _check_out_dir(out)
    fixed = load_view_file(cfg.generate.view_plan.poses_file) if cfg.generate.view_plan.poses_file else None
    models = prepare_models(cfg, out)  # refuses bad CAD before anything renders
    cfg = cfg.model_copy(deep=True)
    cfg.generate = sized(cfg.generate, models[1].diameter)  # recorded resolved in dataset_info.json
    size = cfg.generate
    print(f"scenes for a {models[1].diameter:.1f} mm part: bin {'x'.join(f'{v:.0f}' for v in size.bin.inner_mm)} mm, "
          f"{size.parts.count[0]}-{size.parts.count[1]} parts, camera at "
          f"{size.view_plan.distance_mm[0]:.0f}-{size.view_plan.distance_mm[1]:.0f} mm")
    K, w, h = camera_K(cfg)
    bop_io.write_camera(
        out / "camera.json",
        {"width": w, "height": h, "fx": K[0, 0], "fy": K[1, 1], "cx": K[0, 2], "cy": K[1, 2],
         "depth_scale": cfg.generate.camera.depth_scale},
    )
    g = cfg.generate
    info_path = out / "dataset_info.json"
    info = json.loads(info_path.read_text()) if info_path.exists() else {}
    seed_before = info.get("splits", {}).get(split, {}).get("seed")
    if seed_before is not None and seed_before != g.seed and info["splits"][split].get("scenes"):
        raise BinsightError(f"the {split} split was generated with seed {seed_before}, not {g.seed}; "
                            "use another --out, or the same seed to extend it", file=info_path, field="generate.seed")
    (out / split).mkdir(parents=True, exist_ok=True)
    for stale in [*(out / split).glob(".*.partial"), *(out / split).glob(".*.old")]:
        shutil.rmtree(stale, ignore_errors=True)  # left by a run that was killed mid-scene
    for folder in (out, out / "models", out / "models_eval", out / split):
        atomic.remove_stale(folder)  # a file a killed run was writing
    reports: list[SceneReport] = []
    with (
        ThreadPoolExecutor(max_workers=g.workers) as pool,
        tqdm(total=g.scenes, desc=f"generate {split}", unit="scene") as bar,
    ):
        futures = [
            pool.submit(build_scene, cfg, out, split, k, models, fixed) for k in range(g.scenes)
        ]
        try:
            for f in futures:
                rep = f.result()
                reports.append(rep)
                bar.update(1)
                if on_scene is not None:
                    on_scene(rep)
                if rep.status == "failed":
                    tqdm.write(
                        f"scene {rep.scene_id}: physics failed after {rep.attempts} attempts "
                        f"({rep.stats['error']}); skipped"
                    )
        except BaseException:
            # Ctrl-C or an error: the queued scenes are dropped at once; a running one's staged folder
            # is removed when its Blender process ends, so no partial scene stays.
            pool.shutdown(wait=False, cancel_futures=True)
            raise
    totals: dict[str, float] = {}
    for r in reports:
        for k, v in r.stats.get("stage_seconds", {}).items():
            totals[k] = totals.get(k, 0.0) + v
    done = [r for r in reports if r.status == "done"]
    n_views = max(1, len(done) * g.view_plan.views)
    if done:
        print("time per stage (s, total / per view): " + ", ".join(
            f"{k} {v:.1f} / {v / n_views:.2f}" for k, v in sorted(totals.items())))
    print(f"{split}: {len(done)} scenes written, {sum(r.status == 'skipped' for r in reports)} already complete, "
          f"{sum(r.status == 'failed' for r in reports)} failed")
    info = json.loads(info_path.read_text()) if info_path.exists() else {}
    info.update({"config": config_to_dict(cfg), "packages": package_versions(), "seed": g.seed})
    info.setdefault("splits", {})[split] = {
        "scenes": sorted(int(p.name) for p in (out / split).iterdir() if p.is_dir() and p.name.isdigit()),
        "failed": [r.scene_id for r in reports if r.status == "failed"],
        "seed": g.seed,
    }
    atomic.write_json(info_path, info)
    if split == "test":
        write_test_targets(out, split)  # bop_toolkit's evaluation reads them at the dataset root
    if preview:
        from binsight.render.preview import contact_sheet

        first = sorted(p for p in (out / split).iterdir() if p.is_dir() and p.name.isdigit())
        if first:
            path = contact_sheet(first[0], out / f"preview_{split}.png")
            print(f"preview: {path}")
    return reports
