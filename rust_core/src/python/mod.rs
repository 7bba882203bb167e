//! Python bindings: thin conversions between numpy/dicts and the core's types, no algorithm.
//! This module only registers them; the submodules share helpers through `convert`.

mod convert;
mod detections;
mod geom;
mod guard;
mod icp;
mod kwargs;
mod metrics;
mod params;
mod pose;
mod refine;
mod score;

use pyo3::prelude::*;

#[pymodule]
fn rust_core(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(geom::rasterize, m)?)?;
    m.add_class::<icp::PyModelIndex>()?;
    m.add_function(wrap_pyfunction!(geom::project_points, m)?)?;
    m.add_function(wrap_pyfunction!(geom::depth_to_cloud, m)?)?;
    m.add_function(wrap_pyfunction!(geom::kabsch, m)?)?;
    m.add_function(wrap_pyfunction!(icp::icp_py, m)?)?;
    m.add_function(wrap_pyfunction!(pose::associate_detections, m)?)?;
    m.add_function(wrap_pyfunction!(pose::keypoint_uncertainty, m)?)?;
    m.add_class::<params::PyPoseParams>()?;
    m.add_function(wrap_pyfunction!(pose::ransac_pose, m)?)?;
    m.add_function(wrap_pyfunction!(pose::estimate_poses, m)?)?;
    m.add_class::<crate::refine::DepthRefineParams>()?;
    m.add_function(wrap_pyfunction!(refine::refine_depth, m)?)?;
    m.add_function(wrap_pyfunction!(score::confidence, m)?)?;
    m.add_function(wrap_pyfunction!(score::fit_confidence, m)?)?;
    m.add_function(wrap_pyfunction!(metrics::symmetry_transforms, m)?)?;
    m.add_function(wrap_pyfunction!(metrics::pose_errors, m)?)?;
    m.add_function(wrap_pyfunction!(metrics::match_poses, m)?)?;
    m.add_function(wrap_pyfunction!(metrics::evaluate_scene, m)?)?;
    m.add_function(wrap_pyfunction!(metrics::error_matrix, m)?)?;
    m.add_function(wrap_pyfunction!(metrics::precision_recall, m)?)?;
    Ok(())
}
