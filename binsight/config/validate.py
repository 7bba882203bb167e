"""Config of `binsight validate` (`validate:` in the YAML presets) and of `binsight demo` (`demo:`)."""

from __future__ import annotations

import itertools
from typing import Literal

from pydantic import Field, model_validator

from binsight.config.base import Section


class FusionConfig(Section):
    """Parameters handed to rust_core.estimate_poses (see rust_core.pyi for their meaning)."""

    assoc_radius_mm: float = Field(
        10.0,
        gt=0,
        le=500,
        description="Detections in different views whose centre votes lie this close, in mm, are one object.",
    )
    ransac_iterations: int = Field(
        1000,
        ge=1,
        le=100_000,
        description="RANSAC iterations per object; 1000 finds more objects than 300 at small cost.",
    )
    top_k: int = Field(5, ge=1, le=50, description="Distinct RANSAC poses per object that go on to ICP.")
    seed: int = Field(0, ge=0, description="Seed of RANSAC.")
    views: Literal["detected", "all"] = Field(
        "detected",
        description="Views of a keypoint's uncertainty: the object's detections only, or every camera that sees it.",
    )
    cloud_keep_fraction: float = Field(
        0.7, gt=0, le=1, description="Fraction of the object's cloud, least uncertain first, that ICP fits."
    )
    icp_max_corr_dist_mm: float = Field(10.0, gt=0, le=200, description="ICP's largest correspondence distance, in mm.")
    icp_max_points: int = Field(1000, ge=0, description="Cloud points ICP uses at most; 0 = all.")
    icp_max_iterations: int = Field(30, ge=1, le=1000, description="ICP's iterations at most, from each start.")
    icp_hypotheses: int = Field(
        0, ge=0, le=100, description="ICP from the best this many RANSAC hypotheses (and their twins); 0 = all top_k."
    )
    icp_first_iterations: int = Field(
        0, ge=0, le=1000,
        description="ICP iterations from every start before only the icp_finalists most confident go on; 0 = off.",
    )
    icp_finalists: int = Field(4, ge=1, le=100, description="ICP starts that go on after icp_first_iterations.")
    icp_coarse_points: int = Field(
        250, ge=0, description="Points ICP iterates on until its correspondence distance settles, then on all; 0 = all."
    )
    twin_max_fraction: float = Field(
        0.1,
        ge=0,
        le=1,
        description="ICP also tries 180° turns whose surface stays within this fraction of the diameter; 0 = off.",
    )
    w_kp: float = Field(1.0, ge=0, description="Confidence weight of the keypoint uncertainty.")
    w_rmse: float = Field(1.0, ge=0, description="Confidence weight of ICP's RMSE (mm).")
    w_outlier: float = Field(2.0, ge=0, description="Confidence weight of ICP's outlier fraction.")
    max_pixels_per_detection: int = Field(
        300,
        ge=10,
        le=100_000,
        description="Voting pixels kept per detection (a deterministic subset): the cost is linear in them.",
    )


class CameraErrorConfig(Section):
    """Errors of the camera poses the Estimator sees (never of the renders), as a robot's kinematics and
    hand-eye calibration give them: a fixed hand-eye offset and noise per view, in the camera frame."""

    translation_mm: float = Field(0.0, ge=0, le=100, description="Std of the per-view noise per axis, in mm.")
    rotation_deg: float = Field(0.0, ge=0, le=30, description="Std of the per-view rotation noise per axis, in deg.")
    hand_eye_mm: list[float] = Field(
        [0.0, 0.0, 0.0], min_length=3, max_length=3, description="Fixed hand-eye translation error (x, y, z), mm."
    )
    hand_eye_deg: list[float] = Field(
        [0.0, 0.0, 0.0], min_length=3, max_length=3, description="Fixed hand-eye rotation error (rotation vector), deg."
    )
    seed: int = Field(0, ge=0, description="Seed of the per-view noise (with the scene and image ids).")

    @property
    def active(self) -> bool:
        return bool(self.translation_mm or self.rotation_deg or any(self.hand_eye_mm) or any(self.hand_eye_deg))


class OracleConfig(Section):
    """Ground-truth heatmaps, votes and masks: the upper bound of the geometry."""

    crop_size: int = Field(64, ge=16, le=256, description="Side of the oracle's heatmap crop, in cells.")
    crop_pad: float = Field(0.15, ge=0, le=1, description="Crop side = max(w, h) of the visible box * (1 + crop_pad).")
    heatmap_sigma_cells: float = Field(
        1.5, gt=0.1, le=20, description="Sigma of the ground-truth keypoint heatmaps, in cells."
    )
    min_visib_fract: float = Field(
        0.1,
        ge=0,
        le=1,
        description="Fewest visible fraction of an instance the oracle detects (one the detector could see).",
    )
    min_px_visib: int = Field(30, ge=1, description="Fewest visible pixels of an instance the oracle detects.")


class RecropConfig(Section):
    """Ours' second pass (binsight/pose/recrop.py): re-crops where a group has no detection, fuses, drops duplicates."""

    enabled: bool = Field(True, description="Run the second pass (more objects found and a higher AP).")
    min_visible_fraction: float = Field(
        0.3,
        ge=0,
        le=1,
        description="Share of front-facing surface samples in the image, not behind the depth, for a re-crop.",
    )
    occlusion_tol_fraction: float = Field(
        0.1, gt=0, le=1, description='Depth slack of "not behind the measured depth", as a fraction of the diameter.'
    )
    surface_points: int = Field(
        3000, ge=100, le=100_000, description="Surface samples of the part used for the visibility test."
    )
    duplicate_radius_fraction: float = Field(
        0.1,
        ge=0,
        le=1,
        description="Estimates closer than this fraction of the diameter are one: the most confident stays; 0 = off.",
    )


class DepthRefineConfig(Section):
    """The last step of every method (rust_core.refine_depth): each pose polished against the views' depth and edges."""

    enabled: bool = Field(True, description="Refine the poses.")
    iterations: int = Field(
        40,
        ge=1,
        le=200,
        description="Refinement iterations; the refinement crawls, so many help the barely seen parts.",
    )
    tau_start_mm: float = Field(5.0, gt=0, le=100, description="Initial band of measured vs rendered depth, in mm.")
    tau_end_mm: float = Field(2.0, gt=0, le=100, description="Final, narrowest band, in mm.")
    band_diameter_mm: float | None = Field(
        95.0,
        gt=0,
        le=10000,
        description="Parts smaller than this (mm; the bracket: 95.5) get bands shrunk by diameter / this, and the "
        "search's pixel gate by its square; larger parts an edge kernel widened by diameter / this; None = off.",
    )
    shrink: float = Field(
        0.5,
        gt=0,
        le=1,
        description="Band factor per iteration, from tau_start_mm to tau_end_mm; 0.8 drifts the oracle.",
    )
    kernel_scale: float = Field(
        1.0, gt=0, le=10, description="Tukey scale of the depth residuals, as a fraction of the band."
    )
    min_pixels: int = Field(
        100, ge=6, description="Fewer pixels within the band over all views: the pose stays as the method left it."
    )
    keep_last_supported: bool = Field(
        False, description="When the narrowed band loses support, end at the last supported pose; off: no clear gain."
    )
    search_steps: int = Field(
        3,
        ge=0,
        le=20,
        description="Turn search: the pose also turned k x search_step_deg about each principal axis, k = +-1..this.",
    )
    search_step_deg: float = Field(8.0, gt=0, le=90, description="Angle step of the turn search, in degrees.")
    search_shift_mm: list[float] = Field(
        default_factory=list,
        max_length=10,
        description="Search shifts of +-d mm along each principal axis, beside the turns; empty = turns only.",
    )
    search_refine_each: bool = Field(
        True, description="Refine every turn, not only the best supported before refinement; keep the best refined."
    )
    search_below_pixels: int = Field(
        5000,
        ge=0,
        description="Search only where the start's refinement ends with fewer agreeing pixels (for a part of the "
        "bracket's size; scaled with band_diameter_mm); 0 = everywhere.",
    )
    search_min_confidence_ratio: float = Field(
        0.01,
        ge=0,
        le=1,
        description="Search only poses at least this fraction as confident as the call's most confident one (the "
        "rest are nearly all wrong estimates, which no turn brings home); 0 = every pose.",
    )
    search_rounds: int = Field(
        3, ge=1, le=10, description="While a turn wins, search again about the winner, up to this many rounds."
    )
    search_margin: float = Field(
        0.0, ge=0, le=1e7, description="Support by which a turn must beat the start's own refinement."
    )
    search_margin_fraction: float = Field(
        0.0,
        ge=0,
        le=10,
        description="A turn must also win by this fraction of the best support (the score's error grows with it).",
    )
    search_iterations: int = Field(
        10, ge=0, le=200, description="Iterations of each turn before the finalists run the full schedule; 0 = all."
    )
    search_outline_weight: float | None = Field(
        16.0,
        ge=0,
        le=1000,
        description="Outline weight in the search's score only, per contour px at the focal below; None = edge_weight.",
    )
    search_outline_focal_px: float | None = Field(
        1083.0,
        gt=0,
        le=1e5,
        description="Focal length in px at which search_outline_weight holds, scaled per view; None = not scaled.",
    )
    search_finalists: int = Field(
        1,
        ge=1,
        le=50,
        description="Turns best supported after search_iterations that run the full schedule; 1 = the leader alone.",
    )
    search_crease_weight: float = Field(
        1.0,
        ge=0,
        le=100,
        description="Weight of crease pixels in the search's score, times the outline's weight; 0 = off.",
    )
    search_crease_deg: float = Field(
        30.0, gt=0, lt=180, description="Faces turned apart by more than this, in degrees, make a crease."
    )
    crease_weight: float = Field(
        1.0,
        ge=0,
        le=100,
        description="Refinement pull of creases onto image edges, times edge_weight per crease pixel; 0 = off.",
    )
    crease_focal_px: float | None = Field(
        1083.0,
        gt=0,
        le=1e5,
        description="Focal length in px at which crease_weight holds, scaled per view; None = not scaled.",
    )
    crease_clear_px: float = Field(
        0.0,
        ge=0,
        le=50,
        description="Creases within this many px of the outline are left out; 0 = keep all (those carry the gain).",
    )
    duplicate_radius_fraction: float = Field(
        0.1,
        ge=0,
        le=1,
        description="Refined estimates this close (of the diameter) are one part: the best supported stays; 0 = off.",
    )
    axis_turns: int = Field(
        6,
        ge=0,
        le=36,
        description="A part nearly of revolution about its Cn axis is also refined from each pose turned by k / this "
        "of the axis's step (k = 1 .. this - 1), the best supported kept; 0 or 1 = off.",
    )
    axis_shift_fractions: list[float] = Field(
        default_factory=lambda: [0.04, 0.08, 0.12, 0.16],
        max_length=20,
        description="A part with a continuous symmetry is also refined from each pose moved by +- each of these x "
        "diameter along its axis, the best supported kept; empty = off.",
    )
    axis_turn_max_fraction: float = Field(
        0.01,
        ge=0,
        le=1,
        description="Nearly of revolution: the surface turned by half the Cn step stays within this fraction of the "
        "diameter (mean nearest-neighbour distance; the nozzle 0.006, the gear 0.016).",
    )
    edge_weight: float = Field(
        4.0,
        ge=0,
        le=1000,
        description="Silhouette term: pull of contour pixels onto image edges, as mm of depth per px; 0 = depth only.",
    )
    edge_reach_px: float = Field(
        4.0, gt=0, le=50, description="Search range for an edge along the contour's normal, in px."
    )
    edge_kernel_px: float = Field(
        1.5,
        gt=0,
        le=50,
        description="Tukey scale of the edge offsets at the last band, in px; wider by tau / tau_end before.",
    )
    edge_min_gradient: float = Field(3.0, ge=0, le=255, description="Grey levels per px that make an edge.")
    edge_occlusion_mm: float = Field(
        5.0, gt=0, le=1000, description="Measured depth nearer than the contour by this, in mm, hides it."
    )
    edge_sigma_px: float = Field(1.0, ge=0, le=10, description="Gaussian blur before the gradient, in px.")

    @model_validator(mode="after")
    def _band(self) -> DepthRefineConfig:
        if self.tau_end_mm > self.tau_start_mm:
            raise ValueError("tau_end_mm must not exceed tau_start_mm")
        if self.search_steps * self.search_step_deg > 180:
            raise ValueError("search_steps x search_step_deg must not exceed 180")
        if not all(0 < d <= 50 for d in self.search_shift_mm):
            raise ValueError("search_shift_mm: every shift must be in (0, 50] mm")
        if not all(0 < f <= 1 for f in self.axis_shift_fractions):
            raise ValueError("axis_shift_fractions: every fraction must be in (0, 1]")
        return self


class PpfConfig(Section):
    """The point-pair-feature baseline (Drost et al., OpenCV contrib's ppf_match_3d) on the fused depth."""

    enabled: bool = Field(True, description="Run it with the other baselines.")
    model_points: int = Field(5000, ge=100, le=100_000, description="Most surface samples it trains on.")
    model_spacing: float = Field(
        0.025, gt=0, le=0.5, description="Spacing of those samples, as a fraction of the diameter."
    )
    model_max_points: int = Field(
        1500, ge=50, le=20_000, description="Coarser spacing where more remain (training time grows as their square)."
    )
    relative_sampling_step: float = Field(
        0.05, gt=0, le=0.5, description="Model (and scene) sampling: grid cells per axis = 1 / this (Drost: 0.05)."
    )
    relative_distance_step: float = Field(
        0.05, gt=0, le=0.5, description="Quantisation of pair distances, as a fraction of the diameter."
    )
    scene_sample_step: float = Field(
        0.2, gt=0, le=1, description="Share of the sampled scene points used as reference points (1/5 = every 5th)."
    )
    voxel_mm: float = Field(1.5, gt=0, le=50, description="The fused cloud keeps one mean point per voxel this size.")
    floor_mm: float = Field(
        2.0, ge=0, le=100, description="Points this close to the bin floor (world z = 0) are dropped."
    )
    normal_neighbours: int = Field(10, ge=3, le=100, description="Neighbours of the scene's normal estimates.")
    max_poses: int = Field(40, ge=1, le=1000, description="The most-voted poses kept and refined by its ICP.")
    icp_iterations: int = Field(100, ge=1, le=10_000, description="Iterations of its ICP.")


class ValidateConfig(Section):
    """Validation of a trained run on held-out scenes (`binsight validate`)."""

    split: Literal["test", "train_pbr"] = Field("test", description="Dataset split validated on.")
    views: int = Field(0, ge=0, le=1024, description="Views per scene used (the first V); 0 = all.")
    depth: Literal["sensor", "ideal"] = Field(
        "sensor",
        description="ideal = every method reads the exact depth (depth_gt/), to tell its error from the sensor's.",
    )
    max_scenes: int = Field(0, ge=0, description="Scenes validated; 0 = all.")
    bop_method: str = Field(
        "binsight", pattern=r"^[A-Za-z0-9-]+$",
        description="Method name of the BOP results file METHOD_DATASET-SPLIT.csv (letters, digits, '-').",
    )
    bop_dataset: str | None = Field(
        None, pattern=r"^[A-Za-z0-9]+$",
        description="Dataset name of the results file (letters, digits); None = the dataset folder's name.",
    )
    min_visib_fract: float = Field(
        0.6, ge=0, le=1, description="Evaluated objects are this visible in most chosen views (the paper's top layer)."
    )
    error: Literal["auto", "add", "add_sym", "adi"] = Field(
        "auto", description="Pose error: ADD, ADD minimised over the symmetries (add_sym), ADD-S (adi), or auto = "
        "add_sym for discrete symmetries, adi for continuous ones, add otherwise."
    )
    correct_fraction: float = Field(
        0.1, gt=0, le=1, description="Error below this fraction of the diameter: correct (green)."
    )
    coarse_fraction: float = Field(
        0.3, gt=0, le=2, description="Error below this fraction of the diameter: coarse (yellow); above: red."
    )
    baselines: bool = Field(True, description="Also evaluate the baseline methods.")
    views_curve: list[int] = Field(
        [1, 2, 4, 8, 16],
        description="View counts of the accuracy-vs-views curve (those up to the views used, and that count).",
    )
    pose_fusion_radius_fraction: float = Field(
        0.1, gt=0, le=1, description="Pose-fusion baseline: cluster radius, as a fraction of the diameter."
    )
    min_confidence: float = Field(
        0.0, ge=0, le=1, description="Estimates below this confidence are dropped before evaluation."
    )
    accept_precision: float = Field(
        0.99, gt=0, le=1,
        description="The accept threshold written into the run's model card keeps ours' precision at least this.",
    )
    review_precision: float = Field(
        0.9, gt=0, le=1, description="The review threshold keeps this precision; below it, estimates are rejected."
    )
    write_thresholds: bool = Field(
        True, description="Write the thresholds ours reached on these test scenes into the run's model card."
    )
    report_scenes: int = Field(3, ge=0, le=1000, description="Scenes with a contact sheet in the report.")
    threads: int = Field(2, ge=1, le=256, description="CPU threads of the network inference.")
    det_threshold: float | None = Field(
        None,
        gt=0.0,
        lt=1.0,
        description="Detector centre score; None = the model card's. Lower finds more; fusion rejects the spurious.",
    )
    fusion: FusionConfig = Field(FusionConfig(), description="Multi-view fusion.")
    recrop: RecropConfig = Field(RecropConfig(), description="Ours' second pass.")
    depth_refine: DepthRefineConfig = Field(DepthRefineConfig(), description="The depth and edge refinement.")
    oracle: OracleConfig = Field(OracleConfig(), description="The ground-truth oracle.")
    camera_error: CameraErrorConfig = Field(
        CameraErrorConfig(), description="Camera-pose errors applied to what the methods see (not the oracle)."
    )
    ppf: PpfConfig = Field(PpfConfig(), description="The depth-only point-pair-feature baseline.")

    @model_validator(mode="after")
    def _fractions(self) -> ValidateConfig:
        if self.coarse_fraction <= self.correct_fraction:
            raise ValueError("coarse_fraction must be greater than correct_fraction")
        if any(v < 1 for v in self.views_curve):
            raise ValueError("views_curve entries must be at least 1")
        if self.review_precision > self.accept_precision:
            raise ValueError("review_precision must not exceed accept_precision")
        return self


class FineTuneConfig(Section):
    """One fine-tune of the recipe's network: `binsight train --init` of the run before, on more scenes."""

    train_scenes: int = Field(
        ge=1, le=100_000, description="Training scenes, all of them: the earlier runs' scenes included."
    )
    keypoint_epochs: int = Field(ge=0, le=10_000, description="Epochs of the keypoint net.")
    keypoint_lr: float = Field(1e-3, gt=0.0, le=1.0, description="Peak learning rate of the keypoint net.")
    detector_epochs: int = Field(
        0, ge=0, le=10_000, description="Epochs of the detector; 0 = keep the earlier run's detector."
    )
    detector_lr: float = Field(1e-3, gt=0.0, le=1.0, description="Peak learning rate of the detector.")


class RecipeConfig(Section):
    """`binsight fit` and `binsight demo`: the sizes of a part's end-to-end run."""

    train_scenes: int = Field(12, ge=1, le=100_000, description="Training scenes of the first training.")
    test_scenes: int = Field(3, ge=1, le=100_000, description="Test scenes validated.")
    test_objects: int = Field(
        0, ge=0, le=1_000_000,
        description="At least this many parts dropped over the test scenes: more scenes for a large part, of which "
        "few fit a bin; 0 = test_scenes as given.",
    )
    test_seed: int | None = Field(
        None, ge=0, description="Seed of the test scenes; None = generate.seed (the split keeps them apart)."
    )
    fine_tunes: list[FineTuneConfig] = Field(
        [], description="Fine-tunes after the first training, in order (OUT/run_ft1, ...); the last is validated."
    )

    @model_validator(mode="after")
    def _growing(self) -> RecipeConfig:
        sizes = [self.train_scenes, *(f.train_scenes for f in self.fine_tunes)]
        if any(b < a for a, b in itertools.pairwise(sizes)):
            raise ValueError(f"fine_tunes' train_scenes must not shrink: {sizes}")
        return self
