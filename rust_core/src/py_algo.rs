//! Python bindings of the pose-estimation algorithms (fusion, RANSAC, ICP, scoring, metrics).

use pyo3::prelude::*;

pub(crate) fn register(_m: &Bound<'_, PyModule>) -> PyResult<()> {
    Ok(())
}
