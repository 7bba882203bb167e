"""ONNX export: onnxruntime matches torch on every head, the model card is embedded, mismatched or
corrupt files are refused, and inference turns votes into camera-frame keypoint candidates."""

from __future__ import annotations

import json
import shutil

import numpy as np
import onnx
import pytest
import torch
from synthetic_bop import make_dataset
from trainer_helpers import quiet, tiny_config

from binsight.config.schema import Config
from binsight.infer.export import CARD_KEY, export_run
from binsight.infer.predictor import Predictor, candidates
from binsight.io import bop as bop_io
from binsight.io.errors import BinsightError
from binsight.train import dataset as ds
from binsight.train.crops import CropMap, box_centre_side, make_targets, project, warp
from binsight.train.nets import DetectorExport, KeypointExport
from binsight.train.train import build_models, load_checkpoint, train


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    root = tmp_path_factory.mktemp("export")
    data = make_dataset(root / "data", n_scenes=2, n_views=2, size=(160, 128))
    train(data, root / "run", tiny_config(), log=quiet)
    export_run(root / "run", log=quiet)
    return root / "run"


def _torch_models(run):
    state = load_checkpoint(run)
    cfg = Config.model_validate(state["config"]).train
    models = build_models(cfg, len(state["object"]["keypoints"]))
    for k, m in models.items():
        m.load_state_dict(state["models"][k])
        m.eval()
    kp = KeypointExport(models["keypoints"], cfg.loss.vote_scale_px, cfg.loss.vote_depth_scale_mm).eval()
    return kp, DetectorExport(models["detector"]).eval(), cfg, state


def _real_crops(cfg, data_dir, n=3):
    obj = ds.load_object(data_dir, 0)
    patches, _ = ds.build_caches(data_dir, ds.scan(data_dir, obj, cfg), obj, cfg)
    kd = ds.KeypointData(patches, cfg, len(obj.keypoints))
    return np.stack([kd.item(i, 0, train=False)["input"] for i in range(n)])


def test_onnxruntime_matches_torch_on_every_head_for_random_and_real_crops(run):
    kp, det, cfg, state = _torch_models(run)
    pred = Predictor(run, threads=1)
    s = cfg.data.crop_size
    rng = np.random.default_rng(0)
    for x in (
        rng.normal(size=(1, 5, s, s)).astype(np.float32),
        rng.normal(size=(3, 5, s, s)).astype(np.float32),
        _real_crops(cfg, ds.Path(state["data_dir"])),
    ):
        got = pred.run_crops(x)
        with torch.no_grad():
            want = dict(zip(("mask_prob", "votes", "heatmaps"), kp(torch.from_numpy(x)), strict=True))
        for name, w in want.items():
            assert got[name].shape == tuple(w.shape)
            assert np.abs(got[name] - w.numpy()).max() <= 1e-4, name
    x = rng.normal(size=(2, 5, cfg.data.det_height, cfg.data.det_width)).astype(np.float32)
    got = pred.det.run(None, {"input": x})
    with torch.no_grad():
        want = det(torch.from_numpy(x))
    for g, w in zip(got, want, strict=True):
        assert np.abs(g - w.numpy()).max() <= 1e-4


def test_onnx_files_embed_the_model_card_and_are_self_contained(run):
    card = json.loads((run / "model_card.json").read_text())
    for name in ("keypoints.onnx", "detector.onnx"):
        m = onnx.load(str(run / name))
        assert m.opset_import[0].version >= 17
        assert not list(run.glob(f"{name}.data"))
        meta = {p.key: p.value for p in m.metadata_props}
        assert json.loads(meta[CARD_KEY]) == card
    assert card["n_keypoints"] == len(card["keypoints_mm"]) == 11
    assert card["center_index"] == 10 and card["diameter_mm"] > 0
    assert card["dataset"]["hash"] and card["metrics"]["keypoints"]["n_crops"] > 0


def test_a_model_that_does_not_match_the_card_is_refused_naming_the_file(run, tmp_path):
    bad = tmp_path / "swapped"
    shutil.copytree(run, bad)
    shutil.copy(run / "detector.onnx", bad / "keypoints.onnx")
    with pytest.raises(BinsightError, match="keypoints.onnx.*not a binsight keypoints model"):
        Predictor(bad)

    fewer = tmp_path / "fewer"
    shutil.copytree(run, fewer)
    card = json.loads((fewer / "model_card.json").read_text())
    card["n_keypoints"] = 8
    card["keypoint_net"]["outputs"]["heatmaps"][1] = 8
    (fewer / "model_card.json").write_text(json.dumps(card))
    with pytest.raises(BinsightError, match="keypoints.onnx.*differs from model_card.json"):
        Predictor(fewer)

    cut = tmp_path / "cut"
    shutil.copytree(run, cut)
    (cut / "detector.onnx").write_bytes((run / "detector.onnx").read_bytes()[:1000])
    with pytest.raises(BinsightError, match="detector.onnx.*not a loadable ONNX model"):
        Predictor(cut)


def test_perfect_votes_give_candidates_at_the_true_camera_frame_keypoints(run):
    """The inference formula inverts the training targets: candidates from target votes are the
    keypoints, and each source point is its pixel's back-projected depth."""
    state = load_checkpoint(run)
    data = ds.Path(state["data_dir"])
    obj = ds.load_object(data, 0)
    sc = data / "train_pbr" / "000000"
    gt = bop_io.read_scene_gt(sc / "scene_gt.json")[0][0]
    info = bop_io.read_scene_gt_info(sc / "scene_gt_info.json")[0][0]
    cam = bop_io.read_scene_camera(sc / "scene_camera.json")[0]
    depth = bop_io.read_depth_png(bop_io.depth_path(sc, 0), cam["depth_scale"])
    mask = bop_io.read_mask(bop_io.mask_path(sc, 0, 0, visib=True))
    s = 64
    cmap = CropMap.around(*box_centre_side(info["bbox_visib"], 0.15), s)
    uv, z = project(obj.keypoints, gt["cam_R_m2c"], gt["cam_t_m2c"], cam["cam_K"])
    crop_depth = warp(depth, cmap, s, nearest=True)
    crop_mask = warp(mask.astype(np.uint8), cmap, s, nearest=True) > 0
    t = make_targets(cmap, s, crop_mask, crop_depth, uv, z, 2.0)
    c = candidates(t.mask * (crop_depth > 0), t.votes, cmap, depth, np.linalg.inv(cam["cam_K"]), 0.5)
    kp_cam = obj.keypoints @ gt["cam_R_m2c"].T + gt["cam_t_m2c"]
    assert len(c["kp"]) == 11 * int((crop_mask & (crop_depth > 0)).sum()) > 0
    assert np.abs(c["p"] - kp_cam[c["kp"]]).max() < 1e-3
    w = depth.shape[1]
    row, col = c["pixel"] // w, c["pixel"] % w
    assert np.all(depth[row, col] > 0) and np.allclose(c["src"][:, 2], depth[row, col])
    back = c["src"] @ cam["cam_K"].T
    assert np.allclose(back[:, 0] / back[:, 2], col, atol=1e-6) and np.allclose(back[:, 1] / back[:, 2], row, atol=1e-6)


def _first_image(state: dict) -> tuple[ds.Path, dict, np.ndarray, np.ndarray]:
    """The run's first training image: its scene folder, camera, RGB and depth (mm)."""
    sc = ds.Path(state["data_dir"]) / "train_pbr" / "000000"
    cam = bop_io.read_scene_camera(sc / "scene_camera.json")[0]
    rgb = bop_io.read_rgb(bop_io.rgb_path(sc, 0))
    return sc, cam, rgb, bop_io.read_depth_png(bop_io.depth_path(sc, 0), cam["depth_scale"])


def test_predict_returns_detections_in_the_documented_format(run):
    _, _, cfg, state = _torch_models(run)
    sc, cam, rgb, depth = _first_image(state)
    boxes = np.array([e["bbox_visib"] for e in bop_io.read_scene_gt_info(sc / "scene_gt_info.json")[0]])
    pred = Predictor(run, threads=1)
    view = pred.predict(rgb, depth, cam["cam_K"], cam["cam_R_w2c"], cam["cam_t_w2c"], boxes=boxes)
    assert len(view["detections"]) == len(boxes)
    s, k = cfg.data.crop_size, 11
    for d, b in zip(view["detections"], boxes, strict=True):
        assert d["mask_prob"].shape == (s, s) and d["heatmaps"].shape == (k, s, s)
        assert np.allclose(d["heatmaps"].reshape(k, -1).sum(1), 1.0, atol=1e-4)
        side = max(b[2], b[3]) * 1.15
        assert d["crop"]["sx"] == pytest.approx(side / s)
        c = d["candidates"]
        m = len(c["kp"])
        assert c["p"].shape == (m, 3) and c["src"].shape == (m, 3) and c["pixel"].dtype == np.uint32
    detected = pred.predict(rgb, depth, cam["cam_K"])  # through the (barely trained) detector
    assert isinstance(detected["detections"], list)


def test_a_lower_detector_threshold_returns_a_superset_of_the_boxes(run):
    _, _, _, state = _torch_models(run)
    _, _, rgb, depth = _first_image(state)
    card = Predictor(run, threads=1)
    assert card.det_threshold == card.card["detector"]["threshold"]
    strict, _ = Predictor(run, threads=1, det_threshold=0.9).detect(rgb, depth)
    loose, scores = Predictor(run, threads=1, det_threshold=1e-4).detect(rgb, depth)
    assert len(loose) >= max(len(strict), 1) and scores.min() >= 1e-4
    for b in strict:  # every confident box is among the loose ones
        assert np.abs(loose - b).max(axis=1).min() < 1e-6
