"""Pose-estimation bindings of rust_core on synthetic scenes, with float32 and float64 inputs."""

import math

import numpy as np
import pytest

rust_core = pytest.importorskip("rust_core")

DTYPES = [np.float32, np.float64]
K_CAM = np.array([[600.0, 0, 320], [0, 600, 240], [0, 0, 1]])


# --- synthetic data ------------------------------------------------------------------------------
BOXES = [
    ((-40, -20, -10), (40, 20, 10)),
    ((20, -20, 10), (40, 0, 50)),
    ((-40, 20, -10), (-10, 35, 0)),
]


def bracket(n=12000, seed=0):
    """Surface samples and normals of an asymmetric three-box bracket (mm)."""
    rng = np.random.default_rng(seed)
    pts, nrm = [], []
    for bi, (lo, hi) in enumerate(BOXES):
        lo, hi = np.array(lo, float), np.array(hi, float)
        for ax in range(3):
            a1, a2 = (ax + 1) % 3, (ax + 2) % 3
            area = (hi[a1] - lo[a1]) * (hi[a2] - lo[a2])
            m = int(n * area / 20000)
            for side in (0, 1):
                p = lo + rng.random((m, 3)) * (hi - lo)
                p[:, ax] = lo[ax] if side == 0 else hi[ax]
                probe = p.copy()
                probe[:, ax] += -0.01 if side == 0 else 0.01
                keep = np.ones(m, bool)
                for bj, (lo2, hi2) in enumerate(BOXES):
                    if bj == bi:
                        continue
                    lo2, hi2 = np.array(lo2) + 1e-9, np.array(hi2) - 1e-9
                    for q in (p, probe):
                        keep &= ~np.all((q > lo2) & (q < hi2), axis=1)
                nn = np.zeros((m, 3))
                nn[:, ax] = -1 if side == 0 else 1
                pts.append(p[keep])
                nrm.append(nn[keep])
    return np.concatenate(pts), np.concatenate(nrm)


def fps_keypoints(points, k=10):
    idx = [0]
    d = np.linalg.norm(points - points[0], axis=1)
    for _ in range(k - 1):
        i = int(np.argmax(d))
        idx.append(i)
        d = np.minimum(d, np.linalg.norm(points - points[i], axis=1))
    return np.vstack([points[idx], points.mean(axis=0)])


def rot(axis, angle):
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    x = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + math.sin(angle) * x + (1 - math.cos(angle)) * x @ x


def cameras(n, target):
    cams = []
    for i in range(n):
        az = i / n * 2 * math.pi + 0.3
        el = math.radians(50)
        eye = target + 600 * np.array([math.cos(el) * math.cos(az), math.cos(el) * math.sin(az), math.sin(el)])
        z = (target - eye) / np.linalg.norm(target - eye)
        x = np.cross(z, [0, 0, 1.0])
        x /= np.linalg.norm(x)
        y = np.cross(z, x)
        r_c2w = np.stack([x, y, z], axis=1)
        cams.append(
            {"cam_K": K_CAM.copy(), "cam_R_w2c": r_c2w.T, "cam_t_w2c": -r_c2w.T @ eye, "width": 640, "height": 480}
        )
    return cams


def gt_pose(yaw, t):
    return rot([0, 0, 1], yaw) @ rot([1, 0, 0], 0.4), np.asarray(t, float)


def detections(cams, points, normals, kps, poses, seed=0, pixels=60, outliers=0.3, sigma_px=3.0):
    """One detection per camera and object: Gaussian heatmaps, dense (P, K, 3) votes."""
    rng = np.random.default_rng(seed)
    dets = []
    for vi, cam in enumerate(cams):
        R, t = cam["cam_R_w2c"], cam["cam_t_w2c"]
        eye = -R.T @ t
        for Rg, tg in poses:
            kc = (kps @ Rg.T + tg) @ R.T + t
            uv = (kc @ K_CAM.T)[:, :2] / kc[:, 2:3]
            s = 2.0
            x0, y0 = np.floor(uv.min(0) - 25)
            w, h = np.ceil((uv.max(0) + 25 - [x0, y0]) / s).astype(int)
            a, b = np.meshgrid(np.arange(w), np.arange(h))
            u, v = x0 + (a + 0.5) * s - 0.5, y0 + (b + 0.5) * s - 0.5
            hm = np.exp(
                -((u[None] - uv[:, 0, None, None]) ** 2 + (v[None] - uv[:, 1, None, None]) ** 2) / (2 * sigma_px**2)
            )
            pw = points @ Rg.T + tg
            vis = np.einsum("ij,ij->i", normals @ Rg.T, eye - pw) > 0
            pc = pw[vis] @ R.T + t
            q = np.rint((pc @ K_CAM.T)[:, :2] / pc[:, 2:3]).astype(int)
            flat = q[:, 1] * 640 + q[:, 0]
            _, first = np.unique(flat, return_index=True)
            sel = first[rng.permutation(len(first))[:pixels]]
            n = len(sel)
            votes = kc[None] + rng.normal(0, 1.0, (n, len(kps), 3))
            bad = rng.random((n, len(kps))) < outliers
            votes[bad] = kc[-1] + (rng.random((bad.sum(), 3)) - 0.5) * 120
            dets.append(
                {
                    "view": vi,
                    "heatmaps": hm,
                    "crop": [x0, y0, s, s],
                    "candidates": votes,
                    "pixels": flat[sel],
                    "points": pc[sel],
                }
            )
    return dets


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
    hyps = rust_core.ransac_pose(cams, dets, list(range(8)), kps.astype(dtype), seed=7)
    assert 1 <= len(hyps) <= 5
    best = hyps[0]
    assert np.linalg.norm(best["t"] - tg) <= 0.2 and rot_err_deg(best["R"], Rg) <= 0.5
    again = rust_core.ransac_pose(cams, dets, list(range(8)), kps.astype(dtype), seed=7)
    assert np.array_equal(again[0]["R"], best["R"]) and again[0]["score"] == best["score"]
    # Only one view still gives a pose.
    one = rust_core.ransac_pose(cams, dets[:1], [0], kps)
    assert len(one) >= 1
    # No candidates: no pose, no exception.
    empty = [dict(d, candidates=np.zeros((0, len(kps), 3)), points=np.zeros((0, 3)), pixels=np.zeros(0)) for d in dets]
    assert rust_core.ransac_pose(cams, empty, list(range(8)), kps) == []


@pytest.mark.parametrize("dtype", DTYPES)
def test_estimate_poses_finds_both_objects(model, dtype):
    p, n, kps = model
    poses = [gt_pose(0.3, [-60, 0, 20]), gt_pose(2.0, [70, 10, 20])]
    cams = cameras(8, np.array([0, 0, 20.0]))
    dets = detections(cams, p, n, kps, poses, seed=1)
    index = rust_core.ModelIndex(p, n)
    out = rust_core.estimate_poses(as_dtype(cams, dtype), as_dtype(dets, dtype), kps.astype(dtype), index, seed=1)
    assert len(out) == 2
    for Rg, tg in poses:
        assert min(add_error(o["R"], o["t"], Rg, tg, p) for o in out) < 0.1
    for o in out:
        assert len(o["detections"]) == 8 and o["icp"]["success"]
        assert 0.3 < o["confidence"] <= 1.0 and o["inlier_fraction"] > 0.95
        assert o["cloud_filtered"] < o["cloud_points"] and len(o["hypotheses"]) >= 1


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
    out = rust_core.estimate_poses(cams, flat, kps, index)
    assert len(out) == 1 and add_error(out[0]["R"], out[0]["t"], Rg, tg, p) < 0.1
    bad = [dict(d) for d in dense]
    bad[0]["candidates"] = bad[0]["candidates"].copy()
    bad[0]["candidates"][0, 0, 0] = np.nan
    with pytest.raises(ValueError, match=r"detections\[0\]"):
        rust_core.estimate_poses(cams, bad, kps, index)
    with pytest.raises(ValueError):
        rust_core.estimate_poses(cams, dense, kps[:4], index)
    with pytest.raises(ValueError, match="collinear"):
        rust_core.estimate_poses(cams, dense, np.outer(np.arange(len(kps)), [1.0, 0, 0]), index)
    with pytest.raises(ValueError, match="unknown parameter"):
        rust_core.estimate_poses(cams, dense, kps, index, iters=3)
    assert rust_core.estimate_poses(cams, [], kps, index) == []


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
    assert e2["add"] > 10 and e2["adi"] < 1e-3 and e2["mssd"] < 1e-3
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
