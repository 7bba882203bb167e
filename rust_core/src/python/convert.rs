//! Conversions shared by the bindings: numpy arrays and dicts to the core's types and back, and
//! core errors to Python exceptions. Every array goes through `f64_array` (float32, float64, ints,
//! lists) or a checked view; nothing here can panic on user data.

use crate::error::CoreError;
use crate::geom::camera::Camera;
use crate::geom::transform::{check_pose, points3, Pose};
use crate::metrics::{self, ContinuousSymmetry};
use nalgebra::{Matrix3, Matrix4, Vector3};
use numpy::{PyArray1, PyArrayMethods, PyReadonlyArrayDyn, PyUntypedArrayMethods};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyString};

/// Every core error is a bad argument: a ValueError naming it.
pub(super) fn to_py(e: CoreError) -> PyErr {
    PyValueError::new_err(e.to_string())
}

pub(super) fn err(msg: impl Into<String>) -> PyErr {
    PyValueError::new_err(msg.into())
}

/// The two items of a pair such as (vertices, faces) or (R, t); anything else (a string, a dict,
/// three items) is a ValueError naming it rather than the IndexError or KeyError of indexing it.
pub(super) fn pair<'py>(
    item: &Bound<'py, PyAny>,
    name: &str,
) -> PyResult<(Bound<'py, PyAny>, Bound<'py, PyAny>)> {
    let bad = || err(format!("{name}: expected a pair of two items"));
    if item.is_instance_of::<PyString>()
        || item.is_instance_of::<PyDict>()
        || item.len().ok() != Some(2)
    {
        return Err(bad());
    }
    Ok((
        item.get_item(0).map_err(|_| bad())?,
        item.get_item(1).map_err(|_| bad())?,
    ))
}

/// Any array-like of numbers (float32, float64, ints, nested lists) as float64, with its shape.
pub(super) fn f64_array(obj: &Bound<'_, PyAny>, name: &str) -> PyResult<(Vec<f64>, Vec<usize>)> {
    let np = PyModule::import(obj.py(), "numpy")?;
    let arr = np
        .call_method1("ascontiguousarray", (obj, "float64"))
        .map_err(|e| PyValueError::new_err(format!("{name}: not an array of numbers ({e})")))?;
    let ro: PyReadonlyArrayDyn<'_, f64> = arr.extract()?;
    let shape = ro.shape().to_vec();
    let data = ro.as_slice()?.to_vec();
    Ok((data, shape))
}

pub(super) fn fixed<const N: usize>(obj: &Bound<'_, PyAny>, name: &str) -> PyResult<[f64; N]> {
    let (v, shape) = f64_array(obj, name)?;
    if v.len() != N {
        return Err(PyValueError::new_err(format!(
            "{name}: expected {N} numbers, got shape {shape:?}"
        )));
    }
    if !v.iter().all(|x| x.is_finite()) {
        return Err(PyValueError::new_err(format!("{name}: non-finite value")));
    }
    let mut out = [0.0; N];
    out.copy_from_slice(&v);
    Ok(out)
}

pub(super) fn mat3(obj: &Bound<'_, PyAny>, name: &str) -> PyResult<Matrix3<f64>> {
    Ok(Matrix3::from_row_slice(&fixed::<9>(obj, name)?))
}

pub(super) fn vec3(obj: &Bound<'_, PyAny>, name: &str) -> PyResult<Vector3<f64>> {
    Ok(Vector3::from_row_slice(&fixed::<3>(obj, name)?))
}

pub(super) fn np_mat3<'py>(py: Python<'py>, m: &Matrix3<f64>) -> PyResult<Bound<'py, PyAny>> {
    let rows: Vec<f64> = (0..3)
        .flat_map(|r| (0..3).map(move |c| m[(r, c)]))
        .collect();
    Ok(PyArray1::from_vec(py, rows).reshape([3, 3])?.into_any())
}

pub(super) fn np_vec3<'py>(py: Python<'py>, v: &Vector3<f64>) -> Bound<'py, PyAny> {
    PyArray1::from_vec(py, vec![v.x, v.y, v.z]).into_any()
}

/// A triangle mesh from (N, 3) vertices and (M, 3) non-negative integer face indices (any numeric
/// dtype); `ctx` names it in errors. Index range is checked by the consumer.
pub(super) type MeshArrays = (Vec<[f64; 3]>, Vec<[usize; 3]>);

pub(super) fn mesh_arrays(
    v: &Bound<'_, PyAny>,
    f: &Bound<'_, PyAny>,
    ctx: &str,
) -> PyResult<MeshArrays> {
    let (vd, vs) = f64_array(v, &format!("{ctx}.vertices"))?;
    let (fd, fs) = f64_array(f, &format!("{ctx}.faces"))?;
    if vs.len() != 2 || vs[1] != 3 || fs.len() != 2 || fs[1] != 3 {
        return Err(PyValueError::new_err(format!(
            "{ctx}: expected vertices (N, 3) and faces (M, 3), got {vs:?} and {fs:?}"
        )));
    }
    if !vd.iter().all(|x| x.is_finite()) {
        return Err(PyValueError::new_err(format!(
            "{ctx}.vertices: non-finite value"
        )));
    }
    if fd.iter().any(|x| *x < 0.0 || x.fract() != 0.0) {
        return Err(PyValueError::new_err(format!(
            "{ctx}.faces: indices must be non-negative integers"
        )));
    }
    Ok((
        vd.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect(),
        fd.chunks_exact(3)
            .map(|c| [c[0] as usize, c[1] as usize, c[2] as usize])
            .collect(),
    ))
}
pub(super) fn shaped(
    obj: &Bound<'_, PyAny>,
    name: &str,
    want: &[Option<usize>],
) -> PyResult<(Vec<f64>, Vec<usize>)> {
    let (d, s) = f64_array(obj, name)?;
    let ok = s.len() == want.len() && s.iter().zip(want).all(|(a, b)| b.is_none_or(|b| *a == b));
    if !ok {
        let w: Vec<String> = want
            .iter()
            .map(|v| v.map_or("N".into(), |n| n.to_string()))
            .collect();
        return Err(err(format!(
            "{name}: expected shape ({}), got {s:?}",
            w.join(", ")
        )));
    }
    Ok((d, s))
}

/// Heatmaps as a C-contiguous float32 array, without a float64 round trip and without a copy when
/// they already are one (as a network returns them): they are the bulk of a detection. The
/// pipeline reads them in place, with the GIL released; the caller must not modify them from
/// another thread meanwhile (as with any buffer handed to a native library).
pub(super) fn f32_view<'py>(
    obj: &Bound<'py, PyAny>,
    name: &str,
) -> PyResult<PyReadonlyArrayDyn<'py, f32>> {
    let np = PyModule::import(obj.py(), "numpy")?;
    let arr = np
        .call_method1("ascontiguousarray", (obj, "float32"))
        .map_err(|e| err(format!("{name}: not an array of numbers ({e})")))?;
    arr.extract()
}

pub(super) fn finite(v: &[f64], name: &str) -> PyResult<()> {
    if v.iter().all(|x| x.is_finite()) {
        Ok(())
    } else {
        Err(err(format!("{name}: non-finite value")))
    }
}

pub(super) fn pose_of(r: &Bound<'_, PyAny>, t: &Bound<'_, PyAny>, name: &str) -> PyResult<Pose> {
    let p = Pose::new(
        mat3(r, &format!("{name}.R"))?,
        vec3(t, &format!("{name}.t"))?,
    );
    check_pose(&p, name).map_err(to_py)?;
    Ok(p)
}

pub(super) fn pts(obj: &Bound<'_, PyAny>, name: &str) -> PyResult<Vec<Vector3<f64>>> {
    let (d, _) = shaped(obj, name, &[None, Some(3)])?;
    points3(&d, name).map_err(to_py)
}

pub(super) fn vec1(obj: &Bound<'_, PyAny>, name: &str) -> PyResult<Vec<f64>> {
    let (d, s) = f64_array(obj, name)?;
    if s.len() > 1 {
        return Err(err(format!(
            "{name}: expected a 1-D array, got shape {s:?}"
        )));
    }
    Ok(d)
}

/// Non-negative integers below `max` (exactly integral values only).
pub(super) fn ints(obj: &Bound<'_, PyAny>, name: &str, max: f64) -> PyResult<Vec<usize>> {
    vec1(obj, name)?
        .into_iter()
        .enumerate()
        .map(|(i, v)| {
            if v.is_finite() && v >= 0.0 && v.fract() == 0.0 && v < max {
                Ok(v as usize)
            } else {
                Err(err(format!(
                    "{name}[{i}]: {v} is not an integer in [0, {max})"
                )))
            }
        })
        .collect()
}

pub(super) fn np_points<'py>(py: Python<'py>, p: &[Vector3<f64>]) -> PyResult<Bound<'py, PyAny>> {
    let flat: Vec<f64> = p.iter().flat_map(|v| [v.x, v.y, v.z]).collect();
    Ok(PyArray1::from_vec(py, flat)
        .reshape([p.len(), 3])?
        .into_any())
}

pub(super) fn put_pose(d: &Bound<'_, PyDict>, p: &Pose) -> PyResult<()> {
    d.set_item("R", np_mat3(d.py(), &p.r)?)?;
    d.set_item("t", np_vec3(d.py(), &p.t))?;
    Ok(())
}

pub(super) fn key<'py>(
    d: &Bound<'py, PyDict>,
    names: &[&str],
    ctx: &str,
) -> PyResult<Bound<'py, PyAny>> {
    for n in names {
        if let Some(v) = d.get_item(n)? {
            return Ok(v);
        }
    }
    Err(err(format!("{ctx}: missing key '{}'", names[0])))
}

pub(super) fn camera(d: &Bound<'_, PyAny>, ctx: &str) -> PyResult<Camera> {
    let d = d.cast::<PyDict>().map_err(|_| {
        err(format!(
            "{ctx}: expected a dict with cam_K, cam_R_w2c, cam_t_w2c"
        ))
    })?;
    let k = mat3(&key(d, &["cam_K", "K"], ctx)?, &format!("{ctx}.cam_K"))?;
    let r = mat3(
        &key(d, &["cam_R_w2c", "R_w2c"], ctx)?,
        &format!("{ctx}.cam_R_w2c"),
    )?;
    let t = vec3(
        &key(d, &["cam_t_w2c", "t_w2c"], ctx)?,
        &format!("{ctx}.cam_t_w2c"),
    )?;
    let size = match (d.get_item("width")?, d.get_item("height")?) {
        (Some(w), Some(h)) => Some((w.extract::<usize>()?, h.extract::<usize>()?)),
        _ => None,
    };
    Camera::new(k, Pose::new(r, t), size).map_err(|e| err(format!("{ctx}: {e}")))
}

pub(super) fn cameras(obj: &Bound<'_, PyAny>) -> PyResult<Vec<Camera>> {
    let mut out = Vec::new();
    for (i, c) in obj.try_iter()?.enumerate() {
        out.push(camera(&c?, &format!("cameras[{i}]"))?);
    }
    Ok(out)
}

/// `obj` as a C-contiguous float64 array, read in place when it already is one (no copy).
pub(super) fn f64_view<'py>(
    obj: &Bound<'py, PyAny>,
    name: &str,
) -> PyResult<PyReadonlyArrayDyn<'py, f64>> {
    let np = PyModule::import(obj.py(), "numpy")?;
    let arr = np
        .call_method1("ascontiguousarray", (obj, "float64"))
        .map_err(|e| err(format!("{name}: not an array of numbers ({e})")))?;
    arr.extract()
}

/// Whether every value is finite; branch-free per chunk so that it vectorises.
pub(super) fn all_finite(v: &[f64]) -> bool {
    !v.chunks(64)
        .any(|c| c.iter().fold(false, |acc, x| acc | !x.is_finite()))
}

/// None → no symmetry; a models_info entry (dict) → bop_toolkit's discretisation; an array
/// (S, 4, 4) → those transforms as given.
pub(super) fn symmetries(obj: Option<&Bound<'_, PyAny>>, step: f64) -> PyResult<Vec<Pose>> {
    let Some(obj) = obj.filter(|o| !o.is_none()) else {
        return Ok(Vec::new());
    };
    if let Ok(d) = obj.cast::<PyDict>() {
        let mut disc = Vec::new();
        if let Some(list) = d.get_item("symmetries_discrete")? {
            for (i, m) in list.try_iter()?.enumerate() {
                let (v, _) = f64_array(&m?, &format!("symmetries_discrete[{i}]"))?;
                if v.len() != 16 {
                    return Err(err(format!(
                        "symmetries_discrete[{i}]: expected 16 numbers"
                    )));
                }
                disc.push(Matrix4::from_row_slice(&v));
            }
        }
        let mut cont = Vec::new();
        if let Some(list) = d.get_item("symmetries_continuous")? {
            for (i, s) in list.try_iter()?.enumerate() {
                let s = s?;
                let sd = s
                    .cast::<PyDict>()
                    .map_err(|_| err(format!("symmetries_continuous[{i}]: expected a dict")))?;
                let ctx = format!("symmetries_continuous[{i}]");
                cont.push(ContinuousSymmetry {
                    axis: vec3(&key(sd, &["axis"], &ctx)?, &format!("{ctx}.axis"))?,
                    offset: vec3(&key(sd, &["offset"], &ctx)?, &format!("{ctx}.offset"))?,
                });
            }
        }
        return metrics::symmetry_transforms(&disc, &cont, step).map_err(to_py);
    }
    transforms(Some(obj), "symmetries")
}

/// None → none; an array (S, 4, 4) → those transforms; `name` names it in errors.
pub(super) fn transforms(obj: Option<&Bound<'_, PyAny>>, name: &str) -> PyResult<Vec<Pose>> {
    let Some(obj) = obj.filter(|o| !o.is_none()) else {
        return Ok(Vec::new());
    };
    let (v, s) = f64_array(obj, name)?;
    if s.len() != 3 || s[1] != 4 || s[2] != 4 {
        return Err(err(format!("{name}: expected (S, 4, 4), got shape {s:?}")));
    }
    finite(&v, name)?;
    Ok(v.chunks_exact(16)
        .map(|c| Pose::from_matrix4(&Matrix4::from_row_slice(c)))
        .collect())
}
