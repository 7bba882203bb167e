//! Bindings of the evaluation: pose errors, matching and precision-recall.

use super::convert::{err, f64_array, finite, mat3, pose_of, pts, to_py, vec1};
use crate::error_matrix::{error_matrix as matrix, MatrixError};
use crate::geom::transform::{check_pose, Pose};
use crate::metrics::{self, ErrorType};
use nalgebra::{Matrix3, Vector3};
use numpy::{PyArray1, PyArrayMethods};
use pyo3::prelude::*;
use pyo3::types::PyDict;

/// Symmetry transforms (S, 4, 4) of a models_info entry, identity first (bop_toolkit's).
#[pyfunction]
#[pyo3(signature = (model_info, max_sym_disc_step=0.01))]
pub(super) fn symmetry_transforms<'py>(
    py: Python<'py>,
    model_info: &Bound<'py, PyAny>,
    max_sym_disc_step: f64,
) -> PyResult<Bound<'py, PyAny>> {
    super::guard::guarded("symmetry_transforms", || {
        if model_info.cast::<PyDict>().is_err() {
            return Err(err("model_info: expected a models_info entry (dict)"));
        }
        let mut s = super::convert::symmetries(Some(model_info), max_sym_disc_step)?;
        if s.is_empty() {
            s.push(Pose::identity());
        }
        let flat: Vec<f64> = s
            .iter()
            .flat_map(|p| {
                let m = p.to_matrix4();
                (0..16).map(move |i| m[(i / 4, i % 4)])
            })
            .collect();
        Ok(PyArray1::from_vec(py, flat)
            .reshape([s.len(), 4, 4])?
            .into_any())
    })
}

/// {"add", "adi", "add_sym", "mssd", "re", "te", "re_sym", "te_sym"} of an estimate against ground truth
/// (bop_toolkit definitions; re in degrees, distances in model units).
#[pyfunction]
#[pyo3(signature = (R_est, t_est, R_gt, t_gt, model_points, symmetries=None))]
#[allow(non_snake_case)]
pub(super) fn pose_errors<'py>(
    py: Python<'py>,
    R_est: &Bound<'py, PyAny>,
    t_est: &Bound<'py, PyAny>,
    R_gt: &Bound<'py, PyAny>,
    t_gt: &Bound<'py, PyAny>,
    model_points: &Bound<'py, PyAny>,
    symmetries: Option<&Bound<'py, PyAny>>,
) -> PyResult<Bound<'py, PyDict>> {
    super::guard::guarded("pose_errors", || {
        let e = pose_of(R_est, t_est, "est")?;
        let g = pose_of(R_gt, t_gt, "gt")?;
        let p = pts(model_points, "model_points")?;
        let syms = super::convert::symmetries(symmetries, metrics::DEFAULT_SYM_DISC_STEP)?;
        let (add, adi, add_sym, mssd) = py
            .detach(|| -> crate::error::Result<(f64, f64, f64, f64)> {
                Ok((
                    metrics::add(&e, &g, &p)?,
                    metrics::adi(&e, &g, &p)?,
                    metrics::add_sym(&e, &g, &p, &syms)?,
                    metrics::mssd(&e, &g, &p, &syms)?,
                ))
            })
            .map_err(to_py)?;
        let (re_s, te_s) = metrics::re_te_sym(&e, &g, &syms);
        let d = PyDict::new(py);
        d.set_item("add", add)?;
        d.set_item("adi", adi)?;
        d.set_item("add_sym", add_sym)?;
        d.set_item("mssd", mssd)?;
        d.set_item("re", metrics::re(&e, &g))?;
        d.set_item("te", metrics::te(&e, &g))?;
        d.set_item("re_sym", re_s)?;
        d.set_item("te_sym", te_s)?;
        Ok(d)
    })
}

/// bop_toolkit-style matching: (E,) int64 ground-truth index per estimate, −1 if unmatched.
/// `errors` is (E, G); `thresholds` a number or (G,).
#[pyfunction]
pub(super) fn match_poses<'py>(
    py: Python<'py>,
    scores: &Bound<'py, PyAny>,
    errors: &Bound<'py, PyAny>,
    thresholds: &Bound<'py, PyAny>,
) -> PyResult<Bound<'py, PyAny>> {
    super::guard::guarded("match_poses", || {
        let s = vec1(scores, "scores")?;
        let (e, es) = f64_array(errors, "errors")?;
        let (n_e, n_g) = match es.as_slice() {
            [a, b] => (*a, *b),
            [0] => (0, 0),
            _ => return Err(err(format!("errors: expected (E, G), got {es:?}"))),
        };
        let th = vec1(thresholds, "thresholds")?;
        let th = if th.len() == 1 && n_g != 1 {
            vec![th[0]; n_g]
        } else {
            th
        };
        if n_e != s.len() {
            return Err(err("errors: one row per score required"));
        }
        let rows: Vec<Vec<f64>> = (0..n_e)
            .map(|i| e[i * n_g..(i + 1) * n_g].to_vec())
            .collect();
        let m = metrics::match_poses(&s, &rows, &th).map_err(to_py)?;
        let out: Vec<i64> = m.iter().map(|g| g.map_or(-1, |g| g as i64)).collect();
        Ok(PyArray1::from_vec(py, out).into_any())
    })
}

/// Errors and matches of one object type in one scene. Returns {"errors": (E, G), "matches":
/// (E,) int64, "tp": (E,) bool, "n_gt", "n_correct", "correct_detection_rate"}; an estimate is
/// correct when matched with error < correct_fraction·diameter.
#[pyfunction]
#[pyo3(signature = (R_est, t_est, scores, R_gt, t_gt, model_points, diameter, symmetries=None, error_type="add", correct_fraction=0.1))]
#[allow(non_snake_case, clippy::too_many_arguments)]
pub(super) fn evaluate_scene<'py>(
    py: Python<'py>,
    R_est: &Bound<'py, PyAny>,
    t_est: &Bound<'py, PyAny>,
    scores: &Bound<'py, PyAny>,
    R_gt: &Bound<'py, PyAny>,
    t_gt: &Bound<'py, PyAny>,
    model_points: &Bound<'py, PyAny>,
    diameter: f64,
    symmetries: Option<&Bound<'py, PyAny>>,
    error_type: &str,
    correct_fraction: f64,
) -> PyResult<Bound<'py, PyDict>> {
    super::guard::guarded("evaluate_scene", || {
        let est = poses_of(R_est, t_est, "est")?;
        let gt = poses_of(R_gt, t_gt, "gt")?;
        let s = vec1(scores, "scores")?;
        if s.len() != est.len() {
            return Err(err("scores: one score per estimate required"));
        }
        if !(diameter.is_finite() && diameter > 0.0 && correct_fraction > 0.0) {
            return Err(err("diameter and correct_fraction must be > 0"));
        }
        let kind: ErrorType = error_type.parse().map_err(to_py)?;
        let p = pts(model_points, "model_points")?;
        let syms = super::convert::symmetries(symmetries, metrics::DEFAULT_SYM_DISC_STEP)?;
        let errors = py
            .detach(|| -> crate::error::Result<Vec<Vec<f64>>> {
                est.iter()
                    .map(|e| {
                        gt.iter()
                            .map(|g| metrics::pose_error(kind, e, g, &p, &syms))
                            .collect()
                    })
                    .collect()
            })
            .map_err(to_py)?;
        let th = vec![correct_fraction * diameter; gt.len()];
        let m = metrics::match_poses(&s, &errors, &th).map_err(to_py)?;
        scene_result(py, &errors, &m, gt.len())
    })
}

/// (E, G) errors of every estimate against every ground truth, ∞ where not below `cap`:
/// "mssd", "mspd" (pixels, needs `K`) or a table error ("add", "adi", "add_sym").
#[pyfunction]
#[pyo3(signature = (R_est, t_est, R_gt, t_gt, model_points, symmetries=None, error_type="mssd", cap=f64::INFINITY, K=None))]
#[allow(non_snake_case, clippy::too_many_arguments)]
pub(super) fn error_matrix<'py>(
    py: Python<'py>,
    R_est: &Bound<'py, PyAny>,
    t_est: &Bound<'py, PyAny>,
    R_gt: &Bound<'py, PyAny>,
    t_gt: &Bound<'py, PyAny>,
    model_points: &Bound<'py, PyAny>,
    symmetries: Option<&Bound<'py, PyAny>>,
    error_type: &str,
    cap: f64,
    K: Option<&Bound<'py, PyAny>>,
) -> PyResult<Bound<'py, PyAny>> {
    super::guard::guarded("error_matrix", || {
        let est = poses_of(R_est, t_est, "est")?;
        let gt = poses_of(R_gt, t_gt, "gt")?;
        let p = pts(model_points, "model_points")?;
        let syms = super::convert::symmetries(symmetries, metrics::DEFAULT_SYM_DISC_STEP)?;
        let kind = match (error_type, K) {
            ("mssd", _) => MatrixError::Mssd,
            ("mspd", Some(k)) => MatrixError::Mspd(mat3(k, "K")?),
            ("mspd", None) => return Err(err("K: mspd needs the camera intrinsics")),
            (t, _) => MatrixError::Table(t.parse().map_err(to_py)?),
        };
        let m = py
            .detach(|| matrix(kind, &est, &gt, &p, &syms, cap))
            .map_err(to_py)?;
        let flat: Vec<f64> = m.iter().flatten().copied().collect();
        Ok(PyArray1::from_vec(py, flat)
            .reshape([est.len(), gt.len()])?
            .into_any())
    })
}

/// `R_{name}` (N, 3, 3) and `t_{name}` (N, 3) as N checked poses.
fn poses_of(r: &Bound<'_, PyAny>, t: &Bound<'_, PyAny>, name: &str) -> PyResult<Vec<Pose>> {
    let (rd, rs) = f64_array(r, &format!("R_{name}"))?;
    let (td, ts) = f64_array(t, &format!("t_{name}"))?;
    let n = rd.len() / 9;
    if rd.len() % 9 != 0
        || td.len() != 3 * n
        || (rs.len() != 3 && n > 0)
        || (ts.len() != 2 && n > 0)
    {
        return Err(err(format!(
            "R_{name} (N, 3, 3) and t_{name} (N, 3) expected, got {rs:?} and {ts:?}"
        )));
    }
    finite(&rd, name)?;
    finite(&td, name)?;
    (0..n)
        .map(|i| {
            let p = Pose::new(
                Matrix3::from_row_slice(&rd[9 * i..9 * i + 9]),
                Vector3::from_row_slice(&td[3 * i..3 * i + 3]),
            );
            check_pose(&p, &format!("{name}[{i}]")).map_err(to_py)?;
            Ok(p)
        })
        .collect()
}

/// [`evaluate_scene`]'s dict from the (E, G) errors and each estimate's match among `n_gt`.
fn scene_result<'py>(
    py: Python<'py>,
    errors: &[Vec<f64>],
    m: &[Option<usize>],
    n_gt: usize,
) -> PyResult<Bound<'py, PyDict>> {
    let n_correct = m.iter().filter(|g| g.is_some()).count();
    let flat: Vec<f64> = errors.iter().flatten().copied().collect();
    let d = PyDict::new(py);
    d.set_item(
        "errors",
        PyArray1::from_vec(py, flat).reshape([errors.len(), n_gt])?,
    )?;
    let mi: Vec<i64> = m.iter().map(|g| g.map_or(-1, |g| g as i64)).collect();
    d.set_item("matches", PyArray1::from_vec(py, mi))?;
    let tp: Vec<bool> = m.iter().map(|g| g.is_some()).collect();
    d.set_item("tp", PyArray1::from_vec(py, tp))?;
    d.set_item("n_gt", n_gt)?;
    d.set_item("n_correct", n_correct)?;
    d.set_item(
        "correct_detection_rate",
        if n_gt == 0 {
            0.0
        } else {
            n_correct as f64 / n_gt as f64
        },
    )?;
    Ok(d)
}

/// Precision–recall over estimates pooled across scenes: {"thresholds", "precision", "recall",
/// "average_precision"}.
#[pyfunction]
pub(super) fn precision_recall<'py>(
    py: Python<'py>,
    scores: &Bound<'py, PyAny>,
    tp: &Bound<'py, PyAny>,
    n_gt: usize,
) -> PyResult<Bound<'py, PyDict>> {
    super::guard::guarded("precision_recall", || {
        let s = vec1(scores, "scores")?;
        let t: Vec<bool> = vec1(tp, "tp")?.into_iter().map(|v| v != 0.0).collect();
        let c = metrics::precision_recall(&s, &t, n_gt).map_err(to_py)?;
        let d = PyDict::new(py);
        d.set_item("thresholds", PyArray1::from_vec(py, c.thresholds))?;
        d.set_item("precision", PyArray1::from_vec(py, c.precision))?;
        d.set_item("recall", PyArray1::from_vec(py, c.recall))?;
        d.set_item("average_precision", c.average_precision)?;
        Ok(d)
    })
}
