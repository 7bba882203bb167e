"""Type stubs for the rust_core extension module (binsight's geometry core); checked against the module by
mypy's stubtest in `make test`, the result dicts' keys by tests/test_rust_core_stub.py."""

from typing import Any, NotRequired, TypedDict, Unpack, final

import numpy as np
import numpy.typing as npt

_Array = npt.ArrayLike
_F64 = npt.NDArray[np.float64]

# Units mm; OpenCV camera frame; pixel (u, v) = (column, row) with pixel centres at integers.
# T_w2c maps world to camera: x_c = R_w2c @ x_w + t_w2c. Poses returned as "R" (3, 3), "t" (3,)
# map model to world. Every array argument accepts float32 or float64 (or lists); bad input
# raises ValueError naming the argument.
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
#   uses the object's own detections only; views="all" every camera that sees p.
# Confidence: exp(-(w_kp*U + w_rmse*rmse + w_outlier*(1 - inlier_fraction))), U = mean -ln
#   probability per keypoint and view at the final pose, rmse = ICP inlier point-to-plane RMSE (mm).
# symmetries: None, a models_info entry (dict, discretised like bop_toolkit) or (S, 4, 4) transforms.

_Sym = dict[str, Any] | _Array | None

# --- parameters ---------------------------------------------------------------------------------

@final
class PoseParams:
    """Association, keypoint uncertainty, RANSAC, ICP, the cloud filter and the confidence weights of
    estimate_poses (RANSAC's, the uncertainty's and the symmetry step also of ransac_pose). The defaults
    are the product's (Rust's `PipelineParams::default()`); keyword arguments set fields by name."""

    assoc_radius: float
    views: str  # "detected" | "all"
    eps: float
    max_sym_disc_step: float
    iterations: int
    seed: int
    top_k: int
    temperature: float
    rigidity_tol: float
    inlier_radius: float
    lo_iterations: int
    nms_rotation_deg: float
    nms_translation: float
    max_candidates: int
    lo_max_candidates: int
    max_iterations: int
    max_corr_dist: float
    min_corr_dist: float
    shrink: float
    kernel: str  # "l2" | "huber" | "tukey"
    kernel_scale: float
    eps_rotation: float
    eps_translation: float
    inlier_dist: float
    min_inlier_fraction: float
    max_points: int
    coarse_points: int
    cloud_keep_fraction: float
    cloud_max_uncertainty: float
    icp_hypotheses: int
    icp_first_iterations: int
    icp_finalists: int
    max_uncertainty_views: int
    w_kp: float
    w_rmse: float
    w_outlier: float
    def __new__(cls, **kwargs: Any) -> PoseParams: ...

@final
class DepthRefineParams:
    """The depth refinement's parameters (docs/config.md, validate.depth_refine, says what each does).
    The defaults are the product's (Rust's `DepthRefineParams::default()`); `depth_only()` is the plain
    refinement: depth alone over 4 iterations, no outline, creases or search."""

    iterations: int
    tau_start: float
    tau_end: float
    shrink: float
    kernel_scale: float
    min_pixels: int
    eps_rotation: float
    eps_translation: float
    edge_weight: float
    edge_reach_px: float
    edge_kernel_px: float
    edge_min_gradient: float
    edge_occlusion_mm: float
    edge_sigma_px: float
    keep_last_supported: bool
    search_steps: int
    search_step_deg: float
    search_shift_mm: list[float]
    search_refine_each: bool
    search_below_pixels: int
    search_rounds: int
    search_margin: float
    search_margin_fraction: float
    search_iterations: int
    search_outline_weight: float | None
    search_outline_focal_px: float | None
    search_finalists: int
    search_crease_weight: float
    search_crease_deg: float
    crease_weight: float
    crease_focal_px: float | None
    crease_clear_px: float
    def __new__(cls, **kwargs: Any) -> DepthRefineParams: ...
    @staticmethod
    def depth_only(**kwargs: Any) -> DepthRefineParams: ...

class IcpOptions(TypedDict, total=False):
    """ICP's keyword options; absent = the default after the colon."""

    max_iterations: int  # 30
    max_corr_dist: float  # 20.0
    min_corr_dist: float  # 1.0
    shrink: float  # 0.7
    kernel: str  # "tukey" | "huber" | "l2"
    kernel_scale: float  # 1.0
    eps_rotation: float  # 1e-6
    eps_translation: float  # 1e-4
    inlier_dist: float  # 2.0
    min_inlier_fraction: float  # 0.8
    max_points: int  # 0 = all
    coarse_points: int  # iterate on this many until the correspondence distance settles; 0 = all

# --- results ------------------------------------------------------------------------------------

class Raster(TypedDict):
    depth: npt.NDArray[np.float32]  # (H, W) planar z, 0 = nothing
    index: npt.NDArray[np.int32]  # (H, W) instance seen, -1 = background
    amodal: NotRequired[npt.NDArray[np.bool_]]  # (n, H, W), with amodal=True

class Cloud(TypedDict):
    points: _F64  # (N, 3) world
    pixels: npt.NDArray[np.int64]  # (N,) flat index row * W + col

class IcpResult(TypedDict):
    R: _F64
    t: _F64
    rmse: float
    inlier_fraction: float
    iterations: int
    converged: bool
    success: bool  # trust the pose only when True

class Association(TypedDict):
    detections: list[int]
    centre: _F64 | None

class Uncertainty(TypedDict):
    u: _F64
    n_views: npt.NDArray[np.int64]

class Hypothesis(TypedDict):
    R: _F64
    t: _F64
    score: float  # sum of U
    uncertainty: float  # mean per keypoint and view
    inliers: int

class PoseEstimate(TypedDict):
    R: _F64
    t: _F64
    confidence: float
    uncertainty: float
    rmse: float
    inlier_fraction: float
    detections: list[int]
    centre: _F64 | None
    icp: IcpResult | None
    chosen: int  # index into hypotheses; len(hypotheses) = the given group's start pose
    hypotheses: list[Hypothesis]
    cloud_points: int
    cloud_filtered: int

class RefinedPose(TypedDict):
    R: _F64
    t: _F64
    success: bool
    pixels: int
    rmse: float
    edges: int
    iterations: int
    support: float | None  # the turn search's score of the kept pose; None where no search ran

class ConfidenceFit(TypedDict):
    w_kp: float
    w_rmse: float
    w_outlier: float
    threshold: float
    precision: float
    recall: float
    average_precision: float
    achieved: bool

class PoseErrors(TypedDict):
    add: float
    adi: float
    add_sym: float
    mssd: float
    re: float  # deg
    te: float
    re_sym: float
    te_sym: float

class SceneEvaluation(TypedDict):
    errors: _F64  # (E, G)
    matches: npt.NDArray[np.int64]  # (E,) matched gt index, -1 = none
    tp: npt.NDArray[np.bool_]
    n_gt: int
    n_correct: int
    correct_detection_rate: float

class PrecisionRecall(TypedDict):
    thresholds: _F64
    precision: _F64
    recall: _F64
    average_precision: float

# --- geometry -----------------------------------------------------------------------------------

def rasterize(
    instances: list[tuple[_Array, _Array]], K: _Array, width: int, height: int, amodal: bool = False
) -> Raster:
    """Z-buffer of meshes (vertices, faces) in the camera frame (mm)."""

def project_points(points: _Array, K: _Array, R_w2c: _Array, t_w2c: _Array) -> _F64:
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
) -> Cloud:
    """Masked depth (H, W) (times depth_scale = mm, 0 = none) as world points."""

def kabsch(src: _Array, dst: _Array, weights: _Array | None = None) -> tuple[_F64, _F64]:
    """(R, t) minimising sum w*|R src + t - dst|^2 (no scale); collinear input -> ValueError."""

@final
class ModelIndex:
    """Dense model samples (N, 3) with normals (N, 3) and their kd-tree, built once, reused."""

    def __new__(cls, points: _Array, normals: _Array) -> ModelIndex: ...
    @property
    def num_points(self) -> int: ...
    @property
    def bbox_diagonal(self) -> float: ...
    def icp(self, scene: _Array, R: _Array, t: _Array, **options: Unpack[IcpOptions]) -> IcpResult:
        """Point-to-plane ICP of the world cloud from model->world (R, t)."""

def icp(model: ModelIndex, scene: _Array, R: _Array, t: _Array, **options: Unpack[IcpOptions]) -> IcpResult:
    """Same as model.icp(scene, R, t, ...)."""

# --- pose estimation ----------------------------------------------------------------------------

def associate_detections(
    cameras: list[dict[str, Any]], detections: list[dict[str, Any]], assoc_radius: float = 10.0
) -> list[Association]:
    """Groups detections across views by their centre votes."""

def keypoint_uncertainty(
    cameras: list[dict[str, Any]],
    detections: list[dict[str, Any]],
    group: list[int],
    points: _Array,
    kp_index: _Array,
    eps: float = 1e-4,
    views: str = "detected",
) -> Uncertainty:
    """U_k(p) of world points over the views of `group`."""

def ransac_pose(
    cameras: list[dict[str, Any]],
    detections: list[dict[str, Any]],
    group: list[int],
    model_keypoints: _Array,
    symmetries: _Sym = None,
    params: PoseParams | None = None,
) -> list[Hypothesis]:
    """Up to top_k distinct poses, lowest sum of U first; [] when there is no pose. Deterministic per seed."""

def estimate_poses(
    cameras: list[dict[str, Any]],
    detections: list[dict[str, Any]],
    model_keypoints: _Array,
    model: ModelIndex,
    symmetries: _Sym = None,
    params: PoseParams | None = None,
    twins: _Array | None = None,
    groups: list[dict[str, Any]] | None = None,
) -> list[PoseEstimate]:
    """Association, uncertainty, RANSAC, filtered ICP and confidence for one object type. twins: (S, 4, 4)
    model-frame near-symmetries that ICP also starts from. groups: instead of associating, a list of
    {"detections": [indices, at most one per view], "R", "t" (optional: a start pose for ICP beside the
    RANSAC hypotheses)}, each fused as one object."""

def refine_depth(
    views: list[dict[str, Any]],
    vertices: _Array,
    faces: _Array,
    poses: list[tuple[_Array, _Array]],
    params: DepthRefineParams | None = None,
    turns: _Array | None = None,
) -> list[RefinedPose]:
    """Polishes each (R, t) model-to-world pose against the views' sensor depth along the camera rays
    (projective point-to-plane ICP on the mesh rendered at the pose) and, with edge_weight > 0, its
    rendered outline and creases against the edges of each view's grey image. views: dicts with cam_K,
    cam_R_w2c, cam_t_w2c, "depth" (H, W) in mm, 0 = none, and optionally "gray" (H, W) grey levels.
    turns: (S, 4, 4) model-frame transforms each pose is also refined from, the best supported kept."""

# --- scoring and metrics ------------------------------------------------------------------------

def confidence(
    uncertainty: _Array,
    rmse: _Array,
    inlier_fraction: _Array,
    w_kp: float = 1.0,
    w_rmse: float = 1.0,
    w_outlier: float = 2.0,
) -> _F64:
    """exp(-(w_kp*U + w_rmse*rmse + w_outlier*(1 - inlier_fraction))) element-wise."""

def fit_confidence(
    uncertainty: _Array, rmse: _Array, inlier_fraction: _Array, correct: _Array, target_precision: float = 0.95
) -> ConfidenceFit:
    """Grid search of the weights and a confidence threshold accepting the most correct poses at
    precision >= target."""

def symmetry_transforms(model_info: dict[str, Any], max_sym_disc_step: float = 0.01) -> _F64:
    """(S, 4, 4) symmetry transforms of a models_info entry, identity first (bop_toolkit's)."""

def pose_errors(
    R_est: _Array, t_est: _Array, R_gt: _Array, t_gt: _Array, model_points: _Array, symmetries: _Sym = None
) -> PoseErrors:
    """bop_toolkit's pose errors, and the translation and rotation error to the nearest symmetric pose."""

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
) -> SceneEvaluation:
    """Errors, matches and the correct-detection rate (error < fraction * diameter) of one scene."""

def error_matrix(
    R_est: _Array,
    t_est: _Array,
    R_gt: _Array,
    t_gt: _Array,
    model_points: _Array,
    symmetries: _Sym = None,
    error_type: str = "mssd",
    cap: float = ...,
    K: _Array | None = None,
) -> _F64:
    """(E, G) errors of every estimate against every ground truth ("mssd", "mspd" in px with K, or
    "add", "adi", "add_sym"), inf where not below cap."""

def precision_recall(scores: _Array, tp: _Array, n_gt: int) -> PrecisionRecall:
    """The precision-recall curve over pooled estimates, and its average precision."""
