"""The generator on CI-sized scenes (160x128, 2 views, 4 parts, 2 samples): BOP validity, geometric
consistency of poses, masks and depth, determinism and resume after a kill."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import cv2
import numpy as np
import pytest
import trimesh

import rust_core
from binsight.config.schema import load_config
from binsight.io import bop as bop_io
from binsight.io.check import check_dataset
from binsight.io.errors import BinsightError
from binsight.render.generate import generate

REPO = Path(__file__).resolve().parents[1]
TINY = REPO / "configs" / "ci_tiny.yaml"


@pytest.fixture(scope="module")
def dataset(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("gen") / "ds"
    cfg = load_config(TINY, ["generate.scenes=2"])
    reports = generate(cfg, out, "train_pbr", preview=True)
    assert [r.status for r in reports] == ["done", "done"]
    return out


def _scenes(root: Path) -> list[Path]:
    return sorted(p for p in (root / "train_pbr").iterdir() if p.is_dir() and p.name.isdigit())


def _model(root: Path) -> trimesh.Trimesh:
    return trimesh.load(root / "models" / "obj_000001.ply", process=False)


def test_dataset_validates_with_both_bop_readers(dataset):
    s = check_dataset(dataset)
    assert s.scenes == {"train_pbr": 2} and s.images == 4 and s.instances > 0
    assert (dataset / "preview_train_pbr.png").stat().st_size > 1000
    info = json.loads((dataset / "dataset_info.json").read_text())
    assert info["seed"] == 0 and "bpy" in info["packages"] and info["config"]["generate"]["view_plan"]["views"] == 2


def test_world_pose_times_camera_pose_is_the_model_to_camera_pose(dataset):
    for sc in _scenes(dataset):
        meta = json.loads((sc / "scene_meta.json").read_text())
        cams = bop_io.read_scene_camera(sc / "scene_camera.json")
        gt = bop_io.read_scene_gt(sc / "scene_gt.json")
        parts = [p for p in meta["plan"]["parts"]]
        assert parts
        # The settled world poses are the same in every view: recover them from view 0 and check the rest.
        for v in cams:
            R_w2c, t_w2c = cams[v]["cam_R_w2c"], cams[v]["cam_t_w2c"]
            for i, p in enumerate(gt[v]):
                R_m2w = R_w2c.T @ p["cam_R_m2c"]
                t_m2w = R_w2c.T @ (p["cam_t_m2c"] - t_w2c)
                p0 = gt[0][i]
                R0 = cams[0]["cam_R_w2c"].T @ p0["cam_R_m2c"]
                t0 = cams[0]["cam_R_w2c"].T @ (p0["cam_t_m2c"] - cams[0]["cam_t_w2c"])
                assert np.abs(R_m2w - R0).max() < 1e-6 and np.abs(t_m2w - t0).max() < 1e-6


def test_projected_model_reproduces_the_amodal_mask(dataset):
    m = _model(dataset)
    pts, _ = trimesh.sample.sample_surface(m, 4000, seed=1)
    for sc in _scenes(dataset):
        cams = bop_io.read_scene_camera(sc / "scene_camera.json")
        gt = bop_io.read_scene_gt(sc / "scene_gt.json")
        info = bop_io.read_scene_gt_info(sc / "scene_gt_info.json")
        for v in cams:
            K = cams[v]["cam_K"]
            for i, p in enumerate(gt[v]):
                amodal = bop_io.read_mask(bop_io.mask_path(sc, v, i, False))
                visible = bop_io.read_mask(bop_io.mask_path(sc, v, i, True))
                assert not np.any(visible & ~amodal)  # visible is a subset of amodal
                cam_pts = pts @ p["cam_R_m2c"].T + p["cam_t_m2c"]
                uv = cam_pts @ K.T
                uv = np.rint(uv[:, :2] / uv[:, 2:]).astype(int)
                ok = (uv[:, 0] >= 0) & (uv[:, 0] < amodal.shape[1]) & (uv[:, 1] >= 0) & (uv[:, 1] < amodal.shape[0])
                # Samples on sub-pixel features (sheet edges) round to a neighbouring pixel centre.
                grown = cv2.dilate(amodal.astype(np.uint8), np.ones((3, 3), np.uint8)) > 0
                assert grown[uv[ok, 1], uv[ok, 0]].mean() > 0.995
                # Where Blender saw the whole instance its index pass (an independent renderer) must
                # match the rasterised silhouette.
                if info[v][i]["visib_fract"] > 0.999 and amodal.sum() > 50:
                    iou = (visible & amodal).sum() / (visible | amodal).sum()
                    assert iou >= 0.98


def test_depth_gt_equals_the_surface_depth_of_the_posed_models(dataset):
    m = _model(dataset)
    for sc in _scenes(dataset):
        cams = bop_io.read_scene_camera(sc / "scene_camera.json")
        gt = bop_io.read_scene_gt(sc / "scene_gt.json")
        for v in cams:
            depth_gt = bop_io.read_exr(bop_io.depth_gt_path(sc, v))
            h, w = depth_gt.shape
            inst = [(np.asarray(m.vertices) @ p["cam_R_m2c"].T + p["cam_t_m2c"], np.asarray(m.faces)) for p in gt[v]]
            ras = rust_core.rasterize(inst, cams[v]["cam_K"], w, h)
            for i in range(len(gt[v])):
                vis = bop_io.read_mask(bop_io.mask_path(sc, v, i, True))
                # Interior pixels only: at silhouette edges a pixel centre sees two surfaces.
                interior = vis & np.roll(vis, 1, 0) & np.roll(vis, -1, 0) & np.roll(vis, 1, 1) & np.roll(vis, -1, 1)
                if interior.any():
                    assert np.abs(depth_gt[interior] - ras["depth"][interior]).max() <= 0.5
            sensor = bop_io.read_depth_png(bop_io.depth_path(sc, v), cams[v]["depth_scale"])
            fg = depth_gt > 0
            assert np.abs(sensor[fg] - depth_gt[fg]).max() <= 0.05 + 1e-3  # ideal depth, quantised to 0.1 mm


def test_parts_settle_inside_the_bin_without_interpenetration(dataset):
    for sc in _scenes(dataset):
        meta = json.loads((sc / "scene_meta.json").read_text())
        stats, plan = meta["stats"], meta["plan"]
        assert stats["parts_kept"] >= 1
        assert stats["max_interpenetration_mm"] is not None and stats["max_interpenetration_mm"] <= 0.5
        ix, iy, _ = plan["bin"]["inner_mm"]
        cams = bop_io.read_scene_camera(sc / "scene_camera.json")
        gt = bop_io.read_scene_gt(sc / "scene_gt.json")
        for p in gt[0]:
            t_w = cams[0]["cam_R_w2c"].T @ (p["cam_t_m2c"] - cams[0]["cam_t_w2c"])
            assert abs(t_w[0]) <= ix / 2 and abs(t_w[1]) <= iy / 2 and t_w[2] > 0


def _files(root: Path, patterns) -> dict[str, bytes]:
    out = {}
    for pat in patterns:
        for f in sorted(root.glob(pat)):
            out[str(f.relative_to(root))] = f.read_bytes()
    return out


DETERMINISTIC = [
    "train_pbr/*/scene_camera.json", "train_pbr/*/scene_gt*.json", "train_pbr/*/mask*/*.png",
    "train_pbr/*/depth*/*", "train_pbr/*/stereo_meta.json", "models/*",
]


def test_same_seed_gives_the_same_dataset(dataset, tmp_path):
    cfg = load_config(TINY, ["generate.scenes=2"])
    generate(cfg, tmp_path / "again", "train_pbr")
    a, b = _files(dataset, DETERMINISTIC), _files(tmp_path / "again", DETERMINISTIC)
    assert a.keys() == b.keys() and len(a) > 10
    assert all(a[k] == b[k] for k in a)
    # Cycles on CPU with a fixed seed and thread count: RGB is bit-identical too (README says so).
    # train_pbr RGB is JPEG, as the BOP datasets' PBR splits (generate.rgb_format: auto).
    ra, rb = _files(dataset, ["train_pbr/*/rgb/*"]), _files(tmp_path / "again", ["train_pbr/*/rgb/*"])
    assert ra and all(k.endswith(".jpg") for k in ra) and ra == rb


def test_rerun_skips_complete_scenes_and_extends(dataset, tmp_path):
    cfg = load_config(TINY, ["generate.scenes=3"])
    out = tmp_path / "ext"
    generate(load_config(TINY, ["generate.scenes=1"]), out, "train_pbr")
    before = (out / "train_pbr/000000/scene_gt.json").stat().st_mtime_ns
    reports = generate(cfg, out, "train_pbr")
    assert [r.status for r in reports] == ["skipped", "done", "done"]
    assert (out / "train_pbr/000000/scene_gt.json").stat().st_mtime_ns == before
    assert _files(out, ["train_pbr/000001/scene_gt.json"]) == _files(dataset, ["train_pbr/000001/scene_gt.json"])


def test_killed_run_leaves_nothing_partial_and_resumes(dataset, tmp_path):
    out = tmp_path / "killed"
    cmd = [sys.executable, "-m", "binsight.cli.main", "generate", "--config", str(TINY), "--out", str(out),
           "--scenes", "2"]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    deadline = time.time() + 120
    # Kill while scene 1 is being built (scene 0 is complete, scene 1 is staged).
    while time.time() < deadline and not list((out / "train_pbr").glob(".000001.*.partial")):
        time.sleep(0.05)
    import os

    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    assert not (out / "train_pbr/000001").exists()  # nothing partial under a scene's name
    r = subprocess.run(cmd, capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    assert not list((out / "train_pbr").glob(".*.partial"))
    a = _files(out, DETERMINISTIC)
    b = _files(dataset, DETERMINISTIC)
    assert a == b


def test_an_output_folder_given_relative_to_the_working_directory_is_written(dataset, tmp_path):
    cmd = [sys.executable, "-m", "binsight.cli.main", "generate", "--config", str(TINY), "--out", "rel",
           "--scenes", "1"]
    r = subprocess.run(cmd, cwd=tmp_path, capture_output=True, text=True)
    assert r.returncode == 0, r.stderr[-2000:]
    assert _files(tmp_path / "rel", ["train_pbr/000000/scene_gt.json"]) == _files(dataset,
                                                                                 ["train_pbr/000000/scene_gt.json"])


def test_a_rerun_removes_the_file_a_killed_run_was_writing(dataset, tmp_path):
    import shutil

    out = tmp_path / "copy"
    shutil.copytree(dataset, out)
    for stale in (out / ".dataset_info.json.k3j2.tmp", out / "train_pbr" / ".x.json.a1.tmp"):
        stale.write_text("{half")
    generate(load_config(TINY, ["generate.scenes=2"]), out, "train_pbr")
    assert not list(out.glob(".*.tmp")) and not list((out / "train_pbr").glob(".*.tmp"))


def test_missing_cad_and_unwritable_output_fail_before_rendering(tmp_path):
    r = subprocess.run([sys.executable, "-m", "binsight.cli.main", "generate", "--config", str(TINY), "--out",
                        str(tmp_path / "o"), "--set", "generate.part=/nonexistent/part.stl"],
                       capture_output=True, text=True)
    assert r.returncode == 2 and "part.stl" in r.stderr and "not found" in r.stderr
    assert not (tmp_path / "o" / "train_pbr").exists()
    blocker = tmp_path / "file"
    blocker.write_text("x")
    r = subprocess.run([sys.executable, "-m", "binsight.cli.main", "generate", "--config", str(TINY), "--out",
                        str(blocker / "sub")], capture_output=True, text=True)
    assert r.returncode == 2 and "not writable" in r.stderr


def test_two_workers_write_what_one_worker_writes(dataset, tmp_path):
    cfg = load_config(TINY, ["generate.scenes=2", "generate.workers=2"])
    generate(cfg, tmp_path / "w2", "train_pbr")
    assert _files(tmp_path / "w2", DETERMINISTIC) == _files(dataset, DETERMINISTIC)


def test_mesh_collision_shapes_in_a_scaled_physics_world_do_not_interpenetrate(tmp_path):
    cfg = load_config(TINY, ["generate.scenes=1", "generate.part=gear", "generate.physics.shape=MESH",
                             "generate.physics.world_scale=10", "generate.physics.max_seconds=3",
                             "generate.parts.count=[3, 3]", "generate.view_plan.views=1"])
    reports = generate(cfg, tmp_path / "mesh", "train_pbr")
    assert reports[0].status == "done"
    stats = reports[0].stats
    assert stats["parts_kept"] == 3 and stats["max_interpenetration_mm"] <= 0.5


def test_a_split_is_not_extended_with_scenes_of_another_seed(tmp_path):
    out = tmp_path / "ds"
    out.mkdir()
    (out / "dataset_info.json").write_text(json.dumps({"splits": {"test": {"scenes": [0], "seed": 5}}}))
    with pytest.raises(BinsightError) as e:
        generate(load_config(TINY), out, "test")
    assert "seed 5" in str(e.value) and "generate.seed" in str(e.value) and "dataset_info.json" in str(e.value)
    assert not (out / "test").exists()  # nothing written


def test_generate_exits_3_when_some_scenes_failed_and_0_when_all_were_written(tmp_path, monkeypatch):
    import binsight.render.generate as gen
    from binsight.cli.main import main

    def fake(status):
        return lambda cfg, out, split, preview=False: [gen.SceneReport(0, "done", 1, {}, 1.0),
                                                        gen.SceneReport(1, status, 3, {}, 1.0)]

    monkeypatch.setattr(gen, "generate", fake("failed"))
    assert main(["generate", "--out", str(tmp_path / "d"), "--scenes", "2"]) == 3
    monkeypatch.setattr(gen, "generate", fake("skipped"))
    assert main(["generate", "--out", str(tmp_path / "d"), "--scenes", "2"]) == 0


def test_an_interrupt_drops_the_queued_scenes_at_once(tmp_path, monkeypatch):
    import binsight.render.generate as gen

    built: list[int] = []

    def fake_build(cfg, out, split, k, models, fixed):
        built.append(k)
        time.sleep(0.05)
        return gen.SceneReport(k, "done", 1, {}, 0.05)

    def interrupt(rep):
        raise KeyboardInterrupt

    monkeypatch.setattr(gen, "build_scene", fake_build)
    cfg = load_config(None, ["generate.scenes=40", "generate.workers=2"])
    with pytest.raises(KeyboardInterrupt):
        generate(cfg, tmp_path / "d", "test", on_scene=interrupt)
    assert len(built) <= 4  # the running ones, not the 40 queued (by count: a time bound fails on a loaded machine)
