//! `PoseParams`: the per-scene method's parameters as one flat Python class, its defaults those of
//! `PipelineParams::default()` (flat, so `p.iterations = 5` sets what it says rather than a copy).

use super::convert::to_py;
use super::kwargs::Kw;
use super::pose::{ransac_params, view_mode, weights};
use crate::metrics;
use crate::pose::fusion::ViewMode;
use crate::pose::icp::{IcpParams, Kernel};
use crate::pose::pipeline::PipelineParams;
use crate::pose::ransac::RansacParams;
use crate::pose::score::ScoreWeights;
use pyo3::prelude::*;
use pyo3::types::PyDict;

/// Association, keypoint uncertainty, RANSAC, ICP, the cloud filter and the confidence weights of
/// rust_core.estimate_poses (RANSAC's and the uncertainty's also of ransac_pose). Units mm.
#[pyclass(
    name = "PoseParams",
    module = "rust_core",
    get_all,
    set_all,
    from_py_object
)]
#[derive(Debug, Clone)]
pub(super) struct PyPoseParams {
    /// Association radius for the centre keypoints across views.
    assoc_radius: f64,
    /// "detected" (the object's own detections) or "all" (every view that sees the point).
    views: String,
    /// Probability floor in -ln(max(h, eps)).
    eps: f64,
    /// The discretisation step of continuous symmetries (and of `twins`), as bop_toolkit's.
    max_sym_disc_step: f64,
    iterations: usize,
    seed: u64,
    top_k: usize,
    temperature: f64,
    rigidity_tol: f64,
    inlier_radius: f64,
    lo_iterations: usize,
    nms_rotation_deg: f64,
    nms_translation: f64,
    max_candidates: usize,
    lo_max_candidates: usize,
    max_iterations: usize,
    max_corr_dist: f64,
    min_corr_dist: f64,
    shrink: f64,
    /// ICP's robust kernel: "l2", "huber" or "tukey".
    kernel: String,
    kernel_scale: f64,
    eps_rotation: f64,
    eps_translation: f64,
    inlier_dist: f64,
    min_inlier_fraction: f64,
    max_points: usize,
    coarse_points: usize,
    cloud_keep_fraction: f64,
    cloud_max_uncertainty: f64,
    icp_hypotheses: usize,
    /// Iterations every ICP start runs before only the most confident go on (0 = all to the end).
    icp_first_iterations: usize,
    /// Starts that go on to ICP's limit after `icp_first_iterations`.
    icp_finalists: usize,
    max_uncertainty_views: usize,
    w_kp: f64,
    w_rmse: f64,
    w_outlier: f64,
}

fn view_name(v: ViewMode) -> &'static str {
    match v {
        ViewMode::Detected => "detected",
        ViewMode::AllViews => "all",
    }
}

fn kernel_name(k: Kernel) -> &'static str {
    match k {
        Kernel::L2 => "l2",
        Kernel::Huber => "huber",
        Kernel::Tukey => "tukey",
    }
}

impl PyPoseParams {
    fn from_core(p: &PipelineParams, step: f64) -> Self {
        let (r, i, w) = (&p.ransac, &p.icp, &p.weights);
        PyPoseParams {
            assoc_radius: p.assoc_radius,
            views: view_name(p.views).to_string(),
            eps: p.eps,
            max_sym_disc_step: step,
            iterations: r.iterations,
            seed: r.seed,
            top_k: r.top_k,
            temperature: r.temperature,
            rigidity_tol: r.rigidity_tol,
            inlier_radius: r.inlier_radius,
            lo_iterations: r.lo_iterations,
            nms_rotation_deg: r.nms_rotation_deg,
            nms_translation: r.nms_translation,
            max_candidates: r.max_candidates,
            lo_max_candidates: r.lo_max_candidates,
            max_iterations: i.max_iterations,
            max_corr_dist: i.max_corr_dist,
            min_corr_dist: i.min_corr_dist,
            shrink: i.shrink,
            kernel: kernel_name(i.kernel).to_string(),
            kernel_scale: i.kernel_scale,
            eps_rotation: i.eps_rotation,
            eps_translation: i.eps_translation,
            inlier_dist: i.inlier_dist,
            min_inlier_fraction: i.min_inlier_fraction,
            max_points: i.max_points,
            coarse_points: i.coarse_points,
            cloud_keep_fraction: p.cloud_keep_fraction,
            cloud_max_uncertainty: p.cloud_max_uncertainty,
            icp_hypotheses: p.icp_hypotheses,
            icp_first_iterations: p.icp_first_iterations,
            icp_finalists: p.icp_finalists,
            max_uncertainty_views: p.max_uncertainty_views,
            w_kp: w.w_kp,
            w_rmse: w.w_rmse,
            w_outlier: w.w_outlier,
        }
    }

    pub(super) fn ransac(&self) -> RansacParams {
        RansacParams {
            iterations: self.iterations,
            seed: self.seed,
            top_k: self.top_k,
            temperature: self.temperature,
            rigidity_tol: self.rigidity_tol,
            inlier_radius: self.inlier_radius,
            lo_iterations: self.lo_iterations,
            nms_rotation_deg: self.nms_rotation_deg,
            nms_translation: self.nms_translation,
            max_candidates: self.max_candidates,
            lo_max_candidates: self.lo_max_candidates,
        }
    }

    fn icp(&self) -> PyResult<IcpParams> {
        Ok(IcpParams {
            max_iterations: self.max_iterations,
            max_corr_dist: self.max_corr_dist,
            min_corr_dist: self.min_corr_dist,
            shrink: self.shrink,
            kernel: self.kernel.parse().map_err(to_py)?,
            kernel_scale: self.kernel_scale,
            eps_rotation: self.eps_rotation,
            eps_translation: self.eps_translation,
            inlier_dist: self.inlier_dist,
            min_inlier_fraction: self.min_inlier_fraction,
            max_points: self.max_points,
            coarse_points: self.coarse_points,
        })
    }

    pub(super) fn view_mode(&self) -> PyResult<ViewMode> {
        self.views.parse().map_err(to_py)
    }

    pub(super) fn eps(&self) -> f64 {
        self.eps
    }

    pub(super) fn step(&self) -> f64 {
        self.max_sym_disc_step
    }

    /// The core's parameters, with the part's near-symmetry `twins` (model-frame transforms).
    pub(super) fn to_core(
        &self,
        twins: Vec<crate::geom::transform::Pose>,
    ) -> PyResult<PipelineParams> {
        Ok(PipelineParams {
            assoc_radius: self.assoc_radius,
            views: self.view_mode()?,
            eps: self.eps,
            ransac: self.ransac(),
            icp: self.icp()?,
            cloud_keep_fraction: self.cloud_keep_fraction,
            cloud_max_uncertainty: self.cloud_max_uncertainty,
            icp_hypotheses: self.icp_hypotheses,
            icp_first_iterations: self.icp_first_iterations,
            icp_finalists: self.icp_finalists,
            max_uncertainty_views: self.max_uncertainty_views,
            weights: ScoreWeights {
                w_kp: self.w_kp,
                w_rmse: self.w_rmse,
                w_outlier: self.w_outlier,
            },
            twins,
        })
    }
}

impl Default for PyPoseParams {
    fn default() -> Self {
        PyPoseParams::from_core(&PipelineParams::default(), metrics::DEFAULT_SYM_DISC_STEP)
    }
}

#[pymethods]
impl PyPoseParams {
    /// The product's defaults; keyword arguments set fields by name (an unknown name is an error).
    #[new]
    #[pyo3(signature = (**kwargs))]
    fn py_new(kwargs: Option<&Bound<'_, PyDict>>) -> PyResult<Self> {
        let mut kw = Kw::new(kwargs);
        let b = PipelineParams::default();
        let step = kw.f64("max_sym_disc_step", metrics::DEFAULT_SYM_DISC_STEP)?;
        let p = PipelineParams {
            assoc_radius: kw.f64("assoc_radius", b.assoc_radius)?,
            views: view_mode(&mut kw, b.views)?,
            eps: kw.f64("eps", b.eps)?,
            ransac: ransac_params(&mut kw, b.ransac.clone())?,
            icp: super::icp::icp_params(&mut kw, b.icp.clone())?,
            cloud_keep_fraction: kw.f64("cloud_keep_fraction", b.cloud_keep_fraction)?,
            cloud_max_uncertainty: kw.f64("cloud_max_uncertainty", b.cloud_max_uncertainty)?,
            icp_hypotheses: kw.usize("icp_hypotheses", b.icp_hypotheses)?,
            icp_first_iterations: kw.usize("icp_first_iterations", b.icp_first_iterations)?,
            icp_finalists: kw.usize("icp_finalists", b.icp_finalists)?,
            max_uncertainty_views: kw.usize("max_uncertainty_views", b.max_uncertainty_views)?,
            weights: weights(&mut kw, b.weights)?,
            twins: Vec::new(),
        };
        kw.finish()?;
        Ok(PyPoseParams::from_core(&p, step))
    }

    fn __repr__(&self) -> String {
        format!("{self:?}")
    }
}
