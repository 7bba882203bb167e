"""rust_core.pyi's result TypedDicts name exactly the keys the extension returns (stubtest checks the
signatures and classes; it cannot see inside the dicts)."""

from __future__ import annotations

import ast
from pathlib import Path

import numpy as np
import pytest
import trimesh
from synthetic_fusion import bracket, cameras, detections, fps_keypoints, gt_pose

import rust_core

STUB = Path(__file__).resolve().parents[1] / "rust_core.pyi"


def _typed_dicts() -> dict[str, tuple[set[str], set[str]]]:
    """TypedDict name -> (required keys, NotRequired keys), read from the stub."""
    out = {}
    for node in ast.parse(STUB.read_text()).body:
        bases = [getattr(b, "id", None) for b in getattr(node, "bases", [])]
        if isinstance(node, ast.ClassDef) and "TypedDict" in bases and node.name != "IcpOptions":  # results only
            fields = [s for s in node.body if isinstance(s, ast.AnnAssign)]
            optional = {f.target.id for f in fields if "NotRequired" in ast.unparse(f.annotation)}
            out[node.name] = ({f.target.id for f in fields} - optional, optional)
    return out


TYPED = _typed_dicts()


def _keys_match(name: str, d: dict) -> None:
    required, optional = TYPED[name]
    assert required <= set(d) <= required | optional, (name, sorted(d))


@pytest.fixture(scope="module")
def results() -> dict[str, dict]:
    """One result of every function that returns a dict, on a small synthetic scene."""
    p, n = bracket(4000)
    kps = fps_keypoints(p)
    Rg, tg = gt_pose(0.5, [0, 0, 20])
    cams = cameras(4, tg)
    dets = detections(cams, p, n, kps, [(Rg, tg)], seed=2)
    index = rust_core.ModelIndex(p, n)
    (est,) = rust_core.estimate_poses(cams, dets, kps, index, params=rust_core.PoseParams(iterations=200))
    box = trimesh.creation.box((40, 20, 6))
    V, F = np.asarray(box.vertices), np.asarray(box.faces)
    cam = cams[0]
    Rc, tc = cam["cam_R_w2c"] @ Rg, cam["cam_R_w2c"] @ tg + cam["cam_t_w2c"]
    raster = rust_core.rasterize([(V @ Rc.T + tc, F)], cam["cam_K"], 64, 48, amodal=True)
    view = {**cam, "depth": np.asarray(raster["depth"], np.float32)}
    (refined,) = rust_core.refine_depth([view], V, F, [(Rg, tg)], rust_core.DepthRefineParams.depth_only())
    group = rust_core.associate_detections(cams, dets)[0]
    errors = rust_core.pose_errors(est["R"], est["t"], Rg, tg, p)
    scene = rust_core.evaluate_scene(est["R"][None], est["t"][None], [0.9], Rg[None], tg[None], p, 100.0)
    rng = np.random.default_rng(0)
    fit = rust_core.fit_confidence(rng.random(40), rng.random(40), np.full(40, 0.9), rng.random(40) < 0.5)
    return {
        "PoseEstimate": est, "Hypothesis": est["hypotheses"][0], "IcpResult": est["icp"], "RefinedPose": refined,
        "Raster": raster, "Association": group, "PoseErrors": errors, "SceneEvaluation": scene,
        "ConfidenceFit": fit, "PrecisionRecall": rust_core.precision_recall([0.9, 0.2], [True, False], 2),
        "Uncertainty": rust_core.keypoint_uncertainty(cams, dets, group["detections"], kps, np.arange(len(kps))),
        "Cloud": rust_core.depth_to_cloud(view["depth"], cam["cam_K"], cam["cam_R_w2c"], cam["cam_t_w2c"]),
    }


def test_every_result_typed_dict_is_checked():
    assert set(TYPED) == {"PoseEstimate", "Hypothesis", "IcpResult", "RefinedPose", "Raster", "Association",
                          "PoseErrors", "SceneEvaluation", "ConfidenceFit", "PrecisionRecall", "Uncertainty",
                          "Cloud"}


@pytest.mark.parametrize("name", sorted(TYPED))
def test_the_stub_names_the_keys_each_result_has(results, name):
    _keys_match(name, results[name])


def test_a_raster_without_amodal_masks_has_only_the_required_keys():
    V, F = np.asarray(trimesh.creation.box((10, 10, 10)).vertices), np.asarray(trimesh.creation.box().faces)
    K = np.array([[50.0, 0, 16], [0, 50.0, 12], [0, 0, 1]])
    raster = rust_core.rasterize([(V + np.array([0, 0, 100.0]), F)], K, 32, 24)
    _keys_match("Raster", raster)
    assert "amodal" not in raster
