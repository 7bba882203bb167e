"""Pose-estimation bindings of rust_core on synthetic scenes, with float32 and float64 inputs."""

import math

import numpy as np
import pytest
from synthetic_fusion import bracket, cameras, detections, fps_keypoints, gt_pose, rot

import rust_core

DTYPES = [np.float32, np.float64]

def _pose(**kw) -> rust_core.PoseParams:
    """PoseParams with RANSAC's own 300 iterations (these tests' scenes are small), then `kw`."""
    return rust_core.PoseParams(**{"iterations": 300, **kw})


def _refine(**kw) -> rust_core.DepthRefineParams:
    """The plain refinement (depth only, 4 iterations), then `kw`."""
    return rust_core.DepthRefineParams.depth_only(**kw)



def as_dtype(obj, dtype):
    """The same scene with every float array in `dtype`."""
    if isinstance(obj, dict):
        return {k: as_dtype(v, dtype) for k, v in obj.items()}
    if isinstance(obj, list):
        return [as_dtype(v, dtype) for v in obj]
    if isinstance(obj, np.ndarray) and obj.dtype.kind == "f":
        return obj.astype(dtype)
    return obj


def add_error(Ra, ta, Rb, tb, pts):
    return float(np.linalg.norm((pts @ Ra.T + ta) - (pts @ Rb.T + tb), axis=1).mean())


def rot_err_deg(Ra, Rb):
    return math.degrees(math.acos(np.clip((np.trace(Ra @ Rb.T) - 1) / 2, -1, 1)))


@pytest.fixture(scope="module")
def model():
    p, n = bracket()
    return p, n, fps_keypoints(p)


# --- cameras -------------------------------------------------------------------------------------
@pytest.mark.parametrize("dtype", DTYPES)
def test_project_points_inverts_depth_to_cloud(dtype):
    cam = cameras(1, np.zeros(3))[0]
    depth = np.full((48, 64), 600.0)
    depth[0, 0] = 0.0  # no measurement
    mask = np.zeros((48, 64), bool)
    mask[10:20, 5:15] = True
    mask[0, 0] = True
    out = rust_core.depth_to_cloud(
        depth.astype(dtype),
        cam["cam_K"].astype(dtype),
        cam["cam_R_w2c"].astype(dtype),
        cam["cam_t_w2c"].astype(dtype),
        mask=mask,
    )
    assert out["points"].shape == (100, 3) and out["pixels"].shape == (100,)
    assert 0 not in out["pixels"]
    uv = rust_core.project_points(
        out["points"], cam["cam_K"], cam["cam_R_w2c"].astype(dtype), cam["cam_t_w2c"].astype(dtype)
    )
    expected = np.stack([out["pixels"] % 64, out["pixels"] // 64], axis=1)
    tol = 1e-6 if dtype == np.float64 else 2e-2
    assert np.abs(uv - expected).max() < tol
    # A point behind the camera has no projection.
    behind = -cam["cam_R_w2c"].T @ cam["cam_t_w2c"] - 100 * cam["cam_R_w2c"][2]
    assert np.isnan(
        rust_core.project_points(behind[None].astype(dtype), cam["cam_K"], cam["cam_R_w2c"], cam["cam_t_w2c"])
    ).all()


def test_depth_to_cloud_rejects_mismatched_mask():
    cam = cameras(1, np.zeros(3))[0]
    with pytest.raises(ValueError):
        rust_core.depth_to_cloud(
            np.ones((4, 4)), cam["cam_K"], cam["cam_R_w2c"], cam["cam_t_w2c"], mask=np.ones((3, 4))
        )


# --- Kabsch --------------------------------------------------------------------------------------
@pytest.mark.parametrize("dtype", DTYPES)
def test_kabsch_recovers_a_rigid_transform(dtype):
    rng = np.random.default_rng(1)
    src = rng.normal(0, 50, (20, 3))
    R = rot(rng.normal(size=3), 2.0)
    t = np.array([10.0, -20.0, 500.0])
    dst = src @ R.T + t
    Re, te = rust_core.kabsch(src.astype(dtype), dst.astype(dtype))
    tol = 1e-9 if dtype == np.float64 else 1e-3
    assert np.abs(Re - R).max() < tol and np.abs(te - t).max() < tol * 500
    Rw, _ = rust_core.kabsch(src, dst, weights=np.ones(20, dtype))
    assert np.abs(Rw - R).max() < 1e-9


def test_kabsch_rejects_collinear_and_nan():
    line = np.outer(np.arange(5.0), [1, 0, 0])
    with pytest.raises(ValueError, match="collinear"):
        rust_core.kabsch(line, line)
    bad = np.ones((4, 3))
    bad[1, 1] = np.nan
    with pytest.raises(ValueError):
        rust_core.kabsch(bad, bad)
    with pytest.raises(ValueError):
        rust_core.kabsch(np.ones((4, 2)), np.ones((4, 2)))


# --- ICP -----------------------------------------------------------------------------------------
@pytest.mark.parametrize("dtype", DTYPES)
def test_icp_converges_from_a_small_perturbation(model, dtype):
    p, n, _ = model
    index = rust_core.ModelIndex(p.astype(dtype), n.astype(dtype))
    assert index.num_points == len(p) and index.bbox_diagonal > 100
    # The camera (origin, looking along +z) sees one face per model axis: the view direction
    # (0.6, -0.7, 0.8) in the model frame goes to -z, so every translation is observable.
    d = np.array([0.6, -0.7, 0.8]) / np.linalg.norm([0.6, -0.7, 0.8])
    Rg = rot([0, 0, 1], 1.0) @ rot(np.cross(d, [0, 0, -1.0]), math.acos(-d[2]))
    tg = np.array([10.0, -5.0, 600.0])
    scene_p, scene_n = bracket(6000, seed=5)
    vis = (scene_n @ Rg.T)[:, 2] < -0.1
    scene = scene_p[vis] @ Rg.T + tg
    R0 = rot([0.3, -1, 0.2], math.radians(8)) @ Rg
    t0 = tg + np.array([4.0, -3.0, 2.0])
    for res in (
        index.icp(scene.astype(dtype), R0.astype(dtype), t0.astype(dtype), max_corr_dist=20.0),
        rust_core.icp(index, scene.astype(dtype), R0, t0, max_corr_dist=20.0),
    ):
        assert res["success"] and res["converged"]
        assert add_error(res["R"], res["t"], Rg, tg, p) < 0.05
        assert res["inlier_fraction"] > 0.95 and 0 < res["iterations"] <= 30
    far = index.icp(scene, rot([1, 0, 0], 2.5) @ Rg, tg + 30, max_corr_dist=20.0)
    assert not far["success"] or add_error(far["R"], far["t"], Rg, tg, p) < 0.05


def test_icp_errors(model):
    p, n, _ = model
    index = rust_core.ModelIndex(p, n)
    with pytest.raises(ValueError, match="unknown parameter"):
        index.icp(p[:10], np.eye(3), np.zeros(3), max_corr=3)
    with pytest.raises(ValueError):
        index.icp(np.zeros((0, 3)), np.eye(3), np.zeros(3))
    with pytest.raises(ValueError):
        index.icp(p[:10], 2 * np.eye(3), np.zeros(3))
    with pytest.raises(ValueError):
        rust_core.ModelIndex(p, np.zeros_like(n))
    with pytest.raises(ValueError):
        index.icp(p[:10], np.eye(3), np.zeros(3), kernel="cauchy")


# --- fusion, RANSAC, pipeline --------------------------------------------------------------------
@pytest.mark.parametrize("dtype", DTYPES)
def test_association_and_uncertainty(model, dtype):
    p, n, kps = model
    poses = [gt_pose(0.3, [-60, 0, 20]), gt_pose(2.0, [70, 10, 20])]
    cams = cameras(4, np.array([0, 0, 20.0]))
    dets = detections(cams, p, n, kps, poses)
    cams_d, dets_d = as_dtype(cams, dtype), as_dtype(dets, dtype)
    groups = rust_core.associate_detections(cams_d, dets_d, assoc_radius=10.0)
    assert sorted(sorted(g["detections"]) for g in groups) == [[0, 2, 4, 6], [1, 3, 5, 7]]
    for g in groups:
        Rg, tg = poses[g["detections"][0] % 2]
        centre = kps[-1] @ Rg.T + tg
        assert np.linalg.norm(g["centre"] - centre) < 1.0
        # At the true keypoints every heatmap peaks (h ≈ 1): U ≈ 0; 5 mm off it is much larger.
        true_kps = kps @ Rg.T + tg
        u = rust_core.keypoint_uncertainty(cams_d, dets_d, g["detections"], true_kps.astype(dtype), np.arange(len(kps)))
        assert u["u"].shape == (len(kps),) and (u["n_views"] == 4).all()
        assert u["u"].max() < 0.5
        off = rust_core.keypoint_uncertainty(cams_d, dets_d, g["detections"], true_kps + 5.0, np.arange(len(kps)))
        assert (off["u"] > u["u"] + 1.0).all()
        allv = rust_core.keypoint_uncertainty(
            cams_d, dets_d, g["detections"], true_kps, np.arange(len(kps)), views="all"
        )
        assert (allv["n_views"] == 4).all()


@pytest.mark.parametrize("dtype", DTYPES)
def test_ransac_recovers_the_pose_deterministically(model, dtype):
    p, n, kps = model
    Rg, tg = gt_pose(0.7, [5, -8, 20])
    cams = cameras(8, tg)
    dets = as_dtype(detections(cams, p, n, kps, [(Rg, tg)], seed=3, pixels=100), dtype)
    cams = as_dtype(cams, dtype)
    hyps = rust_core.ransac_pose(cams, dets, list(range(8)), kps.astype(dtype), params=_pose(seed=7))
    assert 1 <= len(hyps) <= 5
    best = hyps[0]
    assert np.linalg.norm(best["t"] - tg) <= 0.2 and rot_err_deg(best["R"], Rg) <= 0.5
    again = rust_core.ransac_pose(cams, dets, list(range(8)), kps.astype(dtype), params=_pose(seed=7))
    assert np.array_equal(again[0]["R"], best["R"]) and again[0]["score"] == best["score"]
    # Only one view still gives a pose.
    one = rust_core.ransac_pose(cams, dets[:1], [0], kps, params=_pose())
    assert len(one) >= 1
    # No candidates: no pose, no exception.
    empty = [dict(d, candidates=np.zeros((0, len(kps), 3)), points=np.zeros((0, 3)), pixels=np.zeros(0)) for d in dets]
    assert rust_core.ransac_pose(cams, empty, list(range(8)), kps, params=_pose()) == []


@pytest.mark.parametrize("dtype", DTYPES)
def test_estimate_poses_finds_both_objects(model, dtype):
    p, n, kps = model
    poses = [gt_pose(0.3, [-60, 0, 20]), gt_pose(2.0, [70, 10, 20])]
    cams = cameras(8, np.array([0, 0, 20.0]))
    dets = detections(cams, p, n, kps, poses, seed=1)
    index = rust_core.ModelIndex(p, n)
    out = rust_core.estimate_poses(as_dtype(cams, dtype), as_dtype(dets, dtype), kps.astype(dtype), index,
                                   params=_pose(seed=1))
    assert len(out) == 2
    for Rg, tg in poses:
        assert min(add_error(o["R"], o["t"], Rg, tg, p) for o in out) < 0.1
    for o in out:
        assert len(o["detections"]) == 8 and o["icp"]["success"]
        assert 0.3 < o["confidence"] <= 1.0 and o["inlier_fraction"] > 0.95
        assert o["cloud_filtered"] < o["cloud_points"] and len(o["hypotheses"]) >= 1


@pytest.mark.parametrize("dtype", DTYPES)
def test_estimate_poses_twins_only_add_starts(model, dtype):
    """An identity twin repeats each start (same best pose); a half turn about the bracket's long
    axis, a wrong start for this asymmetric part, loses to the right pose on confidence."""
    from binsight.cad.twins import half_turn

    p, n, kps = model
    poses = [gt_pose(0.3, [-60, 0, 20]), gt_pose(2.0, [70, 10, 20])]
    cams = cameras(8, np.array([0, 0, 20.0]))
    dets = detections(cams, p, n, kps, poses, seed=1)
    index = rust_core.ModelIndex(p, n)
    base = rust_core.estimate_poses(cams, dets, kps, index, params=_pose(seed=1))
    twins = np.stack([np.eye(4), half_turn(np.array([1.0, 0.0, 0.0]))]).astype(dtype)
    out = rust_core.estimate_poses(cams, dets, kps, index, params=_pose(seed=1), twins=twins)
    assert len(out) == len(base) == 2
    for a, b in zip(sorted(base, key=lambda o: o["t"][0]), sorted(out, key=lambda o: o["t"][0]), strict=True):
        np.testing.assert_allclose(a["R"], b["R"], atol=1e-9)
        assert a["confidence"] == pytest.approx(b["confidence"])
    with pytest.raises(ValueError):
        rust_core.estimate_poses(cams, dets, kps, index, params=_pose(), twins=np.ones((1, 3, 3)))


def test_estimate_poses_accepts_flat_candidates_and_rejects_bad_input(model):
    p, n, kps = model
    Rg, tg = gt_pose(1.0, [0, 0, 20])
    cams = cameras(4, tg)
    dense = detections(cams, p, n, kps, [(Rg, tg)], seed=2)
    flat = []
    for d in dense:
        npix, k, _ = d["candidates"].shape
        flat.append(
            dict(
                d,
                candidates=d["candidates"].reshape(-1, 3),
                kp_index=np.tile(np.arange(k), npix),
                pixels=np.repeat(d["pixels"], k),
                points=np.repeat(d["points"], k, axis=0),
            )
        )
    index = rust_core.ModelIndex(p, n)
    out = rust_core.estimate_poses(cams, flat, kps, index, params=_pose())
    assert len(out) == 1 and add_error(out[0]["R"], out[0]["t"], Rg, tg, p) < 0.1
    bad = [dict(d) for d in dense]
    bad[0]["candidates"] = bad[0]["candidates"].copy()
    bad[0]["candidates"][0, 0, 0] = np.nan
    with pytest.raises(ValueError, match=r"detections\[0\]"):
        rust_core.estimate_poses(cams, bad, kps, index, params=_pose())
    with pytest.raises(ValueError):
        rust_core.estimate_poses(cams, dense, kps[:4], index, params=_pose())
    with pytest.raises(ValueError, match="coincident"):  # collinear ones are a continuous symmetry's axis
        rust_core.estimate_poses(cams, dense, np.zeros((len(kps), 3)), index, params=_pose())
    with pytest.raises(ValueError, match="unknown parameter"):
        rust_core.estimate_poses(cams, dense, kps, index, params=_pose(iters=3))
    assert rust_core.estimate_poses(cams, [], kps, index, params=_pose()) == []


def test_estimate_poses_given_groups_skip_association_and_are_checked(model):
    p, n, kps = model
    Rg, tg = gt_pose(0.8, [0, 0, 20])
    cams = cameras(4, tg)
    dets = detections(cams, p, n, kps, [(Rg, tg)], seed=4)
    index = rust_core.ModelIndex(p, n)
    # A radius below the single-view centre noise splits the object; a given group keeps it whole.
    split = _pose(assoc_radius=1e-3)
    assert all(len(o["detections"]) == 1 for o in rust_core.estimate_poses(cams, dets, kps, index, params=split))
    out = rust_core.estimate_poses(cams, dets, kps, index, params=split, groups=[{"detections": [0, 1, 2, 3]}])
    assert len(out) == 1 and out[0]["detections"] == [0, 1, 2, 3]
    assert add_error(out[0]["R"], out[0]["t"], Rg, tg, p) < 0.1
    start = {"detections": [0, 1, 2, 3], "R": Rg, "t": tg + 2.0}
    assert len(rust_core.estimate_poses(cams, dets, kps, index, params=_pose(), groups=[start])) == 1
    for bad, msg in [
        ([{"detections": [0, 9]}], r"groups\[0\].*out of range"),
        ([{"detections": []}], r"groups\[0\].*empty"),
        ([{"detections": [0], "R": Rg}], r"groups\[0\].*both 'R' and 't'"),
        ([[0, 1]], r"groups\[0\].*expected a dict"),
    ]:
        with pytest.raises(ValueError, match=msg):
            rust_core.estimate_poses(cams, dets, kps, index, params=_pose(), groups=bad)


# --- confidence ----------------------------------------------------------------------------------
@pytest.mark.parametrize("dtype", DTYPES)
def test_confidence_and_fit(dtype):
    u = np.array([0.5, 1.0, 0.5, 0.5], dtype)
    r = np.array([0.3, 0.3, 0.6, 0.3], dtype)
    f = np.array([0.95, 0.95, 0.95, 0.5], dtype)
    c = rust_core.confidence(u, r, f)
    assert c.shape == (4,) and (c[1:] < c[0]).all()
    assert np.isclose(c[0], math.exp(-(0.5 + 0.3 + 2 * 0.05)), rtol=1e-6)
    rng = np.random.default_rng(0)
    correct = rng.random(300) < 0.6
    rmse = np.where(correct, 0.2, 0.3) + rng.random(300) * np.where(correct, 0.1, 2.0)
    fit = rust_core.fit_confidence(
        (0.5 + 2 * rng.random(300)).astype(dtype),
        rmse.astype(dtype),
        np.full(300, 0.9, dtype),
        correct,
        target_precision=0.95,
    )
    assert fit["achieved"] and fit["precision"] >= 0.95 and fit["recall"] > 0.8
    acc = rust_core.confidence(
        (0.5 + 2 * rng.random(300)),
        rmse,
        np.full(300, 0.9),
        w_kp=fit["w_kp"],
        w_rmse=fit["w_rmse"],
        w_outlier=fit["w_outlier"],
    )
    assert acc.shape == (300,)
    with pytest.raises(ValueError):
        rust_core.confidence(u, r[:2], f)


# --- metrics -------------------------------------------------------------------------------------
def test_symmetry_transforms_follow_bop_toolkit():
    info = {
        "symmetries_discrete": [np.diag([-1.0, -1.0, 1.0, 1.0])],
        "symmetries_continuous": [{"axis": [0, 0, 1], "offset": [0, 0, 0]}],
    }
    s = rust_core.symmetry_transforms(info, max_sym_disc_step=0.05)
    assert s.shape == (2 * math.ceil(math.pi / 0.05), 4, 4)
    assert np.allclose(s[0], np.eye(4))
    assert rust_core.symmetry_transforms({}).shape == (1, 4, 4)


@pytest.mark.parametrize("dtype", DTYPES)
def test_pose_errors_match_definitions(model, dtype):
    p, _, _ = model
    Rg, tg = gt_pose(0.5, [0, 0, 600])
    e = rust_core.pose_errors(Rg.astype(dtype), (tg + np.array([3.0, 4.0, 0.0])).astype(dtype), Rg, tg, p.astype(dtype))
    tol = 1e-9 if dtype == np.float64 else 1e-3
    assert abs(e["add"] - 5) < tol and abs(e["te"] - 5) < tol and abs(e["mssd"] - 5) < tol
    assert e["adi"] <= e["add"] + 1e-9 and e["re"] < 0.05
    # 180° about z for a model made symmetric about z: ADD large, ADI/MSSD/re_sym zero.
    sym_p = np.vstack([p, p * [-1, -1, 1]])
    flip = np.diag([-1.0, -1.0, 1.0])
    info = {"symmetries_discrete": [np.block([[flip, np.zeros((3, 1))], [np.zeros((1, 3)), np.ones((1, 1))]])]}
    syms = rust_core.symmetry_transforms(info)
    e2 = rust_core.pose_errors((Rg @ flip).astype(dtype), tg.astype(dtype), Rg, tg, sym_p, symmetries=syms)
    assert e2["add"] > 10 and e2["adi"] < 1e-3 and e2["mssd"] < 1e-3 and e2["add_sym"] < 1e-3
    assert abs(e2["re"] - 180) < 1e-3 and e2["re_sym"] < 1e-3 and e2["te_sym"] < 1e-3


@pytest.mark.parametrize("dtype", DTYPES)
def test_matching_evaluation_and_precision_recall(model, dtype):
    m = rust_core.match_poses(np.array([0.2, 0.9, 0.5], dtype), np.array([[1, 50], [0.5, 50], [9, 3]], dtype), 5.0)
    assert m.tolist() == [-1, 0, 1]
    p, _, _ = model
    gts = [gt_pose(0.3, [-60, 0, 600]), gt_pose(2.0, [70, 10, 600])]
    R_gt = np.stack([g[0] for g in gts])
    t_gt = np.stack([g[1] for g in gts])
    # Estimates: near gt 0 (best score), a duplicate of gt 0, and one 50 mm off gt 1.
    R_est = np.stack([R_gt[0], R_gt[0], R_gt[1]])
    t_est = np.stack([t_gt[0] + 1, t_gt[0] + 0.5, t_gt[1] + 50])
    ev = rust_core.evaluate_scene(
        R_est.astype(dtype),
        t_est.astype(dtype),
        np.array([0.9, 0.8, 0.7], dtype),
        R_gt.astype(dtype),
        t_gt.astype(dtype),
        p,
        102.0,
    )
    assert ev["errors"].shape == (3, 2) and ev["matches"].tolist() == [0, -1, -1]
    assert ev["tp"].tolist() == [True, False, False] and ev["n_correct"] == 1 and ev["correct_detection_rate"] == 0.5
    pr = rust_core.precision_recall(np.array([0.9, 0.8, 0.7], dtype), ev["tp"], ev["n_gt"])
    assert pr["precision"].tolist() == [1.0, 0.5, 1 / 3] and pr["recall"].tolist() == [0.5, 0.5, 0.5]
    assert abs(pr["average_precision"] - 0.5) < 1e-12
    with pytest.raises(ValueError):
        rust_core.precision_recall([0.5], [True, False], 1)
    with pytest.raises(ValueError):
        rust_core.evaluate_scene(R_est, t_est, [1.0], R_gt, t_gt, p, 102.0)


# --- depth refinement ----------------------------------------------------------------------------
def l_part_mesh():
    import trimesh

    a = trimesh.creation.box((80, 20, 6))
    b = trimesh.creation.box((6, 20, 27))
    b.apply_translation((-37, 0, 16.5))
    m = trimesh.util.concatenate([a, b])
    return np.asarray(m.vertices), np.asarray(m.faces)


def rendered_views(V, F, cams, R, t, noise_mm, outlier_fraction, seed):
    rng = np.random.default_rng(seed)
    views = []
    for c in cams:
        Rc, tc = c["cam_R_w2c"] @ R, c["cam_R_w2c"] @ t + c["cam_t_w2c"]
        d = np.asarray(rust_core.rasterize([(V @ Rc.T + tc, F)], c["cam_K"], 640, 480)["depth"], np.float32)
        seen = d > 0
        d[seen] += rng.normal(0, noise_mm, seen.sum()).astype(np.float32)
        out = seen & (rng.uniform(size=d.shape) < outlier_fraction)
        d[out] += 15.0  # e.g. the bin seen through a missed dot: far outside the band
        views.append({**c, "depth": d})
    return views


@pytest.mark.parametrize("dtype", DTYPES)
def test_refine_depth_pulls_an_offset_pose_onto_noisy_depth_with_outliers(dtype):
    V, F = l_part_mesh()
    Rg, tg = gt_pose(0.8, [0.0, 0.0, 0.0])
    views = rendered_views(V, F, cameras(4, np.zeros(3)), Rg, tg, 0.3, 0.1, seed=3)
    views = [{**v, "depth": v["depth"].astype(dtype)} for v in views]
    R0, t0 = rot([0.3, -0.5, 0.8], math.radians(2.5)) @ Rg, tg + np.array([1.5, -1.2, 1.0])
    before = add_error(R0, t0, Rg, tg, V)
    (r,) = rust_core.refine_depth(views, V.astype(dtype), F, [(R0, t0)], _refine(iterations=10))
    assert r["success"] and r["pixels"] > 1000 and 0 < r["rmse"] < 0.5 and r["iterations"] <= 10
    assert add_error(r["R"], r["t"], Rg, tg, V) < 0.1 < before
    assert rot_err_deg(r["R"], Rg) < 0.1


def test_refine_depth_leaves_a_pose_without_depth_and_names_bad_input():
    V, F = l_part_mesh()
    R0, t0 = gt_pose(0.1, [0.0, 0.0, 0.0])
    cams = cameras(2, np.zeros(3))
    empty = [{**c, "depth": np.zeros((480, 640), np.float32)} for c in cams]
    (r,) = rust_core.refine_depth(empty, V, F, [(R0, t0)], _refine())
    assert not r["success"] and np.allclose(r["R"], R0) and np.allclose(r["t"], t0)
    # no iteration was ever supported, so there is no last supported pose to keep
    (r,) = rust_core.refine_depth(empty, V, F, [(R0, t0)], _refine(keep_last_supported=True))
    assert not r["success"] and np.allclose(r["t"], t0)
    with pytest.raises(ValueError, match="keep_last_supported: expected true or false"):
        rust_core.refine_depth(empty, V, F, [(R0, t0)], _refine(keep_last_supported="yes"))
    # the turn search: nothing to search on without depth, and its step is checked
    (r,) = rust_core.refine_depth(empty, V, F, [(R0, t0)], _refine(search_steps=3))
    assert not r["success"] and np.allclose(r["t"], t0)
    with pytest.raises(ValueError, match="search_step_deg"):
        rust_core.refine_depth(empty, V, F, [(R0, t0)], _refine(search_steps=3, search_step_deg=0.0))
    with pytest.raises(ValueError, match="search_step_deg"):
        rust_core.refine_depth(empty, V, F, [(R0, t0)], _refine(search_steps=10, search_step_deg=20.0))
    (r,) = rust_core.refine_depth(empty, V, F, [(R0, t0)], _refine(search_steps=3, search_refine_each=True))
    assert not r["success"] and r["support"] is None
    with pytest.raises(ValueError, match="search_margin"):
        rust_core.refine_depth(empty, V, F, [(R0, t0)], _refine(search_margin=float("nan")))
    (r,) = rust_core.refine_depth(empty, V, F, [(R0, t0)], _refine(search_steps=0, search_shift_mm=[2.0, 4.0]))
    assert not r["success"] and np.allclose(r["t"], t0)
    with pytest.raises(ValueError, match="search_shift_mm"):
        rust_core.refine_depth(empty, V, F, [(R0, t0)], _refine(search_shift_mm=[2.0, 0.0]))
    with pytest.raises(ValueError, match="search_shift_mm"):
        rust_core.refine_depth(empty, V, F, [(R0, t0)], _refine(search_shift_mm=[[2.0]]))
    (r,) = rust_core.refine_depth(empty, V, F, [(R0, t0)], _refine(search_steps=3, search_outline_weight=None))
    assert not r["success"]
    for bad in (-1.0, float("nan")):
        with pytest.raises(ValueError, match="search_outline_weight"):
            rust_core.refine_depth(empty, V, F, [(R0, t0)], _refine(search_outline_weight=bad))
    with pytest.raises(ValueError, match="search_outline_weight: expected a number or None"):
        rust_core.refine_depth(empty, V, F, [(R0, t0)], _refine(search_outline_weight="heavy"))
    with pytest.raises(ValueError, match="search_outline_focal_px"):
        rust_core.refine_depth(empty, V, F, [(R0, t0)], _refine(search_outline_focal_px=-1.0))
    with pytest.raises(ValueError, match="search_finalists"):
        rust_core.refine_depth(empty, V, F, [(R0, t0)], _refine(search_finalists=0))
    for key, bad in (("search_crease_weight", -1.0), ("search_crease_deg", 0.0), ("crease_weight", float("nan")),
                     ("crease_focal_px", -5.0), ("crease_clear_px", float("inf"))):
        with pytest.raises(ValueError, match=key):
            rust_core.refine_depth(empty, V, F, [(R0, t0)], _refine(**{key: bad}))
    with pytest.raises(ValueError, match="tau_end"):
        rust_core.refine_depth(empty, V, F, [(R0, t0)], _refine(tau_start=2.0, tau_end=3.0))
    with pytest.raises(ValueError, match="unknown parameter"):
        rust_core.refine_depth(empty, V, F, [(R0, t0)], _refine(taus=2.0))
    with pytest.raises(ValueError, match=r"views\[1\]: missing key 'depth'"):
        rust_core.refine_depth([empty[0], cams[1]], V, F, [(R0, t0)], _refine())
    with pytest.raises(ValueError, match="faces"):
        rust_core.refine_depth(empty, V, F + len(V), [(R0, t0)], _refine())
    with pytest.raises(ValueError, match=r"poses\[0\]"):
        rust_core.refine_depth(empty, V, F, [(R0, t0 * np.nan)], _refine())


def test_refine_depth_silhouette_term_fixes_a_sideways_offset_depth_cannot_see():
    # A 60 x 40 x 4 mm plate seen from straight above: its depth is the same wherever it lies
    # sideways, so only the outline in the grey image (noisy, as rendered) can bring it back.
    import trimesh

    plate = trimesh.creation.box((60, 40, 4))
    V, F = np.asarray(plate.vertices), np.asarray(plate.faces)
    cam = {"cam_K": np.array([[600.0, 0, 320], [0, 600, 240], [0, 0, 1]]),
           "cam_R_w2c": np.diag([1.0, -1.0, -1.0]), "cam_t_w2c": np.array([0.0, 0.0, 600.0])}
    Rg, tg = rot([0, 0, 1], 0.3), np.zeros(3)
    (view,) = rendered_views(V, F, [cam], Rg, tg, 0.3, 0.0, seed=5)
    rng = np.random.default_rng(6)
    gray = np.where(view["depth"] > 0, 180.0, 60.0) + rng.normal(0, 3, view["depth"].shape)
    start = [(Rg, tg + np.array([1.2, -0.9, 0.0]))]
    (depth_only,) = rust_core.refine_depth([view], V, F, start, _refine(iterations=10))
    assert np.linalg.norm(depth_only["t"] - tg) > 1.0
    (r,) = rust_core.refine_depth([{**view, "gray": gray}], V, F, start, _refine(iterations=10, edge_weight=4.0))
    assert r["success"] and r["edges"] > 150
    assert np.linalg.norm(r["t"] - tg) < 0.15 and rot_err_deg(r["R"], Rg) < 0.3
    with pytest.raises(ValueError, match=r"views\[0\]\.gray: shape"):
        rust_core.refine_depth([{**view, "gray": gray[:10]}], V, F, start, _refine(edge_weight=4.0))
    with pytest.raises(ValueError, match="edge_weight"):
        rust_core.refine_depth([view], V, F, start, _refine(edge_weight=-1.0))


def test_the_configs_refinement_brings_home_a_part_with_little_depth_by_its_outline():
    # A shiny part: stereo finds 3% of it (under 200 depth pixels over 4 views), the grey image
    # still shows its outline. The default floor (100 pixels) refines it; the old 1000 left it.
    from binsight.config.validate import DepthRefineConfig
    from binsight.pose.fusion import depth_refine_params

    V, F = l_part_mesh()
    Rg, tg = gt_pose(0.8, [0.0, 0.0, 0.0])
    views = shiny_l_part_views(Rg, tg)
    R0, t0 = rot([0.3, -0.5, 0.8], math.radians(2.5)) @ Rg, tg + np.array([1.5, -1.2, 1.0])
    assert add_error(R0, t0, Rg, tg, V) > 2.5
    (r,) = rust_core.refine_depth(views, V, F, [(R0, t0)], depth_refine_params(DepthRefineConfig()))
    assert r["success"] and 100 <= r["pixels"] < 300 and r["edges"] > 500
    assert add_error(r["R"], r["t"], Rg, tg, V) < 0.1 and rot_err_deg(r["R"], Rg) < 0.3
    (left,) = rust_core.refine_depth(views, V, F, [(R0, t0)], depth_refine_params(DepthRefineConfig(min_pixels=1000)))
    assert not left["success"] and np.allclose(left["t"], t0)


def shiny_l_part_views(Rg, tg, seed=4):
    """4 views of the L part as stereo sees a shiny one: 3% of its depth, its whole outline."""
    V, F = l_part_mesh()
    rng = np.random.default_rng(seed)
    views = []
    for v in rendered_views(V, F, cameras(4, np.zeros(3)), Rg, tg, 0.3, 0.0, seed=3):
        seen = v["depth"] > 0
        gray = np.where(seen, 180.0, 60.0) + rng.normal(0, 3, seen.shape)
        depth = np.where(seen & (rng.uniform(size=seen.shape) < 0.03), v["depth"], 0).astype(np.float32)
        views.append({**v, "depth": depth, "gray": gray})
    return views


def test_the_configs_turn_search_brings_home_a_shiny_part_turned_past_the_refinements_reach():
    # Turned 20-24 deg about its short axes, the part's few depth pixels leave the band and the
    # refinement gives the pose back; the default search refines its turns and one comes home.
    from binsight.config.validate import DepthRefineConfig
    from binsight.pose.fusion import depth_refine_params

    V, F = l_part_mesh()
    Rg, tg = gt_pose(0.8, [0.0, 0.0, 0.0])
    views = shiny_l_part_views(Rg, tg)
    c = V.mean(0)
    for axis, deg in (([0, 1, 0], 20), ([0, 0, 1], 24)):
        Ra = rot(axis, math.radians(deg))
        R0, t0 = Rg @ Ra, tg + Rg @ (c - Ra @ c)
        no_search = depth_refine_params(DepthRefineConfig(search_steps=0))
        (plain,) = rust_core.refine_depth(views, V, F, [(R0, t0)], no_search)
        assert not plain["success"] and np.allclose(plain["R"], R0)
        (r,) = rust_core.refine_depth(views, V, F, [(R0, t0)], depth_refine_params(DepthRefineConfig()))
        assert r["success"] and r["support"] is not None
        assert add_error(r["R"], r["t"], Rg, tg, V) < 0.1 and rot_err_deg(r["R"], Rg) < 0.3


def test_a_pose_far_less_confident_than_the_best_is_refined_without_the_turn_search():
    from binsight.config.validate import DepthRefineConfig
    from binsight.pose.fusion import Estimate, depth_refine_params, depth_refined

    V, F = l_part_mesh()
    Rg, tg = gt_pose(0.8, [0.0, 0.0, 0.0])
    views = shiny_l_part_views(Rg, tg)
    c = V.mean(0)
    Ra = rot([1, 0, 0], math.radians(10))
    R0, t0 = Rg @ Ra, tg + Rg @ (c - Ra @ c)
    cams, depths, grays = [{k: v[k] for k in ("cam_K", "cam_R_w2c", "cam_t_w2c")} for v in views], \
        [v["depth"] for v in views], [v["gray"] for v in views]
    cfg = DepthRefineConfig(duplicate_radius_fraction=0.0)
    (searched,) = rust_core.refine_depth(views, V, F, [(R0, t0)], depth_refine_params(cfg))
    (plain,) = rust_core.refine_depth(views, V, F, [(R0, t0)], depth_refine_params(cfg, search=False))
    assert searched["success"] and plain["success"] and not np.array_equal(searched["R"], plain["R"])
    est = [Estimate(R0, t0, conf, 0.0, 0.0, 1.0, [0]) for conf in (1.0, 0.005)]
    best, weak = depth_refined(est, cams, depths, grays, V, F, cfg)
    assert np.array_equal(best.R, searched["R"]) and np.array_equal(weak.R, plain["R"])
    assert weak.support == plain["support"] is not None
    every = depth_refined(est, cams, depths, grays, V, F, cfg.model_copy(update={"search_min_confidence_ratio": 0.0}))
    assert all(np.array_equal(e.R, searched["R"]) for e in every)


def test_every_depth_refine_setting_of_the_config_reaches_refine_depth():
    from binsight.config.validate import DepthRefineConfig
    from binsight.pose.fusion import DEPTH_REFINE_PARAMS, depth_refine_params

    cfg = DepthRefineConfig(keep_last_supported=True, search_steps=2, search_step_deg=10.0,
                            search_refine_each=False, search_below_pixels=7, search_rounds=2,
                            search_margin=3.5, search_margin_fraction=0.25, search_iterations=6,
                            search_shift_mm=[2.0, 4.0], search_outline_weight=12.0,
                            search_outline_focal_px=700.0, search_finalists=4, search_crease_weight=0.5,
                            search_crease_deg=40.0, crease_weight=2.0, crease_focal_px=700.0,
                            crease_clear_px=2.0)
    params = depth_refine_params(cfg)
    # all but what depth_refined and the Estimator read: enabled, merge radius, band diameter, the axis turns'
    # two and moves, the search's confidence ratio
    assert len(DEPTH_REFINE_PARAMS) == len(DepthRefineConfig.model_fields) - 7
    assert params.keep_last_supported is True
    assert (params.search_steps, params.search_step_deg) == (2, 10.0)
    assert params.search_refine_each is False
    assert params.search_shift_mm == [2.0, 4.0]
    assert (params.search_outline_weight, params.search_outline_focal_px) == (12.0, 700.0)
    assert params.search_finalists == 4
    with pytest.raises(ValueError, match="search_finalists"):
        DepthRefineConfig(search_finalists=0)
    assert [getattr(params, k) for k in ("search_crease_weight", "search_crease_deg", "crease_weight",
                                         "crease_focal_px", "crease_clear_px")] == [0.5, 40.0, 2.0, 700.0, 2.0]
    for bad in ({"search_crease_weight": -1.0}, {"search_crease_deg": 180.0}, {"crease_weight": -0.5},
                {"crease_focal_px": 0.0}, {"crease_clear_px": -1.0}):
        with pytest.raises(ValueError, match=next(iter(bad))):
            DepthRefineConfig(**bad)
    assert [getattr(params, k) for k in ("search_below_pixels", "search_rounds", "search_margin",
                                "search_margin_fraction", "search_iterations")] == [7, 2, 3.5, 0.25, 6]
    with pytest.raises(ValueError, match="search_steps x search_step_deg"):
        DepthRefineConfig(search_steps=10, search_step_deg=20.0)
    with pytest.raises(ValueError, match="search_shift_mm"):
        DepthRefineConfig(search_shift_mm=[2.0, -1.0])
    assert depth_refine_params(DepthRefineConfig()).search_shift_mm == []  # off by default
    defaults = depth_refine_params(DepthRefineConfig())
    assert (defaults.search_outline_weight, defaults.search_outline_focal_px) == (16.0, 1083.0)
    with pytest.raises(ValueError, match="search_outline_focal_px"):
        DepthRefineConfig(search_outline_focal_px=0.0)
    assert depth_refine_params(DepthRefineConfig(search_outline_weight=None)).search_outline_weight is None
    with pytest.raises(ValueError, match="search_outline_weight"):
        DepthRefineConfig(search_outline_weight=-2.0)
    V, F = l_part_mesh()
    R0, t0 = gt_pose(0.1, [0.0, 0.0, 0.0])
    empty = [{**c, "depth": np.zeros((480, 640), np.float32)} for c in cameras(1, np.zeros(3))]
    (r,) = rust_core.refine_depth(empty, V, F, [(R0, t0)], params)
    assert not r["success"]


def test_the_rust_defaults_are_the_configs():
    from binsight.config.validate import DepthRefineConfig, FusionConfig
    from binsight.pose.fusion import DEPTH_REFINE_PARAMS, POSE_PARAMS

    pose, fusion = rust_core.PoseParams(), FusionConfig()
    assert ({f: getattr(pose, f) for f in POSE_PARAMS.values()}
            == {f: getattr(fusion, k) for k, f in POSE_PARAMS.items()})
    refine, depth = rust_core.DepthRefineParams(), DepthRefineConfig()
    assert ({f: getattr(refine, f) for f in DEPTH_REFINE_PARAMS.values()}
            == {f: getattr(depth, k) for k, f in DEPTH_REFINE_PARAMS.items()})


def test_parameter_classes_refuse_unknown_names_and_wrong_types():
    with pytest.raises(ValueError, match="unknown parameter 'iters'"):
        rust_core.PoseParams(iters=3)
    with pytest.raises(ValueError, match="search_steps: expected an integer"):
        rust_core.DepthRefineParams(search_steps=-1)
    p = rust_core.DepthRefineParams.depth_only(iterations=7)
    assert (p.iterations, p.edge_weight, p.search_steps) == (7, 0.0, 0)
    with pytest.raises(TypeError):
        p.iterations = "many"
    q = rust_core.PoseParams()
    q.top_k = 3
    assert q.top_k == 3 and "top_k: 3" in repr(q)
    with pytest.raises(ValueError, match="unknown kernel"):
        rust_core.PoseParams(kernel="cauchy")



def part_views(V, F, poses, floor, seed, smear_px=1):
    """4 views of the part at poses[0] among copies at the others on `floor`, the depth smeared over
    a window of `smear_px` and noisy (1 mm), and the part's own outline in the grey image."""
    from scipy.ndimage import uniform_filter

    rng = np.random.default_rng(seed)
    views = []
    for c in cameras(4, np.zeros(3)):
        Rw, tw = c["cam_R_w2c"], c["cam_t_w2c"]
        meshes = [(V @ (Rw @ R).T + Rw @ t + tw, F) for R, t in poses]
        meshes.append((np.asarray(floor.vertices) @ Rw.T + tw, np.asarray(floor.faces)))
        depth = np.asarray(rust_core.rasterize(meshes, c["cam_K"], 640, 480)["depth"], np.float32)
        depth = uniform_filter(depth, smear_px) if smear_px > 1 else depth
        depth[depth > 0] += rng.normal(0, 1.0, int((depth > 0).sum())).astype(np.float32)
        alone = np.asarray(rust_core.rasterize(meshes[:1], c["cam_K"], 640, 480)["depth"])
        views.append({**c, "depth": depth, "gray": np.where(alone > 0, 180.0, 90.0) + rng.normal(0, 3, alone.shape)})
    return views


def smeared_nut_views(V, F, seed):
    """4 views of a 24 mm hex nut between two neighbours on a floor, its depth smeared (a 5 px window)
    as stereo sees a part a few windows across."""
    import trimesh

    floor = trimesh.creation.box((200, 200, 2))
    floor.apply_translation((0, 0, -4.5))
    poses = [(np.eye(3), np.zeros(3)), (rot([1, 0, 0], 0.3), np.array([16.0, 3.0, 3.0])),
             (rot([0, 1, 0], -0.4), np.array([-15.0, -4.0, 2.0]))]
    return part_views(V, F, poses, floor, seed, smear_px=5)


def test_a_small_parts_refinement_bands_shrink_with_it_and_keep_it_nearer_on_smeared_stereo_depth():
    # The bracket's 5-2 mm bands take in a small part's neighbours and floor; scaled to the part, the
    # refinement ends nearer the truth on average over six noise draws.
    import trimesh

    from binsight.config.validate import DepthRefineConfig
    from binsight.pose.fusion import band_scale, depth_refine_params

    nut = trimesh.creation.cylinder(radius=8.5, height=7, sections=6)
    V, F = np.asarray(nut.vertices), np.asarray(nut.faces)
    d = float(np.linalg.norm(V.max(0) - V.min(0)))
    cfg = DepthRefineConfig()
    assert band_scale(cfg.band_diameter_mm, 95.5) == band_scale(cfg.band_diameter_mm, 300.0) == 1.0
    assert depth_refine_params(cfg, d).tau_start == pytest.approx(5.0 * d / 95.0)
    start = [(np.eye(3), np.zeros(3))]
    err = {"fixed": [], "scaled": []}
    for seed in range(1, 7):
        views = smeared_nut_views(V, F, seed)
        for name, params in (("fixed", depth_refine_params(cfg)), ("scaled", depth_refine_params(cfg, d))):
            (r,) = rust_core.refine_depth(views, V, F, start, params)
            assert r["success"]
            err[name].append(add_error(np.asarray(r["R"]), np.asarray(r["t"]), np.eye(3), np.zeros(3), V))
    assert np.mean(err["scaled"]) < 0.8 * np.mean(err["fixed"])


def pipe_views(V, F, seed):
    """4 views of a 300 mm pipe along x between two neighbours on a floor: only its ends' outline
    fixes it along its axis."""
    import trimesh

    floor = trimesh.creation.box((500, 300, 2))
    floor.apply_translation((0, 0, -22.0))
    poses = [(np.eye(3), np.zeros(3)), (np.eye(3), np.array([30.0, 45.0, 0.0])),
             (np.eye(3), np.array([-40.0, -45.0, 0.0]))]
    return part_views(V, F, poses, floor, seed)


def test_a_large_parts_edge_search_widens_with_it_and_pulls_a_pipe_back_along_its_axis():
    # Depth and the long sides leave a pipe free along its axis; a start 7 mm (7 px) off lies beyond
    # the bracket's edge search, widened by the part's diameter over 95 mm its ends bring it back.
    import trimesh

    from binsight.config.validate import DepthRefineConfig
    from binsight.pose.fusion import depth_refine_params, edge_scale

    pipe = trimesh.creation.cylinder(radius=21.0, height=300.0, sections=48)
    pipe.apply_transform(trimesh.transformations.rotation_matrix(math.pi / 2, [0, 1, 0]))
    V, F = np.asarray(pipe.vertices), np.asarray(pipe.faces)
    d = float(np.linalg.norm(V.max(0) - V.min(0)))
    cfg = DepthRefineConfig()
    assert edge_scale(cfg.band_diameter_mm, 24.0) == edge_scale(cfg.band_diameter_mm, 95.0) == 1.0
    assert depth_refine_params(cfg, d).edge_kernel_px == pytest.approx(1.5 * d / 95.0)
    start = [(np.eye(3), np.array([7.0, 0.0, 0.0]))]
    slide = {"fixed": [], "scaled": []}
    for seed in range(1, 4):
        views = pipe_views(V, F, seed)
        for name, params in (("fixed", depth_refine_params(cfg)), ("scaled", depth_refine_params(cfg, d))):
            (r,) = rust_core.refine_depth(views, V, F, start, params)
            assert r["success"]
            slide[name].append(abs(float(np.asarray(r["t"])[0])))
    assert max(slide["scaled"]) < 1.0 < min(slide["fixed"])


def test_a_pipe_started_far_along_its_axis_comes_home_from_the_move_along_it_that_undoes_it():
    # 30 mm (about 30 px) off along its axis the pipe's ends lie beyond even the widened edge search;
    # refined also from moves along its continuous axis (axis_shifts), the one near -30 mm wins.
    import trimesh

    from binsight.cad.twins import axis_shifts
    from binsight.config.validate import DepthRefineConfig
    from binsight.pose.fusion import Estimate, depth_refined

    pipe = trimesh.creation.cylinder(radius=21.0, height=300.0, sections=48)
    pipe.apply_transform(trimesh.transformations.rotation_matrix(math.pi / 2, [0, 1, 0]))
    V, F = np.asarray(pipe.vertices), np.asarray(pipe.faces)
    d = float(np.linalg.norm(V.max(0) - V.min(0)))
    cfg = DepthRefineConfig(duplicate_radius_fraction=0.0)
    shifts = axis_shifts({"symmetries_continuous": [{"axis": [1.0, 0.0, 0.0], "offset": [0.0, 0.0, 0.0]}]}, d,
                         cfg.axis_shift_fractions)
    start = [Estimate(np.eye(3), np.array([30.0, 0.0, 0.0]), 1.0, 0.0, 0.0, 1.0, [0])]
    for seed in range(1, 3):
        views = pipe_views(V, F, seed)
        cams = [{k: v[k] for k in ("cam_K", "cam_R_w2c", "cam_t_w2c")} for v in views]
        args = (cams, [v["depth"] for v in views], [v["gray"] for v in views], V, F, cfg, d)
        (plain,) = depth_refined(start, *args)
        (moved,) = depth_refined(start, *args, shifts)
        assert abs(plain.t[0]) > 10.0 and abs(moved.t[0]) < 1.0 and moved.support > plain.support
