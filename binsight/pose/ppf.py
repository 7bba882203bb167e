"""The paper's depth-only baseline: Drost et al.'s point pair features ("Model Globally, Match
Locally", CVPR 2010) as OpenCV contrib's `ppf_match_3d` implements them, on the views' depth fused
into one world point cloud, each pose refined by its ICP and ranked by its own votes."""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
import trimesh
from scipy.spatial.transform import Rotation

import rust_core
from binsight.config.validate import PpfConfig
from binsight.pose.fusion import Estimate


@dataclass
class PpfModel:
    """A trained detector and the model cloud (N, 6: mm and unit normals, float32) ICP aligns."""

    detector: cv2.ppf_match_3d.PPF3DDetector
    cloud: np.ndarray


def train_model(mesh: trimesh.Trimesh, cfg: PpfConfig, diameter: float) -> PpfModel:
    """The point-pair table of an even surface sampling of the model, one point per cell of
    model_spacing x the diameter (coarser where that leaves over model_max_points): OpenCV's own
    sampling divides each axis' range alike, which keeps every point of a thin part (5000 points of a
    5 mm pin: hours of training)."""
    pts, faces = trimesh.sample.sample_surface_even(mesh, cfg.model_points, seed=0)
    spacing = cfg.model_spacing * diameter
    while True:  # training time grows with the square of the points: coarser until few enough
        # One sample per cell: the first, so that its normal is its face's.
        _, first = np.unique(np.floor(pts / spacing).astype(np.int64), axis=0, return_index=True)
        if len(first) <= cfg.model_max_points:
            break
        spacing *= 1.25
    keep = np.sort(first)
    cloud = np.hstack([pts[keep], mesh.face_normals[faces[keep]]]).astype(np.float32)
    detector = cv2.ppf_match_3d.PPF3DDetector(cfg.relative_sampling_step, cfg.relative_distance_step)
    detector.trainModel(cloud)
    return PpfModel(detector, cloud)


def world_cloud(cameras: list[dict], depths: list[np.ndarray], voxel_mm: float, floor_mm: float) -> np.ndarray:
    """Every view's valid depth back-projected into the world frame, one mean point per voxel; points
    within floor_mm of the bin floor (binsight's world z = 0) left out, as a plane would swamp the votes."""
    chunks = [rust_core.depth_to_cloud(depth, cam["cam_K"], cam["cam_R_w2c"], cam["cam_t_w2c"])["points"]
              for cam, depth in zip(cameras, depths, strict=True)]
    pts = np.concatenate(chunks) if chunks else np.zeros((0, 3))
    pts = pts[pts[:, 2] > floor_mm]
    if not len(pts):
        return pts
    keys, inverse = np.unique(np.floor(pts / voxel_mm).astype(np.int64), axis=0, return_inverse=True)
    inverse = inverse.reshape(-1)
    sums = np.zeros((len(keys), 3))
    np.add.at(sums, inverse, pts)
    return sums / np.bincount(inverse)[:, None]


def ppf_estimates(model: PpfModel, cloud: np.ndarray, viewpoint: np.ndarray, cfg: PpfConfig,
                  n_views: int) -> list[Estimate]:
    """Poses (model -> world) of the part in the cloud, most votes first."""
    if len(cloud) < 3:
        return []
    _, scene = cv2.ppf_match_3d.computeNormalsPC3d(cloud.astype(np.float32), cfg.normal_neighbours, True,
                                                   tuple(float(x) for x in viewpoint))
    results = model.detector.match(scene, cfg.scene_sample_step, cfg.relative_sampling_step)
    results = sorted(results, key=lambda r: -r.numVotes)[:cfg.max_poses]
    if not results:
        return []
    icp = cv2.ppf_match_3d.ICP(cfg.icp_iterations, 0.005, 2.5, 8)
    _, results = icp.registerModelToScene(model.cloud, scene, results)
    views = list(range(n_views))
    # Confidence: v / (v + 1) of the votes v, in [0, 1) like ours; only its ranking means anything.
    out = []
    for r in results:
        if (pose := rigid(np.asarray(r.pose, float))) is not None:
            out.append(Estimate(R=pose[0], t=pose[1], confidence=float(r.numVotes) / (float(r.numVotes) + 1.0),
                                uncertainty=float(r.residual), rmse=float(r.residual), inlier_fraction=float("nan"),
                                views=views))
    return out


def rigid(pose: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
    """A 4x4 pose's nearest rotation and its translation; None if it is not finite or mirrors."""
    # OpenCV's ICP composes its updates in float: on a diffuse eye bolt's pile one of its rotations was
    # more than rust_core's 1e-3 off a rotation matrix (refused, ending validate).
    R, t = pose[:3, :3], pose[:3, 3]
    if not (np.isfinite(pose).all() and np.linalg.det(R) > 0):
        return None
    return Rotation.from_matrix(R).as_matrix(), t.copy()
