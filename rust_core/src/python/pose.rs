//! Bindings of the pose estimation: association, keypoint uncertainty, RANSAC and the whole
//! per-scene method.

use super::convert::{err, ints, np_vec3, pose_of, pts, put_pose, to_py};
use super::detections::{as_detections, group_of};
use super::icp::{icp_dict, PyModelIndex};
use super::kwargs::Kw;
use super::params::PyPoseParams;
use crate::pose::associate;
use crate::pose::fusion::{self, Field, ViewMode};
use crate::pose::pipeline;
use crate::pose::ransac::{self, Hypothesis, RansacParams};
use crate::pose::score::ScoreWeights;
use numpy::PyArray1;
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList};

pub(super) fn ransac_params(kw: &mut Kw<'_, '_>, b: RansacParams) -> PyResult<RansacParams> {
    Ok(RansacParams {
        iterations: kw.usize("iterations", b.iterations)?,
        seed: kw.u64("seed", b.seed)?,
        top_k: kw.usize("top_k", b.top_k)?,
        temperature: kw.f64("temperature", b.temperature)?,
        rigidity_tol: kw.f64("rigidity_tol", b.rigidity_tol)?,
        inlier_radius: kw.f64("inlier_radius", b.inlier_radius)?,
        lo_iterations: kw.usize("lo_iterations", b.lo_iterations)?,
        nms_rotation_deg: kw.f64("nms_rotation_deg", b.nms_rotation_deg)?,
        nms_translation: kw.f64("nms_translation", b.nms_translation)?,
        max_candidates: kw.usize("max_candidates", b.max_candidates)?,
        lo_max_candidates: kw.usize("lo_max_candidates", b.lo_max_candidates)?,
    })
}

pub(super) fn view_mode(kw: &mut Kw<'_, '_>, default: ViewMode) -> PyResult<ViewMode> {
    match kw.string("views")? {
        Some(s) => s.parse().map_err(to_py),
        None => Ok(default),
    }
}

pub(super) fn weights(kw: &mut Kw<'_, '_>, b: ScoreWeights) -> PyResult<ScoreWeights> {
    Ok(ScoreWeights {
        w_kp: kw.f64("w_kp", b.w_kp)?,
        w_rmse: kw.f64("w_rmse", b.w_rmse)?,
        w_outlier: kw.f64("w_outlier", b.w_outlier)?,
    })
}

/// Groups detections across views: [{"detections": [int], "centre": (3,) or None}].
#[pyfunction]
#[pyo3(signature = (cameras, detections, assoc_radius=10.0))]
pub(super) fn associate_detections<'py>(
    py: Python<'py>,
    cameras: &Bound<'py, PyAny>,
    detections: &Bound<'py, PyAny>,
    assoc_radius: f64,
) -> PyResult<Bound<'py, PyList>> {
    super::guard::guarded("associate_detections", || {
        let cams = super::convert::cameras(cameras)?;
        let mut inputs = super::detections::detections(detections)?;
        let dets = as_detections(&mut inputs)?;
        let world = fusion::to_world(&cams, &dets).map_err(to_py)?;
        let groups = associate::associate(&dets, &world, assoc_radius).map_err(to_py)?;
        let out = PyList::empty(py);
        for g in groups {
            let d = PyDict::new(py);
            d.set_item("detections", g.detections)?;
            match g.centre {
                Some(c) => d.set_item("centre", np_vec3(py, &c))?,
                None => d.set_item("centre", py.None())?,
            }
            out.append(d)?;
        }
        Ok(out)
    })
}

/// U_k(p) of world points p with keypoint indices k over the views of `group`.
/// Returns {"u": (N,), "n_views": (N,) int64}.
#[pyfunction]
#[pyo3(signature = (cameras, detections, group, points, kp_index, eps=1e-4, views="detected"))]
#[allow(clippy::too_many_arguments)]
pub(super) fn keypoint_uncertainty<'py>(
    py: Python<'py>,
    cameras: &Bound<'py, PyAny>,
    detections: &Bound<'py, PyAny>,
    group: &Bound<'py, PyAny>,
    points: &Bound<'py, PyAny>,
    kp_index: &Bound<'py, PyAny>,
    eps: f64,
    views: &str,
) -> PyResult<Bound<'py, PyDict>> {
    super::guard::guarded("keypoint_uncertainty", || {
        let cams = super::convert::cameras(cameras)?;
        let mut inputs = super::detections::detections(detections)?;
        let dets = as_detections(&mut inputs)?;
        let g = group_of(group, dets.len())?;
        let p = pts(points, "points")?;
        let k_max = dets.first().map_or(0, |d| d.heatmaps.k);
        let ks = ints(kp_index, "kp_index", k_max as f64)?;
        if ks.len() != p.len() {
            return Err(err("kp_index: one keypoint index per point required"));
        }
        let mode: ViewMode = views.parse().map_err(to_py)?;
        let field = Field::new(&cams, &dets, &g, mode, eps).map_err(to_py)?;
        let (u, n): (Vec<f64>, Vec<i64>) = p
            .iter()
            .zip(&ks)
            .map(|(q, &k)| {
                let (u, n) = field.eval(k, q);
                (u, n as i64)
            })
            .unzip();
        let d = PyDict::new(py);
        d.set_item("u", PyArray1::from_vec(py, u))?;
        d.set_item("n_views", PyArray1::from_vec(py, n))?;
        Ok(d)
    })
}

pub(super) fn hyp_dict<'py>(py: Python<'py>, h: &Hypothesis) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    put_pose(&d, &h.pose)?;
    d.set_item("score", h.score)?;
    d.set_item("uncertainty", h.uncertainty)?;
    d.set_item("inliers", h.inliers)?;
    Ok(d)
}

/// RANSAC on the candidates of the detections in `group`: up to top_k distinct hypotheses,
/// best (lowest Σ U) first; [] when there is no pose. `params`: PoseParams (its RANSAC, views,
/// eps and symmetry step; None = its defaults).
#[pyfunction]
#[pyo3(signature = (cameras, detections, group, model_keypoints, symmetries=None, params=None))]
pub(super) fn ransac_pose<'py>(
    py: Python<'py>,
    cameras: &Bound<'py, PyAny>,
    detections: &Bound<'py, PyAny>,
    group: &Bound<'py, PyAny>,
    model_keypoints: &Bound<'py, PyAny>,
    symmetries: Option<&Bound<'py, PyAny>>,
    params: Option<PyRef<'py, PyPoseParams>>,
) -> PyResult<Bound<'py, PyList>> {
    super::guard::guarded("ransac_pose", || {
        let cams = super::convert::cameras(cameras)?;
        let mut inputs = super::detections::detections(detections)?;
        let dets = as_detections(&mut inputs)?;
        let g = group_of(group, dets.len())?;
        let kps = pts(model_keypoints, "model_keypoints")?;
        let pp = params.map_or_else(PyPoseParams::default, |p| p.clone());
        let (p, eps, mode) = (pp.ransac(), pp.eps(), pp.view_mode()?);
        let syms = super::convert::symmetries(symmetries, pp.step())?;
        let hyps = py
            .detach(|| -> crate::error::Result<Vec<Hypothesis>> {
                let world = fusion::to_world(&cams, &dets)?;
                let field = Field::new(&cams, &dets, &g, mode, eps)?;
                let cands: Vec<_> = g.iter().flat_map(|&d| world[d].iter().copied()).collect();
                let (u, _) = pipeline::candidate_uncertainty(&field, &dets, &g, &cands, 0);
                ransac::ransac(&field, &cands, &u, &kps, &syms, &p)
            })
            .map_err(to_py)?;
        let out = PyList::empty(py);
        for h in &hyps {
            out.append(hyp_dict(py, h)?)?;
        }
        Ok(out)
    })
}

/// `groups`: a list of dicts {"detections": [indices], "R": (3, 3) | None, "t": (3,) | None}.
pub(super) fn given_groups(g: &Bound<'_, PyAny>) -> PyResult<Vec<pipeline::GivenGroup>> {
    let list = g
        .cast::<PyList>()
        .map_err(|_| err("groups: expected a list of dicts"))?;
    list.iter()
        .enumerate()
        .map(|(i, item)| {
            let name = format!("groups[{i}]");
            let d = item
                .cast::<PyDict>()
                .map_err(|_| err(format!("{name}: expected a dict")))?;
            let detections: Vec<usize> = d
                .get_item("detections")?
                .ok_or_else(|| err(format!("{name}: missing 'detections'")))?
                .extract()
                .map_err(|_| {
                    err(format!(
                        "{name}.detections: expected a list of integers >= 0"
                    ))
                })?;
            let r = d.get_item("R")?.filter(|v| !v.is_none());
            let t = d.get_item("t")?.filter(|v| !v.is_none());
            let start = match (r, t) {
                (Some(r), Some(t)) => Some(pose_of(&r, &t, &name)?),
                (None, None) => None,
                _ => return Err(err(format!("{name}: give both 'R' and 't' or neither"))),
            };
            Ok(pipeline::GivenGroup { detections, start })
        })
        .collect()
}

/// The whole method for one object type in one scene; one dict per object with a pose.
/// `params`: PoseParams (None = its defaults); `twins`: the part's near-symmetries, (S, 4, 4)
/// model-frame transforms that ICP also starts from; `groups`: given associations (a list of
/// {"detections": [int], "R", "t"}), fused without associating.
#[pyfunction]
#[pyo3(signature = (cameras, detections, model_keypoints, model, symmetries=None, params=None, twins=None, groups=None))]
#[allow(clippy::too_many_arguments)]
pub(super) fn estimate_poses<'py>(
    py: Python<'py>,
    cameras: &Bound<'py, PyAny>,
    detections: &Bound<'py, PyAny>,
    model_keypoints: &Bound<'py, PyAny>,
    model: &Bound<'py, PyModelIndex>,
    symmetries: Option<&Bound<'py, PyAny>>,
    params: Option<PyRef<'py, PyPoseParams>>,
    twins: Option<&Bound<'py, PyAny>>,
    groups: Option<&Bound<'py, PyAny>>,
) -> PyResult<Bound<'py, PyList>> {
    super::guard::guarded("estimate_poses", || {
        let cams = super::convert::cameras(cameras)?;
        let mut inputs = super::detections::detections(detections)?;
        let dets = as_detections(&mut inputs)?;
        let kps = pts(model_keypoints, "model_keypoints")?;
        let pp = params.map_or_else(PyPoseParams::default, |p| p.clone());
        let p = pp.to_core(super::convert::symmetries(twins, pp.step())?)?;
        let groups = groups.map(given_groups).transpose()?;
        let syms = super::convert::symmetries(symmetries, pp.step())?;
        let m = &model.get().inner;
        let est = py
            .detach(|| {
                pipeline::estimate_poses_grouped(
                    &cams,
                    &dets,
                    groups.as_deref(),
                    &kps,
                    m,
                    &syms,
                    &p,
                )
            })
            .map_err(to_py)?;
        estimates_list(py, &est)
    })
}

/// One dict per estimated object: the pose, its scores, the ICP result and the hypotheses.
fn estimates_list<'py>(
    py: Python<'py>,
    est: &[pipeline::ObjectEstimate],
) -> PyResult<Bound<'py, PyList>> {
    let out = PyList::empty(py);
    for o in est {
        let d = PyDict::new(py);
        put_pose(&d, &o.pose)?;
        d.set_item("confidence", o.confidence)?;
        d.set_item("uncertainty", o.uncertainty)?;
        d.set_item("rmse", o.rmse)?;
        d.set_item("inlier_fraction", o.inlier_fraction)?;
        d.set_item("detections", o.detections.clone())?;
        match o.centre {
            Some(c) => d.set_item("centre", np_vec3(py, &c))?,
            None => d.set_item("centre", py.None())?,
        }
        match &o.icp {
            Some(r) => d.set_item("icp", icp_dict(py, r)?)?,
            None => d.set_item("icp", py.None())?,
        }
        d.set_item("chosen", o.chosen)?;
        let hl = PyList::empty(py);
        for h in &o.hypotheses {
            hl.append(hyp_dict(py, h)?)?;
        }
        d.set_item("hypotheses", hl)?;
        d.set_item("cloud_points", o.cloud_points)?;
        d.set_item("cloud_filtered", o.cloud_filtered)?;
        out.append(d)?;
    }
    Ok(out)
}
