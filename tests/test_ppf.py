"""The point-pair-feature baseline (OpenCV contrib's ppf_match_3d) finds parts in fused depth."""

import numpy as np
import trimesh
from synthetic_bop import make_dataset

import rust_core
from binsight.config.validate import PpfConfig
from binsight.io.bop_scene import load_scene, scene_dirs
from binsight.pose.ppf import ppf_estimates, rigid, train_model, world_cloud


def test_ppf_finds_most_parts_of_a_synthetic_scene_from_exact_depth(tmp_path):
    data = make_dataset(tmp_path / "d", n_scenes=1, n_views=4, size=(320, 256), n_instances=4, split="test", seed=3)
    scene = load_scene(scene_dirs(data, "test", 0)[0], 0, ideal_depth=True)
    mesh = trimesh.load(data / "models" / "obj_000001.ply", process=False)
    cfg = PpfConfig()
    cloud = world_cloud(scene.cameras(), [scene.depth_mm(v) for v in range(len(scene.views))], cfg.voxel_mm,
                        cfg.floor_mm)
    assert len(cloud) > 1000 and (cloud[:, 2] > cfg.floor_mm).all()
    eye = np.mean([-v.R_w2c.T @ v.t_w2c.reshape(3) for v in scene.views], axis=0)
    pts = np.asarray(mesh.vertices)
    d = float(np.linalg.norm(pts.max(0) - pts.min(0)))
    est = ppf_estimates(train_model(mesh, cfg, d), cloud, eye, cfg, len(scene.views))
    assert est and all(0 <= e.confidence < 1 for e in est)
    found = 0
    for R, t in zip(scene.R_m2w, scene.t_m2w, strict=True):
        err = min(rust_core.pose_errors(e.R, e.t, R, t, pts)["add"] for e in est)
        found += err < 0.1 * d
    assert found >= 3, f"{found} of {len(scene.R_m2w)} parts within 0.1 d"


def test_a_drifted_ppf_pose_becomes_its_nearest_rotation_and_a_mirrored_or_nan_one_is_dropped():
    from scipy.spatial.transform import Rotation

    pose = np.eye(4)
    pose[:3, :3] = Rotation.from_rotvec([0.3, -0.2, 0.5]).as_matrix() * 1.003  # 3e-3 off orthonormal
    pose[:3, 3] = [10.0, -4.0, 600.0]
    R, t = rigid(pose)
    assert np.allclose(R.T @ R, np.eye(3), atol=1e-12) and np.linalg.det(R) > 0
    assert np.allclose(R, pose[:3, :3] / 1.003, atol=1e-9) and np.array_equal(t, pose[:3, 3])
    rust_core.pose_errors(R, t, R, t, np.zeros((1, 3)))  # rust_core takes it as a rotation
    mirrored, nan = pose.copy(), pose.copy()
    mirrored[:3, 2] *= -1
    nan[0, 3] = np.nan
    assert rigid(mirrored) is None and rigid(nan) is None
