//! Bindings of the depth refinement.

use super::convert::{camera, err, f32_view, mesh_arrays, pose_of, put_pose, to_py, vec1};
use super::kwargs::Kw;
use crate::geom::camera::Camera;
use crate::geom::transform::Pose;
use crate::refine;
use numpy::PyUntypedArrayMethods;
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList};

/// One view's depth, width, height and optional grey image, as copied from Python.
type ViewImages = (Vec<f32>, usize, usize, Option<Vec<f32>>);

#[pymethods]
impl refine::DepthRefineParams {
    /// The product's defaults; keyword arguments set fields by name (an unknown name is an error).
    #[new]
    #[pyo3(signature = (**kwargs))]
    fn py_new(kwargs: Option<&Bound<'_, PyDict>>) -> PyResult<Self> {
        with_kwargs(refine::DepthRefineParams::default(), kwargs)
    }

    /// Depth alone over 4 iterations (no outline, creases or search), then the keyword arguments.
    #[staticmethod]
    #[pyo3(name = "depth_only", signature = (**kwargs))]
    fn py_depth_only(kwargs: Option<&Bound<'_, PyDict>>) -> PyResult<Self> {
        with_kwargs(refine::DepthRefineParams::depth_only(), kwargs)
    }

    fn __repr__(&self) -> String {
        format!("{self:?}")
    }
}

fn with_kwargs(
    base: refine::DepthRefineParams,
    kwargs: Option<&Bound<'_, PyDict>>,
) -> PyResult<refine::DepthRefineParams> {
    let mut kw = Kw::new(kwargs);
    let p = refine_params(&mut kw, base)?;
    kw.finish()?;
    Ok(p)
}

/// Polishes every pose of one scene's estimates against the views' sensor depth along the rays
/// (rust_core::refine) and, with edge_weight > 0, the edges of their grey images. `views`:
/// dicts with cam_K, cam_R_w2c, cam_t_w2c, "depth" (H, W) in mm (0 = none) and optional "gray"
/// (H, W); `vertices` (N, 3) / `faces` (M, 3): the model mesh; `poses`: (R, t) model-to-world
/// pairs; `params`: DepthRefineParams (None = its defaults). One dict per pose: R, t, success,
/// pixels, rmse, edges, iterations and support (the turn search's score of the kept pose within
/// tau_end; None where no search ran). `turns`: (S, 4, 4) model-frame transforms each pose is
/// also refined from (a near-revolution part's turns about its axis), the best supported kept.
#[pyfunction]
#[pyo3(signature = (views, vertices, faces, poses, params=None, turns=None))]
pub(super) fn refine_depth<'py>(
    py: Python<'py>,
    views: &Bound<'py, PyAny>,
    vertices: &Bound<'py, PyAny>,
    faces: &Bound<'py, PyAny>,
    poses: &Bound<'py, PyAny>,
    params: Option<PyRef<'py, refine::DepthRefineParams>>,
    turns: Option<&Bound<'py, PyAny>>,
) -> PyResult<Bound<'py, PyList>> {
    super::guard::guarded("refine_depth", || {
        let (vv, ff) = mesh_arrays(vertices, faces, "mesh")?;
        let mesh = refine::Mesh::new(vv, ff).map_err(to_py)?;
        let mut cams = Vec::new();
        let mut depths: Vec<ViewImages> = Vec::new();
        for (i, v) in views.try_iter()?.enumerate() {
            let (cam, images) = view_input(&v?, &format!("views[{i}]"))?;
            cams.push(cam);
            depths.push(images);
        }
        let ps = pose_pairs(poses)?;
        let tw = super::convert::transforms(turns, "turns")?;
        let p = params.map_or_else(refine::DepthRefineParams::default, |p| p.clone());
        let dv: Vec<refine::DepthView> = cams
            .iter()
            .zip(&depths)
            .map(|(cam, (d, w, h, g))| refine::DepthView {
                cam,
                width: *w,
                height: *h,
                depth: d,
                gray: g.as_deref(),
            })
            .collect();
        let out = py
            .detach(|| refine::refine_depth_turned(&mesh, &dv, &ps, &p, &tw))
            .map_err(to_py)?;
        refined_list(py, &out)
    })
}

/// One view's camera and images; `ctx` names it in errors.
fn view_input(v: &Bound<'_, PyAny>, ctx: &str) -> PyResult<(Camera, ViewImages)> {
    let cam = camera(v, ctx)?;
    let d = v
        .get_item("depth")
        .map_err(|_| err(format!("{ctx}: missing key 'depth'")))?;
    let arr = f32_view(&d, &format!("{ctx}.depth"))?;
    let shape = arr.shape().to_vec();
    if shape.len() != 2 {
        return Err(err(format!("{ctx}.depth: expected (H, W), got {shape:?}")));
    }
    let data = arr
        .as_slice()
        .map_err(|e| err(format!("{ctx}.depth: {e}")))?;
    if data.iter().any(|x| !x.is_finite()) {
        return Err(err(format!("{ctx}.depth: non-finite value")));
    }
    let gray = match v.get_item("gray") {
        Ok(g) if !g.is_none() => {
            let ga = f32_view(&g, &format!("{ctx}.gray"))?;
            if ga.shape() != shape.as_slice() {
                return Err(err(format!(
                    "{ctx}.gray: shape {:?} differs from depth's {shape:?}",
                    ga.shape()
                )));
            }
            let gd = ga.as_slice().map_err(|e| err(format!("{ctx}.gray: {e}")))?;
            if gd.iter().any(|x| !x.is_finite()) {
                return Err(err(format!("{ctx}.gray: non-finite value")));
            }
            Some(gd.to_vec())
        }
        _ => None,
    };
    Ok((cam, (data.to_vec(), shape[1], shape[0], gray)))
}

/// (R, t) model-to-world pairs.
fn pose_pairs(poses: &Bound<'_, PyAny>) -> PyResult<Vec<Pose>> {
    let mut ps = Vec::new();
    for (i, q) in poses.try_iter()?.enumerate() {
        let name = format!("poses[{i}]");
        let (r, t) = super::convert::pair(&q?, &name)?;
        ps.push(pose_of(&r, &t, &name)?);
    }
    Ok(ps)
}

/// The refinement's parameters from keyword arguments, each defaulting to `b`'s.
fn refine_params(
    kw: &mut Kw<'_, '_>,
    b: refine::DepthRefineParams,
) -> PyResult<refine::DepthRefineParams> {
    Ok(refine::DepthRefineParams {
        iterations: kw.usize("iterations", b.iterations)?,
        tau_start: kw.f64("tau_start", b.tau_start)?,
        tau_end: kw.f64("tau_end", b.tau_end)?,
        shrink: kw.f64("shrink", b.shrink)?,
        kernel_scale: kw.f64("kernel_scale", b.kernel_scale)?,
        min_pixels: kw.usize("min_pixels", b.min_pixels)?,
        eps_rotation: kw.f64("eps_rotation", b.eps_rotation)?,
        eps_translation: kw.f64("eps_translation", b.eps_translation)?,
        edge_weight: kw.f64("edge_weight", b.edge_weight)?,
        edge_reach_px: kw.f64("edge_reach_px", b.edge_reach_px)?,
        edge_kernel_px: kw.f64("edge_kernel_px", b.edge_kernel_px)?,
        edge_min_gradient: kw.f64("edge_min_gradient", b.edge_min_gradient)?,
        edge_occlusion_mm: kw.f64("edge_occlusion_mm", b.edge_occlusion_mm)?,
        edge_sigma_px: kw.f64("edge_sigma_px", b.edge_sigma_px)?,
        keep_last_supported: kw.bool("keep_last_supported", b.keep_last_supported)?,
        search_steps: kw.usize("search_steps", b.search_steps)?,
        search_step_deg: kw.f64("search_step_deg", b.search_step_deg)?,
        search_shift_mm: match kw.get("search_shift_mm")? {
            Some(v) => vec1(&v, "search_shift_mm")?,
            None => b.search_shift_mm.clone(),
        },
        search_refine_each: kw.bool("search_refine_each", b.search_refine_each)?,
        search_below_pixels: kw.usize("search_below_pixels", b.search_below_pixels)?,
        search_rounds: kw.usize("search_rounds", b.search_rounds)?,
        search_margin: kw.f64("search_margin", b.search_margin)?,
        search_margin_fraction: kw.f64("search_margin_fraction", b.search_margin_fraction)?,
        search_iterations: kw.usize("search_iterations", b.search_iterations)?,
        search_outline_weight: kw.optional_f64("search_outline_weight", b.search_outline_weight)?,
        search_outline_focal_px: kw
            .optional_f64("search_outline_focal_px", b.search_outline_focal_px)?,
        search_finalists: kw.usize("search_finalists", b.search_finalists)?,
        search_crease_weight: kw.f64("search_crease_weight", b.search_crease_weight)?,
        search_crease_deg: kw.f64("search_crease_deg", b.search_crease_deg)?,
        crease_weight: kw.f64("crease_weight", b.crease_weight)?,
        crease_focal_px: kw.optional_f64("crease_focal_px", b.crease_focal_px)?,
        crease_clear_px: kw.f64("crease_clear_px", b.crease_clear_px)?,
    })
}

/// One dict per refined pose: R, t, success, pixels, rmse, edges, iterations, support.
fn refined_list<'py>(py: Python<'py>, out: &[refine::Refined]) -> PyResult<Bound<'py, PyList>> {
    let list = PyList::empty(py);
    for r in out {
        let d = PyDict::new(py);
        put_pose(&d, &r.pose)?;
        d.set_item("success", r.success)?;
        d.set_item("pixels", r.pixels)?;
        d.set_item("rmse", r.rmse)?;
        d.set_item("edges", r.edges)?;
        d.set_item("iterations", r.iterations)?;
        d.set_item("support", r.support)?;
        list.append(d)?;
    }
    Ok(list)
}
