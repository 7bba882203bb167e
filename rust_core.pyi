"""Type stubs for the rust_core extension module (binsight's geometry core)."""

from typing import Any

import numpy as np
import numpy.typing as npt

_Array = npt.ArrayLike

# --- rasterisation -----------------------------------------------------------------------------
def rasterize(
    instances: list[tuple[_Array, _Array]], K: _Array, width: int, height: int, amodal: bool = False
) -> dict[str, npt.NDArray[Any]]:
    """Z-buffer of meshes in the camera frame (mm): {"depth", "index", and "amodal" (n, H, W)}."""

# --- pose estimation (fusion, RANSAC, ICP, scoring, metrics) ----------------------------------
# Units mm; OpenCV camera frame; pixel (u, v) = (column, row) with pixel centres at integers.
# T_w2c maps world to camera: x_c = R_w2c @ x_w + t_w2c. Poses returned as {"R": (3, 3), "t": (3,)}
# map model to world. Every array argument accepts float32 or float64 (or lists); bad input
# raises ValueError.
#
# camera dict: {"cam_K": (3, 3), "cam_R_w2c": (3, 3), "cam_t_w2c": (3,)} (scene_camera.json's keys;
#   "K", "R_w2c", "t_w2c" also accepted), optional "width", "height" (used by views="all").
# detection dict (one object in one view):
#   "view": index into cameras;
#   "heatmaps": (K, h, w) probabilities over a crop; the last keypoint (K-1) is the object centre;
#   "crop": (x0, y0, sx, sy): (x0, y0) = top-left image pixel of the crop, (sx, sy) = image pixels
#       per heatmap cell; cell (a, b) has its centre at u = x0 + (a + 0.5)*sx - 0.5,
#       v = y0 + (b + 0.5)*sy - 0.5 (cv2.resize convention). Bilinear between cell centres;
#       outside the crop the probability is eps;
#   dense votes: "candidates" (P, K, 3) camera frame, one row per voting pixel, "points" (P, 3) the
#       pixel's measured 3D point (camera frame), optional "pixels" (P,) flat index row*W + col;
#   or flat votes: "candidates" (N, 3), "kp_index" (N,), "pixels" (N,), "points" (N, 3).
# Uncertainty: U_k(p) = sum over views of -ln(max(h_k(project(p)), eps)). views="detected" (default)
#   uses the object's own detections only; views="all" every camera that sees p, taking the max over
#   that view's detections (-ln eps where none covers p): more evidence, but occluded/missed views
#   penalise and the number of terms varies with p.
# Confidence: exp(-(w_kp*U + w_rmse*rmse + w_outlier*(1 - inlier_fraction))), U = mean -ln
#   probability per keypoint and view at the final pose, rmse = ICP inlier point-to-plane RMSE (mm).
# symmetries: None, a models_info entry (dict, discretised like bop_toolkit) or (S, 4, 4) transforms.

_Pose = dict[str, npt.NDArray[np.float64]]
_Sym = dict[str, Any] | _Array | None

def project_points(points: _Array, K: _Array, R_w2c: _Array, t_w2c: _Array) -> npt.NDArray[np.float64]:
    """(N, 2) pixel coordinates of world points; NaN rows for points behind the camera."""

def depth_to_cloud(
    depth: _Array,
    K: _Array,
    R_w2c: _Array,
    t_w2c: _Array,
    mask: _Array | None = None,
    depth_scale: float = 1.0,
    min_depth: float = 0.0,
    max_depth: float = ...,
) -> dict[str, npt.NDArray[Any]]:
    """Masked depth (H, W) (times depth_scale = mm, 0 = none) -> {"points": (N, 3) world, "pixels": (N,)}."""

def kabsch(
    src: _Array, dst: _Array, weights: _Array | None = None
) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]:
    """(R, t) minimising sum w*|R src + t - dst|^2 (no scale); collinear input -> ValueError."""

class ModelIndex:
    """Dense model samples (N, 3) with normals (N, 3) and their kd-tree, built once, reused."""

    def __init__(self, points: _Array, normals: _Array) -> None: ...
    @property
    def num_points(self) -> int: ...
    @property
    def bbox_diagonal(self) -> float: ...
    def icp(self, scene: _Array, R: _Array, t: _Array, **params: Any) -> dict[str, Any]:
        """Point-to-plane ICP of the world cloud from model->world (R, t). params: max_iterations=30,
        max_corr_dist=20.0, min_corr_dist=1.0, shrink=0.7, kernel="tukey"|"huber"|"l2",
        kernel_scale=1.0, eps_rotation=1e-6, eps_translation=1e-4, inlier_dist=2.0,
        min_inlier_fraction=0.8, max_points=0 (all), coarse_points=0 (iterate on a subsample of
        this many points until the correspondence distance settles; 0 = all points throughout).
        Returns {"R", "t", "rmse", "inlier_fraction", "iterations", "converged", "success"}; trust
        the pose only when success is True."""

def icp(model: ModelIndex, scene: _Array, R: _Array, t: _Array, **params: Any) -> dict[str, Any]:
    """Same as model.icp(scene, R, t, **params)."""

def associate_detections(
    cameras: list[dict[str, Any]], detections: list[dict[str, Any]], assoc_radius: float = 10.0
) -> list[dict[str, Any]]:
    """Groups detections across views by their centre votes: [{"detections": [int], "centre": (3,) | None}]."""

def keypoint_uncertainty(
    cameras: list[dict[str, Any]],
    detections: list[dict[str, Any]],
    group: list[int],
    points: _Array,
    kp_index: _Array,
    eps: float = 1e-4,
    views: str = "detected",
) -> dict[str, npt.NDArray[Any]]:
    """U_k(p) of world points over the views of `group`: {"u": (N,), "n_views": (N,)}."""

def ransac_pose(
    cameras: list[dict[str, Any]],
    detections: list[dict[str, Any]],
    group: list[int],
    model_keypoints: _Array,
    symmetries: _Sym = None,
    **params: Any,
) -> list[dict[str, Any]]:
    """Up to top_k distinct poses, lowest sum of U first; [] when there is no pose. Deterministic per
    seed. params: iterations=300, seed=0, top_k=5, temperature=1.0, rigidity_tol=5.0,
    inlier_radius=3.0, lo_iterations=5, nms_rotation_deg=15.0, nms_translation=10.0,
    max_candidates=0, lo_max_candidates=256, eps=1e-4, views="detected", max_sym_disc_step=0.01.
    Each: {"R", "t", "score" (sum of U), "uncertainty" (mean per keypoint and view), "inliers"}."""

def estimate_poses(
    cameras: list[dict[str, Any]],
    detections: list[dict[str, Any]],
    model_keypoints: _Array,
    model: ModelIndex,
    symmetries: _Sym = None,
    **params: Any,
) -> list[dict[str, Any]]:
    """Association, uncertainty, RANSAC, filtered ICP and confidence for one object type. params:
    ransac_pose's and ModelIndex.icp's (icp defaults here: max_corr_dist=10.0, max_points=1000,
    coarse_points=250),
    assoc_radius=10.0, cloud_keep_fraction=0.7, cloud_max_uncertainty=inf, icp_hypotheses=0 (all),
    max_uncertainty_views=8, w_kp=1.0, w_rmse=1.0, w_outlier=2.0, groups=None: instead of associating,
    a list of {"detections": [indices, at most one per view], "R", "t" (optional: a start pose for ICP
    beside the RANSAC hypotheses)}, each fused as one object (detections in no group are unused; a pose
    from the start has chosen == len(hypotheses)). One dict per object with a pose:
    {"R", "t", "confidence", "uncertainty", "rmse", "inlier_fraction", "detections", "centre",
    "icp" (dict | None), "chosen", "hypotheses", "cloud_points", "cloud_filtered"}."""

def refine_depth(
    views: list[dict[str, Any]],
    vertices: _Array,
    faces: _Array,
    poses: list[tuple[_Array, _Array]],
    **params: Any,
) -> list[dict[str, Any]]:
    """Polishes each (R, t) model-to-world pose against the views' sensor depth along the camera rays
    (projective point-to-plane ICP on the mesh rendered at the pose) and, with edge_weight > 0,
    its rendered outline against the nearest edge of each view's grey image. views: dicts with cam_K,
    cam_R_w2c, cam_t_w2c, "depth" (H, W) in mm, 0 = none, and optionally "gray" (H, W) grey levels.
    params: iterations=4, tau_start=5.0, tau_end=2.0 (mm band of measured vs rendered depth,
    shrinking by shrink=0.5 per iteration), kernel_scale=1.0 (Tukey scale, of the band),
    min_pixels=50 (fewer: the pose is left as it was), eps_rotation=1e-5, eps_translation=1e-3;
    the silhouette term: edge_weight=0.0 (per contour pixel, px against mm of depth), edge_reach_px=4
    (search along the contour's normal), edge_kernel_px=1.5 (Tukey scale at tau_end, wider by
    tau / tau_end before), edge_min_gradient=3.0, edge_occlusion_mm=5.0 (a contour with measured
    depth this much nearer is hidden), edge_sigma_px=1.0 (blur before the gradient); the turn search
    (off at search_steps=0 with no shifts): search_steps, search_step_deg=8, search_shift_mm=[] (the
    start also moved by +-d mm along each principal axis, each d > 0), search_refine_each, search_below_pixels,
    search_rounds=1, search_margin=0 and search_margin_fraction=0 (a turn must beat the best support
    by margin + fraction x that support), search_iterations, search_finalists=1 (the turns best
    supported after search_iterations that run the full schedule; >= 1) (rust_core DepthRefineParams). One dict
    per pose: {"R", "t", "success", "pixels", "rmse", "edges", "iterations", "support"}."""

def confidence(
    uncertainty: _Array,
    rmse: _Array,
    inlier_fraction: _Array,
    w_kp: float = 1.0,
    w_rmse: float = 1.0,
    w_outlier: float = 2.0,
) -> npt.NDArray[np.float64]:
    """exp(-(w_kp*U + w_rmse*rmse + w_outlier*(1 - inlier_fraction))) element-wise."""

def fit_confidence(
    uncertainty: _Array, rmse: _Array, inlier_fraction: _Array, correct: _Array, target_precision: float = 0.95
) -> dict[str, Any]:
    """Grid search of the weights and a confidence threshold accepting the most correct poses at
    precision >= target: {"w_kp", "w_rmse", "w_outlier", "threshold", "precision", "recall",
    "average_precision", "achieved"}."""

def symmetry_transforms(model_info: dict[str, Any], max_sym_disc_step: float = 0.01) -> npt.NDArray[np.float64]:
    """(S, 4, 4) symmetry transforms of a models_info entry, identity first (bop_toolkit's)."""

def pose_errors(
    R_est: _Array, t_est: _Array, R_gt: _Array, t_gt: _Array, model_points: _Array, symmetries: _Sym = None
) -> dict[str, float]:
    """bop_toolkit pose_error: {"add", "adi", "mssd", "re" (deg), "te", "re_sym", "te_sym"}."""

def match_poses(scores: _Array, errors: _Array, thresholds: _Array | float) -> npt.NDArray[np.int64]:
    """Highest score first, each ground truth once: matched gt index per estimate, -1 if none."""

def evaluate_scene(
    R_est: _Array,
    t_est: _Array,
    scores: _Array,
    R_gt: _Array,
    t_gt: _Array,
    model_points: _Array,
    diameter: float,
    symmetries: _Sym = None,
    error_type: str = "add",
    correct_fraction: float = 0.1,
) -> dict[str, Any]:
    """Errors (E, G), matches, tp, n_gt, n_correct, correct_detection_rate (error < fraction*diameter)."""

def precision_recall(scores: _Array, tp: _Array, n_gt: int) -> dict[str, Any]:
    """{"thresholds", "precision", "recall", "average_precision"} over pooled estimates."""
