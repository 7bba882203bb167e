//! Bindings of ICP: the model index (a Python class) and its parameters.

use super::convert::{pose_of, pts, put_pose, to_py};
use super::kwargs::Kw;
use crate::pose::icp::{self, IcpParams, IcpResult};
use pyo3::prelude::*;
use pyo3::types::PyDict;

pub(super) fn icp_params(kw: &mut Kw<'_, '_>, base: IcpParams) -> PyResult<IcpParams> {
    let kernel = match kw.string("kernel")? {
        Some(s) => s.parse().map_err(to_py)?,
        None => base.kernel,
    };
    Ok(IcpParams {
        max_iterations: kw.usize("max_iterations", base.max_iterations)?,
        max_corr_dist: kw.f64("max_corr_dist", base.max_corr_dist)?,
        min_corr_dist: kw.f64("min_corr_dist", base.min_corr_dist)?,
        shrink: kw.f64("shrink", base.shrink)?,
        kernel,
        kernel_scale: kw.f64("kernel_scale", base.kernel_scale)?,
        eps_rotation: kw.f64("eps_rotation", base.eps_rotation)?,
        eps_translation: kw.f64("eps_translation", base.eps_translation)?,
        inlier_dist: kw.f64("inlier_dist", base.inlier_dist)?,
        min_inlier_fraction: kw.f64("min_inlier_fraction", base.min_inlier_fraction)?,
        max_points: kw.usize("max_points", base.max_points)?,
        coarse_points: kw.usize("coarse_points", base.coarse_points)?,
    })
}

/// Dense model samples with normals and their kd-tree, built once.
#[pyclass(name = "ModelIndex", module = "rust_core", frozen)]
pub(super) struct PyModelIndex {
    pub(super) inner: icp::ModelIndex,
}

pub(super) fn icp_dict<'py>(py: Python<'py>, r: &IcpResult) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    put_pose(&d, &r.pose)?;
    d.set_item("rmse", r.rmse)?;
    d.set_item("inlier_fraction", r.inlier_fraction)?;
    d.set_item("iterations", r.iterations)?;
    d.set_item("converged", r.converged)?;
    d.set_item("success", r.success)?;
    Ok(d)
}

pub(super) fn run_icp<'py>(
    py: Python<'py>,
    model: &icp::ModelIndex,
    scene: &Bound<'py, PyAny>,
    r: &Bound<'py, PyAny>,
    t: &Bound<'py, PyAny>,
    kwargs: Option<&Bound<'py, PyDict>>,
) -> PyResult<Bound<'py, PyDict>> {
    let s = pts(scene, "scene")?;
    let init = pose_of(r, t, "init")?;
    let mut kw = Kw::new(kwargs);
    let p = icp_params(&mut kw, IcpParams::default())?;
    kw.finish()?;
    let res = py
        .detach(|| icp::icp(model, &s, &init, &p))
        .map_err(to_py)?;
    icp_dict(py, &res)
}

#[pymethods]
impl PyModelIndex {
    #[new]
    fn new(points: &Bound<'_, PyAny>, normals: &Bound<'_, PyAny>) -> PyResult<Self> {
        let p = pts(points, "points")?;
        let n = pts(normals, "normals")?;
        let inner = points
            .py()
            .detach(|| icp::ModelIndex::new(p, n))
            .map_err(to_py)?;
        Ok(PyModelIndex { inner })
    }
    #[getter]
    fn num_points(&self) -> usize {
        self.inner.len()
    }
    #[getter]
    fn bbox_diagonal(&self) -> f64 {
        self.inner.bbox_diagonal()
    }
    /// Point-to-plane ICP of the world-frame scene against this model from (R, t) model→world.
    #[pyo3(signature = (scene, R, t, **kwargs))]
    #[allow(non_snake_case)]
    fn icp<'py>(
        &self,
        py: Python<'py>,
        scene: &Bound<'py, PyAny>,
        R: &Bound<'py, PyAny>,
        t: &Bound<'py, PyAny>,
        kwargs: Option<&Bound<'py, PyDict>>,
    ) -> PyResult<Bound<'py, PyDict>> {
        run_icp(py, &self.inner, scene, R, t, kwargs)
    }
    fn __repr__(&self) -> String {
        format!(
            "ModelIndex(num_points={}, bbox_diagonal={:.3})",
            self.inner.len(),
            self.inner.bbox_diagonal()
        )
    }
}

/// Same as `model.icp(scene, R, t, **kwargs)`.
#[pyfunction]
#[pyo3(name = "icp", signature = (model, scene, R, t, **kwargs))]
#[allow(non_snake_case)]
pub(super) fn icp_py<'py>(
    py: Python<'py>,
    model: &Bound<'py, PyModelIndex>,
    scene: &Bound<'py, PyAny>,
    R: &Bound<'py, PyAny>,
    t: &Bound<'py, PyAny>,
    kwargs: Option<&Bound<'py, PyDict>>,
) -> PyResult<Bound<'py, PyDict>> {
    super::guard::guarded("icp", || {
        run_icp(py, &model.get().inner, scene, R, t, kwargs)
    })
}
