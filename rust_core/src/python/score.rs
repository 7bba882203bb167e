//! Bindings of the confidence score and its fit.

use super::convert::{err, to_py, vec1};
use crate::pose::score::{self, Sample, ScoreWeights};
use numpy::PyArray1;
use pyo3::prelude::*;
use pyo3::types::PyDict;

/// exp(−(w_kp·U + w_rmse·rmse + w_outlier·(1 − inlier_fraction))), element-wise on 1-D arrays.
#[pyfunction]
#[pyo3(signature = (uncertainty, rmse, inlier_fraction, w_kp=1.0, w_rmse=1.0, w_outlier=2.0))]
pub(super) fn confidence<'py>(
    py: Python<'py>,
    uncertainty: &Bound<'py, PyAny>,
    rmse: &Bound<'py, PyAny>,
    inlier_fraction: &Bound<'py, PyAny>,
    w_kp: f64,
    w_rmse: f64,
    w_outlier: f64,
) -> PyResult<Bound<'py, PyAny>> {
    super::guard::guarded("confidence", || {
        let w = ScoreWeights {
            w_kp,
            w_rmse,
            w_outlier,
        };
        w.validate().map_err(to_py)?;
        let (u, r, f) = (
            vec1(uncertainty, "uncertainty")?,
            vec1(rmse, "rmse")?,
            vec1(inlier_fraction, "inlier_fraction")?,
        );
        if u.len() != r.len() || u.len() != f.len() {
            return Err(err(
                "uncertainty, rmse and inlier_fraction need the same length",
            ));
        }
        let c: Vec<f64> = (0..u.len())
            .map(|i| score::confidence(u[i], r[i], f[i], &w))
            .collect();
        Ok(PyArray1::from_vec(py, c).into_any())
    })
}

/// Grid-searches weights and a confidence threshold reaching `target_precision` on validation
/// results; returns {"w_kp", "w_rmse", "w_outlier", "threshold", "precision", "recall",
/// "average_precision", "achieved"}.
#[pyfunction]
#[pyo3(signature = (uncertainty, rmse, inlier_fraction, correct, target_precision=0.95))]
pub(super) fn fit_confidence<'py>(
    py: Python<'py>,
    uncertainty: &Bound<'py, PyAny>,
    rmse: &Bound<'py, PyAny>,
    inlier_fraction: &Bound<'py, PyAny>,
    correct: &Bound<'py, PyAny>,
    target_precision: f64,
) -> PyResult<Bound<'py, PyDict>> {
    super::guard::guarded("fit_confidence", || {
        let (u, r, f) = (
            vec1(uncertainty, "uncertainty")?,
            vec1(rmse, "rmse")?,
            vec1(inlier_fraction, "inlier_fraction")?,
        );
        let c = vec1(correct, "correct")?;
        if u.len() != r.len() || u.len() != f.len() || u.len() != c.len() {
            return Err(err(
                "uncertainty, rmse, inlier_fraction and correct need the same length",
            ));
        }
        let samples: Vec<Sample> = (0..u.len())
            .map(|i| Sample {
                u_kp: u[i],
                rmse: r[i],
                inlier_fraction: f[i],
                correct: c[i] != 0.0,
            })
            .collect();
        let fit = score::fit_weights(&samples, target_precision).map_err(to_py)?;
        let d = PyDict::new(py);
        d.set_item("w_kp", fit.weights.w_kp)?;
        d.set_item("w_rmse", fit.weights.w_rmse)?;
        d.set_item("w_outlier", fit.weights.w_outlier)?;
        d.set_item("threshold", fit.threshold)?;
        d.set_item("precision", fit.precision)?;
        d.set_item("recall", fit.recall)?;
        d.set_item("average_precision", fit.average_precision)?;
        d.set_item("achieved", fit.achieved)?;
        Ok(d)
    })
}
