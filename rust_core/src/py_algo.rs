//! Python bindings of the pose-estimation algorithms (fusion, RANSAC, ICP, scoring, metrics).
//! Thin conversions only: every array goes through `f64_array` (float32, float64, ints, lists),
//! every error becomes a Python exception, nothing here can panic on user data.

use crate::bop::ContinuousSymmetry;
use crate::camera::{depth_to_world, Camera};
use crate::depth_refine;
use crate::fusion::{self, Candidate, CropBox, Detection, Field, Heatmaps, ViewMode};
use crate::geom::{check_pose, points3, Pose};
use crate::icp::{self, IcpParams, IcpResult};
use crate::metrics::{self, ErrorType};
use crate::pipeline::{self, PipelineParams};
use crate::py::{f64_array, mat3, mesh_arrays, np_mat3, np_vec3, to_py, vec3};
use crate::ransac::{self, Hypothesis, RansacParams};
use crate::score::{self, Sample, ScoreWeights};
use nalgebra::{Matrix3, Matrix4, Vector3};
use numpy::{PyArray1, PyArrayMethods, PyReadonlyArrayDyn, PyUntypedArrayMethods};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList};
use std::borrow::Cow;
use std::collections::HashSet;

fn err(msg: impl Into<String>) -> PyErr {
    PyValueError::new_err(msg.into())
}

// ------------------------------------------------------------------------------------------
// Array conversions

fn shaped(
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
fn f32_view<'py>(obj: &Bound<'py, PyAny>, name: &str) -> PyResult<PyReadonlyArrayDyn<'py, f32>> {
    let np = PyModule::import(obj.py(), "numpy")?;
    let arr = np
        .call_method1("ascontiguousarray", (obj, "float32"))
        .map_err(|e| err(format!("{name}: not an array of numbers ({e})")))?;
    arr.extract()
}

fn finite(v: &[f64], name: &str) -> PyResult<()> {
    if v.iter().all(|x| x.is_finite()) {
        Ok(())
    } else {
        Err(err(format!("{name}: non-finite value")))
    }
}

fn pose_of(r: &Bound<'_, PyAny>, t: &Bound<'_, PyAny>, name: &str) -> PyResult<Pose> {
    let p = Pose::new(
        mat3(r, &format!("{name}.R"))?,
        vec3(t, &format!("{name}.t"))?,
    );
    check_pose(&p, name).map_err(to_py)?;
    Ok(p)
}

fn pts(obj: &Bound<'_, PyAny>, name: &str) -> PyResult<Vec<Vector3<f64>>> {
    let (d, _) = shaped(obj, name, &[None, Some(3)])?;
    points3(&d, name).map_err(to_py)
}

fn vec1(obj: &Bound<'_, PyAny>, name: &str) -> PyResult<Vec<f64>> {
    let (d, s) = f64_array(obj, name)?;
    if s.len() > 1 {
        return Err(err(format!(
            "{name}: expected a 1-D array, got shape {s:?}"
        )));
    }
    Ok(d)
}

/// Non-negative integers below `max` (exactly integral values only).
fn ints(obj: &Bound<'_, PyAny>, name: &str, max: f64) -> PyResult<Vec<usize>> {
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

fn np_points<'py>(py: Python<'py>, p: &[Vector3<f64>]) -> PyResult<Bound<'py, PyAny>> {
    let flat: Vec<f64> = p.iter().flat_map(|v| [v.x, v.y, v.z]).collect();
    Ok(PyArray1::from_vec(py, flat)
        .reshape([p.len(), 3])?
        .into_any())
}

fn put_pose(d: &Bound<'_, PyDict>, p: &Pose) -> PyResult<()> {
    d.set_item("R", np_mat3(d.py(), &p.r)?)?;
    d.set_item("t", np_vec3(d.py(), &p.t))?;
    Ok(())
}

// ------------------------------------------------------------------------------------------
// Keyword parameters: every key must be known, so a typo is an error rather than a silent default.

struct Kw<'a, 'py> {
    d: Option<&'a Bound<'py, PyDict>>,
    used: HashSet<String>,
}

impl<'a, 'py> Kw<'a, 'py> {
    fn new(d: Option<&'a Bound<'py, PyDict>>) -> Self {
        Kw {
            d,
            used: HashSet::new(),
        }
    }
    fn get(&mut self, key: &str) -> PyResult<Option<Bound<'py, PyAny>>> {
        self.used.insert(key.to_string());
        match self.d {
            Some(d) => Ok(d.get_item(key)?.filter(|v| !v.is_none())),
            None => Ok(None),
        }
    }
    /// The value under `key` as a `T`, or `default` when absent; a wrong type names the key.
    fn value<T>(&mut self, key: &str, default: T, expected: &str) -> PyResult<T>
    where
        T: for<'b> FromPyObject<'b, 'py>,
    {
        match self.get(key)? {
            Some(v) => v
                .extract::<T>()
                .map_err(|_| err(format!("{key}: expected {expected}"))),
            None => Ok(default),
        }
    }
    fn f64(&mut self, key: &str, default: f64) -> PyResult<f64> {
        self.value(key, default, "a number")
    }
    fn usize(&mut self, key: &str, default: usize) -> PyResult<usize> {
        self.value(key, default, "an integer >= 0")
    }
    fn u64(&mut self, key: &str, default: u64) -> PyResult<u64> {
        self.value(key, default, "an integer >= 0")
    }
    fn bool(&mut self, key: &str, default: bool) -> PyResult<bool> {
        self.value(key, default, "true or false")
    }
    fn string(&mut self, key: &str) -> PyResult<Option<String>> {
        match self.get(key)? {
            Some(v) => Ok(Some(
                v.extract::<String>()
                    .map_err(|_| err(format!("{key}: expected a string")))?,
            )),
            None => Ok(None),
        }
    }
    fn finish(self) -> PyResult<()> {
        if let Some(d) = self.d {
            for k in d.keys() {
                let k: String = k.extract()?;
                if !self.used.contains(&k) {
                    return Err(err(format!("unknown parameter '{k}'")));
                }
            }
        }
        Ok(())
    }
}

fn icp_params(kw: &mut Kw<'_, '_>, base: IcpParams) -> PyResult<IcpParams> {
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

fn ransac_params(kw: &mut Kw<'_, '_>) -> PyResult<RansacParams> {
    let b = RansacParams::default();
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

fn view_mode(kw: &mut Kw<'_, '_>) -> PyResult<ViewMode> {
    match kw.string("views")? {
        Some(s) => s.parse().map_err(to_py),
        None => Ok(ViewMode::Detected),
    }
}

fn weights(kw: &mut Kw<'_, '_>) -> PyResult<ScoreWeights> {
    let b = ScoreWeights::default();
    Ok(ScoreWeights {
        w_kp: kw.f64("w_kp", b.w_kp)?,
        w_rmse: kw.f64("w_rmse", b.w_rmse)?,
        w_outlier: kw.f64("w_outlier", b.w_outlier)?,
    })
}

// ------------------------------------------------------------------------------------------
// Scene inputs

fn key<'py>(d: &Bound<'py, PyDict>, names: &[&str], ctx: &str) -> PyResult<Bound<'py, PyAny>> {
    for n in names {
        if let Some(v) = d.get_item(n)? {
            return Ok(v);
        }
    }
    Err(err(format!("{ctx}: missing key '{}'", names[0])))
}

fn camera(d: &Bound<'_, PyAny>, ctx: &str) -> PyResult<Camera> {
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

fn cameras(obj: &Bound<'_, PyAny>) -> PyResult<Vec<Camera>> {
    let mut out = Vec::new();
    for (i, c) in obj.try_iter()?.enumerate() {
        out.push(camera(&c?, &format!("cameras[{i}]"))?);
    }
    Ok(out)
}

/// `obj` as a C-contiguous float64 array, read in place when it already is one (no copy).
fn f64_view<'py>(obj: &Bound<'py, PyAny>, name: &str) -> PyResult<PyReadonlyArrayDyn<'py, f64>> {
    let np = PyModule::import(obj.py(), "numpy")?;
    let arr = np
        .call_method1("ascontiguousarray", (obj, "float64"))
        .map_err(|e| err(format!("{name}: not an array of numbers ({e})")))?;
    arr.extract()
}

/// Whether every value is finite; branch-free per chunk so that it vectorises.
fn all_finite(v: &[f64]) -> bool {
    !v.chunks(64)
        .any(|c| c.iter().fold(false, |acc, x| acc | !x.is_finite()))
}

/// A detection as read from Python: the heatmaps stay in their (float32, C-contiguous) numpy
/// array and are read in place, the candidates are parsed. [`as_detections`] borrows them.
struct DetInput<'py> {
    view: usize,
    heatmaps: PyReadonlyArrayDyn<'py, f32>,
    shape: (usize, usize, usize),
    crop: CropBox,
    candidates: Vec<Candidate>,
}

fn detection<'py>(obj: &Bound<'py, PyAny>, ctx: &str) -> PyResult<DetInput<'py>> {
    let d = obj
        .cast::<PyDict>()
        .map_err(|_| err(format!("{ctx}: expected a dict")))?;
    let view: usize = key(d, &["view"], ctx)?
        .extract()
        .map_err(|_| err(format!("{ctx}.view: expected an integer >= 0")))?;
    let hm = f32_view(&key(d, &["heatmaps"], ctx)?, &format!("{ctx}.heatmaps"))?;
    let hs = hm.shape().to_vec();
    if hs.len() != 3 {
        return Err(err(format!(
            "{ctx}.heatmaps: expected shape (K, h, w), got {hs:?}"
        )));
    }
    let (cd, cs) = f64_array(&key(d, &["crop"], ctx)?, &format!("{ctx}.crop"))?;
    if cd.len() != 4 {
        return Err(err(format!(
            "{ctx}.crop: expected (x0, y0, sx, sy), got shape {cs:?}"
        )));
    }
    let crop = CropBox {
        x0: cd[0],
        y0: cd[1],
        sx: cd[2],
        sy: cd[3],
    };
    let k = hs[0];
    // Validation only (shape, NaN, crop); `as_detections` builds the borrowing value.
    Heatmaps::new(k, hs[1], hs[2], hm.as_slice()?, crop).map_err(|e| err(format!("{ctx}: {e}")))?;
    let cand = f64_view(&key(d, &["candidates"], ctx)?, &format!("{ctx}.candidates"))?;
    let ps = cand.shape().to_vec();
    let pd = cand.as_slice()?;
    let src = pts(&key(d, &["points"], ctx)?, &format!("{ctx}.points"))?;
    if !all_finite(pd) {
        return Err(err(format!("{ctx}.candidates: non-finite value")));
    }
    let mut candidates = Vec::new();
    match ps.as_slice() {
        // Dense: one row per source pixel, K candidates each.
        [p, kk, 3] => {
            if *kk != k {
                return Err(err(format!(
                    "{ctx}.candidates: {kk} keypoints per pixel but {k} heatmaps"
                )));
            }
            if src.len() != *p {
                return Err(err(format!(
                    "{ctx}.points: {} rows but {p} candidate rows",
                    src.len()
                )));
            }
            let pixels = match d.get_item("pixels")? {
                Some(v) => ints(&v, &format!("{ctx}.pixels"), u32::MAX as f64)?,
                None => (0..*p).collect(),
            };
            if pixels.len() != *p {
                return Err(err(format!(
                    "{ctx}.pixels: {} values but {p} candidate rows",
                    pixels.len()
                )));
            }
            candidates.reserve_exact(p * k);
            for (row, vals) in pd.chunks_exact(3 * k).enumerate() {
                let (pixel, src) = (pixels[row] as u32, src[row]);
                candidates.extend(vals.chunks_exact(3).enumerate().map(|(kp, v)| Candidate {
                    kp,
                    p: Vector3::new(v[0], v[1], v[2]),
                    pixel,
                    src,
                }));
            }
        }
        // Flat: one row per candidate with its keypoint index, pixel and source point.
        [n, 3] => {
            let kps = ints(
                &key(d, &["kp_index"], ctx)?,
                &format!("{ctx}.kp_index"),
                k as f64,
            )?;
            let pixels = ints(
                &key(d, &["pixels"], ctx)?,
                &format!("{ctx}.pixels"),
                u32::MAX as f64,
            )?;
            if kps.len() != *n || pixels.len() != *n || src.len() != *n {
                return Err(err(format!(
                    "{ctx}: candidates, kp_index, pixels and points need {n} rows each"
                )));
            }
            candidates.reserve_exact(*n);
            for i in 0..*n {
                candidates.push(Candidate {
                    kp: kps[i],
                    p: Vector3::new(pd[3 * i], pd[3 * i + 1], pd[3 * i + 2]),
                    pixel: pixels[i] as u32,
                    src: src[i],
                });
            }
        }
        [0] => {}
        _ => {
            return Err(err(format!(
                "{ctx}.candidates: expected (N, 3) or (P, K, 3), got {ps:?}"
            )))
        }
    }
    Ok(DetInput {
        view,
        heatmaps: hm,
        shape: (k, hs[1], hs[2]),
        crop,
        candidates,
    })
}

fn detections<'py>(obj: &Bound<'py, PyAny>) -> PyResult<Vec<DetInput<'py>>> {
    let mut out = Vec::new();
    for (i, d) in obj.try_iter()?.enumerate() {
        out.push(detection(&d?, &format!("detections[{i}]"))?);
    }
    Ok(out)
}

/// The detections, their heatmaps borrowed from the numpy arrays (validated in `detection`).
/// The candidates are moved out of `inputs`, which must not be used again for them.
fn as_detections<'a>(inputs: &'a mut [DetInput<'_>]) -> PyResult<Vec<Detection<'a>>> {
    let mut out = Vec::with_capacity(inputs.len());
    for d in inputs.iter_mut() {
        let (k, h, w) = d.shape;
        out.push(Detection {
            view: d.view,
            heatmaps: Heatmaps {
                k,
                h,
                w,
                data: Cow::Borrowed(d.heatmaps.as_slice()?),
                crop: d.crop,
            },
            candidates: std::mem::take(&mut d.candidates),
        });
    }
    Ok(out)
}

/// None → no symmetry; a models_info entry (dict) → bop_toolkit's discretisation; an array
/// (S, 4, 4) → those transforms as given.
fn symmetries(obj: Option<&Bound<'_, PyAny>>, step: f64) -> PyResult<Vec<Pose>> {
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
    let (v, s) = f64_array(obj, "symmetries")?;
    if s.len() != 3 || s[1] != 4 || s[2] != 4 {
        return Err(err(format!(
            "symmetries: expected a models_info dict or (S, 4, 4), got shape {s:?}"
        )));
    }
    finite(&v, "symmetries")?;
    Ok(v.chunks_exact(16)
        .map(|c| Pose::from_matrix4(&Matrix4::from_row_slice(c)))
        .collect())
}

fn group_of(obj: &Bound<'_, PyAny>, n: usize) -> PyResult<Vec<usize>> {
    ints(obj, "group", n as f64)
}

// ------------------------------------------------------------------------------------------
// Cameras

/// Pixel coordinates (N, 2) of world points; rows of points behind a camera are NaN.
#[pyfunction]
#[pyo3(signature = (points, K, R_w2c, t_w2c))]
#[allow(non_snake_case)]
fn project_points<'py>(
    py: Python<'py>,
    points: &Bound<'py, PyAny>,
    K: &Bound<'py, PyAny>,
    R_w2c: &Bound<'py, PyAny>,
    t_w2c: &Bound<'py, PyAny>,
) -> PyResult<Bound<'py, PyAny>> {
    let cam = Camera::new(
        mat3(K, "K")?,
        Pose::new(mat3(R_w2c, "R_w2c")?, vec3(t_w2c, "t_w2c")?),
        None,
    )
    .map_err(to_py)?;
    let p = pts(points, "points")?;
    let flat: Vec<f64> = p
        .iter()
        .flat_map(|q| {
            cam.project(q)
                .map_or([f64::NAN, f64::NAN], |uv| [uv.x, uv.y])
        })
        .collect();
    Ok(PyArray1::from_vec(py, flat)
        .reshape([p.len(), 2])?
        .into_any())
}

/// Masked depth (H, W) → world points. Returns {"points": (N, 3), "pixels": (N,) flat index}.
#[pyfunction]
#[pyo3(signature = (depth, K, R_w2c, t_w2c, mask=None, depth_scale=1.0, min_depth=0.0, max_depth=f64::INFINITY))]
#[allow(non_snake_case, clippy::too_many_arguments)]
fn depth_to_cloud<'py>(
    py: Python<'py>,
    depth: &Bound<'py, PyAny>,
    K: &Bound<'py, PyAny>,
    R_w2c: &Bound<'py, PyAny>,
    t_w2c: &Bound<'py, PyAny>,
    mask: Option<&Bound<'py, PyAny>>,
    depth_scale: f64,
    min_depth: f64,
    max_depth: f64,
) -> PyResult<Bound<'py, PyDict>> {
    let cam = Camera::new(
        mat3(K, "K")?,
        Pose::new(mat3(R_w2c, "R_w2c")?, vec3(t_w2c, "t_w2c")?),
        None,
    )
    .map_err(to_py)?;
    let (mut dd, ds) = shaped(depth, "depth", &[None, None])?;
    if !(depth_scale.is_finite() && depth_scale > 0.0) {
        return Err(err("depth_scale: must be > 0"));
    }
    for v in &mut dd {
        *v *= depth_scale;
    }
    let m = match mask {
        Some(m) if !m.is_none() => {
            let (md, ms) = f64_array(m, "mask")?;
            if ms != ds {
                return Err(err(format!("mask: shape {ms:?} differs from depth {ds:?}")));
            }
            Some(md.into_iter().map(|v| v != 0.0).collect::<Vec<bool>>())
        }
        _ => None,
    };
    let c = depth_to_world(
        &cam,
        &dd,
        ds[1],
        ds[0],
        m.as_deref(),
        (min_depth, max_depth),
    )
    .map_err(to_py)?;
    let d = PyDict::new(py);
    d.set_item("points", np_points(py, &c.points)?)?;
    let px: Vec<i64> = c.pixels.iter().map(|&p| p as i64).collect();
    d.set_item("pixels", PyArray1::from_vec(py, px))?;
    Ok(d)
}

/// Rigid transform (R (3,3), t (3,)) minimising Σ w‖R·src + t − dst‖².
#[pyfunction]
#[pyo3(signature = (src, dst, weights=None))]
fn kabsch<'py>(
    py: Python<'py>,
    src: &Bound<'py, PyAny>,
    dst: &Bound<'py, PyAny>,
    weights: Option<&Bound<'py, PyAny>>,
) -> PyResult<(Bound<'py, PyAny>, Bound<'py, PyAny>)> {
    let s = pts(src, "src")?;
    let d = pts(dst, "dst")?;
    let w = weights
        .filter(|w| !w.is_none())
        .map(|w| vec1(w, "weights"))
        .transpose()?;
    let p = crate::kabsch::kabsch(&s, &d, w.as_deref()).map_err(to_py)?;
    Ok((np_mat3(py, &p.r)?, np_vec3(py, &p.t)))
}

// ------------------------------------------------------------------------------------------
// ICP

/// Dense model samples with normals and their kd-tree, built once.
#[pyclass(name = "ModelIndex", module = "rust_core", frozen)]
struct PyModelIndex {
    inner: icp::ModelIndex,
}

fn icp_dict<'py>(py: Python<'py>, r: &IcpResult) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    put_pose(&d, &r.pose)?;
    d.set_item("rmse", r.rmse)?;
    d.set_item("inlier_fraction", r.inlier_fraction)?;
    d.set_item("iterations", r.iterations)?;
    d.set_item("converged", r.converged)?;
    d.set_item("success", r.success)?;
    Ok(d)
}

fn run_icp<'py>(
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
fn icp_py<'py>(
    py: Python<'py>,
    model: &Bound<'py, PyModelIndex>,
    scene: &Bound<'py, PyAny>,
    R: &Bound<'py, PyAny>,
    t: &Bound<'py, PyAny>,
    kwargs: Option<&Bound<'py, PyDict>>,
) -> PyResult<Bound<'py, PyDict>> {
    run_icp(py, &model.get().inner, scene, R, t, kwargs)
}

// ------------------------------------------------------------------------------------------
// Fusion and RANSAC

/// Groups detections across views: [{"detections": [int], "centre": (3,) or None}].
#[pyfunction]
#[pyo3(signature = (cameras, detections, assoc_radius=10.0))]
fn associate_detections<'py>(
    py: Python<'py>,
    cameras: &Bound<'py, PyAny>,
    detections: &Bound<'py, PyAny>,
    assoc_radius: f64,
) -> PyResult<Bound<'py, PyList>> {
    let cams = self::cameras(cameras)?;
    let mut inputs = self::detections(detections)?;
    let dets = as_detections(&mut inputs)?;
    let world = fusion::to_world(&cams, &dets).map_err(to_py)?;
    let groups = fusion::associate(&dets, &world, assoc_radius).map_err(to_py)?;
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
}

/// U_k(p) of world points p with keypoint indices k over the views of `group`.
/// Returns {"u": (N,), "n_views": (N,) int64}.
#[pyfunction]
#[pyo3(signature = (cameras, detections, group, points, kp_index, eps=1e-4, views="detected"))]
#[allow(clippy::too_many_arguments)]
fn keypoint_uncertainty<'py>(
    py: Python<'py>,
    cameras: &Bound<'py, PyAny>,
    detections: &Bound<'py, PyAny>,
    group: &Bound<'py, PyAny>,
    points: &Bound<'py, PyAny>,
    kp_index: &Bound<'py, PyAny>,
    eps: f64,
    views: &str,
) -> PyResult<Bound<'py, PyDict>> {
    let cams = self::cameras(cameras)?;
    let mut inputs = self::detections(detections)?;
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
}

fn hyp_dict<'py>(py: Python<'py>, h: &Hypothesis) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    put_pose(&d, &h.pose)?;
    d.set_item("score", h.score)?;
    d.set_item("uncertainty", h.uncertainty)?;
    d.set_item("inliers", h.inliers)?;
    Ok(d)
}

/// RANSAC on the candidates of the detections in `group`: up to top_k distinct hypotheses,
/// best (lowest Σ U) first; [] when there is no pose.
#[pyfunction]
#[pyo3(signature = (cameras, detections, group, model_keypoints, symmetries=None, **kwargs))]
fn ransac_pose<'py>(
    py: Python<'py>,
    cameras: &Bound<'py, PyAny>,
    detections: &Bound<'py, PyAny>,
    group: &Bound<'py, PyAny>,
    model_keypoints: &Bound<'py, PyAny>,
    symmetries: Option<&Bound<'py, PyAny>>,
    kwargs: Option<&Bound<'py, PyDict>>,
) -> PyResult<Bound<'py, PyList>> {
    let cams = self::cameras(cameras)?;
    let mut inputs = self::detections(detections)?;
    let dets = as_detections(&mut inputs)?;
    let g = group_of(group, dets.len())?;
    let kps = pts(model_keypoints, "model_keypoints")?;
    let mut kw = Kw::new(kwargs);
    let p = ransac_params(&mut kw)?;
    let eps = kw.f64("eps", 1e-4)?;
    let mode = view_mode(&mut kw)?;
    let step = kw.f64("max_sym_disc_step", metrics::DEFAULT_SYM_DISC_STEP)?;
    kw.finish()?;
    let syms = self::symmetries(symmetries, step)?;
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
}

/// `groups`: a list of dicts {"detections": [indices], "R": (3, 3) | None, "t": (3,) | None}.
fn given_groups(g: &Bound<'_, PyAny>) -> PyResult<Vec<pipeline::GivenGroup>> {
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
#[pyfunction]
#[pyo3(signature = (cameras, detections, model_keypoints, model, symmetries=None, **kwargs))]
fn estimate_poses<'py>(
    py: Python<'py>,
    cameras: &Bound<'py, PyAny>,
    detections: &Bound<'py, PyAny>,
    model_keypoints: &Bound<'py, PyAny>,
    model: &Bound<'py, PyModelIndex>,
    symmetries: Option<&Bound<'py, PyAny>>,
    kwargs: Option<&Bound<'py, PyDict>>,
) -> PyResult<Bound<'py, PyList>> {
    let cams = self::cameras(cameras)?;
    let mut inputs = self::detections(detections)?;
    let dets = as_detections(&mut inputs)?;
    let kps = pts(model_keypoints, "model_keypoints")?;
    let b = PipelineParams::default();
    let mut kw = Kw::new(kwargs);
    let step = kw.f64("max_sym_disc_step", metrics::DEFAULT_SYM_DISC_STEP)?;
    let p = PipelineParams {
        assoc_radius: kw.f64("assoc_radius", b.assoc_radius)?,
        views: view_mode(&mut kw)?,
        eps: kw.f64("eps", b.eps)?,
        ransac: ransac_params(&mut kw)?,
        icp: icp_params(&mut kw, b.icp.clone())?,
        cloud_keep_fraction: kw.f64("cloud_keep_fraction", b.cloud_keep_fraction)?,
        cloud_max_uncertainty: kw.f64("cloud_max_uncertainty", b.cloud_max_uncertainty)?,
        icp_hypotheses: kw.usize("icp_hypotheses", b.icp_hypotheses)?,
        max_uncertainty_views: kw.usize("max_uncertainty_views", b.max_uncertainty_views)?,
        weights: weights(&mut kw)?,
        twins: self::symmetries(kw.get("twins")?.as_ref(), step)?,
    };
    let groups = match kw.get("groups")? {
        Some(g) => Some(given_groups(&g)?),
        None => None,
    };
    kw.finish()?;
    let syms = self::symmetries(symmetries, step)?;
    let m = &model.get().inner;
    let est = py
        .detach(|| {
            pipeline::estimate_poses_grouped(&cams, &dets, groups.as_deref(), &kps, m, &syms, &p)
        })
        .map_err(to_py)?;
    let out = PyList::empty(py);
    for o in &est {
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

// ------------------------------------------------------------------------------------------
// Depth refinement

/// One view's depth, width, height and optional grey image, as copied from Python.
type ViewImages = (Vec<f32>, usize, usize, Option<Vec<f32>>);

/// Polishes every pose of one scene's estimates against the views' sensor depth along the rays
/// (rust_core::depth_refine) and, with edge_weight > 0, the edges of their grey images. `views`:
/// dicts with cam_K, cam_R_w2c, cam_t_w2c, "depth" (H, W) in mm (0 = none) and optional "gray"
/// (H, W); `vertices` (N, 3) / `faces` (M, 3): the model mesh; `poses`: (R, t) model-to-world
/// pairs. One dict per pose: R, t, success, pixels, rmse, edges, iterations and support (the turn
/// search's score of the kept pose within tau_end; None where no search ran).
#[pyfunction]
#[pyo3(signature = (views, vertices, faces, poses, **kwargs))]
fn refine_depth<'py>(
    py: Python<'py>,
    views: &Bound<'py, PyAny>,
    vertices: &Bound<'py, PyAny>,
    faces: &Bound<'py, PyAny>,
    poses: &Bound<'py, PyAny>,
    kwargs: Option<&Bound<'py, PyDict>>,
) -> PyResult<Bound<'py, PyList>> {
    let (vv, ff) = mesh_arrays(vertices, faces, "mesh")?;
    let mesh = depth_refine::Mesh::new(vv, ff).map_err(to_py)?;
    let mut cams = Vec::new();
    let mut depths: Vec<ViewImages> = Vec::new();
    for (i, v) in views.try_iter()?.enumerate() {
        let v = v?;
        let ctx = format!("views[{i}]");
        cams.push(camera(&v, &ctx)?);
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
        depths.push((data.to_vec(), shape[1], shape[0], gray));
    }
    let mut ps = Vec::new();
    for (i, q) in poses.try_iter()?.enumerate() {
        let q = q?;
        ps.push(pose_of(
            &q.get_item(0)?,
            &q.get_item(1)?,
            &format!("poses[{i}]"),
        )?);
    }
    let b = depth_refine::DepthRefineParams::default();
    let mut kw = Kw::new(kwargs);
    let p = depth_refine::DepthRefineParams {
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
        search_outline_weight: kw.value(
            "search_outline_weight",
            b.search_outline_weight,
            "a number or None",
        )?,
        search_outline_focal_px: kw.value(
            "search_outline_focal_px",
            b.search_outline_focal_px,
            "a number or None",
        )?,
        search_finalists: kw.usize("search_finalists", b.search_finalists)?,
        search_crease_weight: kw.f64("search_crease_weight", b.search_crease_weight)?,
        search_crease_deg: kw.f64("search_crease_deg", b.search_crease_deg)?,
        crease_weight: kw.f64("crease_weight", b.crease_weight)?,
        crease_focal_px: kw.value("crease_focal_px", b.crease_focal_px, "a number or None")?,
        crease_clear_px: kw.f64("crease_clear_px", b.crease_clear_px)?,
    };
    kw.finish()?;
    let dv: Vec<depth_refine::DepthView> = cams
        .iter()
        .zip(&depths)
        .map(|(cam, (d, w, h, g))| depth_refine::DepthView {
            cam,
            width: *w,
            height: *h,
            depth: d,
            gray: g.as_deref(),
        })
        .collect();
    let out = py
        .detach(|| depth_refine::refine_depth(&mesh, &dv, &ps, &p))
        .map_err(to_py)?;
    let list = PyList::empty(py);
    for r in &out {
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

// ------------------------------------------------------------------------------------------
// Confidence

/// exp(−(w_kp·U + w_rmse·rmse + w_outlier·(1 − inlier_fraction))), element-wise on 1-D arrays.
#[pyfunction]
#[pyo3(signature = (uncertainty, rmse, inlier_fraction, w_kp=1.0, w_rmse=1.0, w_outlier=2.0))]
fn confidence<'py>(
    py: Python<'py>,
    uncertainty: &Bound<'py, PyAny>,
    rmse: &Bound<'py, PyAny>,
    inlier_fraction: &Bound<'py, PyAny>,
    w_kp: f64,
    w_rmse: f64,
    w_outlier: f64,
) -> PyResult<Bound<'py, PyAny>> {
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
}

/// Grid-searches weights and a confidence threshold reaching `target_precision` on validation
/// results; returns {"w_kp", "w_rmse", "w_outlier", "threshold", "precision", "recall",
/// "average_precision", "achieved"}.
#[pyfunction]
#[pyo3(signature = (uncertainty, rmse, inlier_fraction, correct, target_precision=0.95))]
fn fit_confidence<'py>(
    py: Python<'py>,
    uncertainty: &Bound<'py, PyAny>,
    rmse: &Bound<'py, PyAny>,
    inlier_fraction: &Bound<'py, PyAny>,
    correct: &Bound<'py, PyAny>,
    target_precision: f64,
) -> PyResult<Bound<'py, PyDict>> {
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
}

// ------------------------------------------------------------------------------------------
// Metrics

/// Symmetry transforms (S, 4, 4) of a models_info entry, identity first (bop_toolkit's).
#[pyfunction]
#[pyo3(signature = (model_info, max_sym_disc_step=0.01))]
fn symmetry_transforms<'py>(
    py: Python<'py>,
    model_info: &Bound<'py, PyAny>,
    max_sym_disc_step: f64,
) -> PyResult<Bound<'py, PyAny>> {
    if model_info.cast::<PyDict>().is_err() {
        return Err(err("model_info: expected a models_info entry (dict)"));
    }
    let mut s = self::symmetries(Some(model_info), max_sym_disc_step)?;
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
}

/// {"add", "adi", "mssd", "re", "te", "re_sym", "te_sym"} of an estimate against ground truth
/// (bop_toolkit definitions; re in degrees, distances in model units).
#[pyfunction]
#[pyo3(signature = (R_est, t_est, R_gt, t_gt, model_points, symmetries=None))]
#[allow(non_snake_case)]
fn pose_errors<'py>(
    py: Python<'py>,
    R_est: &Bound<'py, PyAny>,
    t_est: &Bound<'py, PyAny>,
    R_gt: &Bound<'py, PyAny>,
    t_gt: &Bound<'py, PyAny>,
    model_points: &Bound<'py, PyAny>,
    symmetries: Option<&Bound<'py, PyAny>>,
) -> PyResult<Bound<'py, PyDict>> {
    let e = pose_of(R_est, t_est, "est")?;
    let g = pose_of(R_gt, t_gt, "gt")?;
    let p = pts(model_points, "model_points")?;
    let syms = self::symmetries(symmetries, metrics::DEFAULT_SYM_DISC_STEP)?;
    let (add, adi, mssd) = py
        .detach(|| -> crate::error::Result<(f64, f64, f64)> {
            Ok((
                metrics::add(&e, &g, &p)?,
                metrics::adi(&e, &g, &p)?,
                metrics::mssd(&e, &g, &p, &syms)?,
            ))
        })
        .map_err(to_py)?;
    let (re_s, te_s) = metrics::re_te_sym(&e, &g, &syms);
    let d = PyDict::new(py);
    d.set_item("add", add)?;
    d.set_item("adi", adi)?;
    d.set_item("mssd", mssd)?;
    d.set_item("re", metrics::re(&e, &g))?;
    d.set_item("te", metrics::te(&e, &g))?;
    d.set_item("re_sym", re_s)?;
    d.set_item("te_sym", te_s)?;
    Ok(d)
}

/// bop_toolkit-style matching: (E,) int64 ground-truth index per estimate, −1 if unmatched.
/// `errors` is (E, G); `thresholds` a number or (G,).
#[pyfunction]
fn match_poses<'py>(
    py: Python<'py>,
    scores: &Bound<'py, PyAny>,
    errors: &Bound<'py, PyAny>,
    thresholds: &Bound<'py, PyAny>,
) -> PyResult<Bound<'py, PyAny>> {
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
}

/// Errors and matches of one object type in one scene. Returns {"errors": (E, G), "matches":
/// (E,) int64, "tp": (E,) bool, "n_gt", "n_correct", "correct_detection_rate"}; an estimate is
/// correct when matched with error < correct_fraction·diameter.
#[pyfunction]
#[pyo3(signature = (R_est, t_est, scores, R_gt, t_gt, model_points, diameter, symmetries=None, error_type="add", correct_fraction=0.1))]
#[allow(non_snake_case, clippy::too_many_arguments)]
fn evaluate_scene<'py>(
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
    let poses = |r: &Bound<'py, PyAny>, t: &Bound<'py, PyAny>, name: &str| -> PyResult<Vec<Pose>> {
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
    };
    let est = poses(R_est, t_est, "est")?;
    let gt = poses(R_gt, t_gt, "gt")?;
    let s = vec1(scores, "scores")?;
    if s.len() != est.len() {
        return Err(err("scores: one score per estimate required"));
    }
    if !(diameter.is_finite() && diameter > 0.0 && correct_fraction > 0.0) {
        return Err(err("diameter and correct_fraction must be > 0"));
    }
    let kind: ErrorType = error_type.parse().map_err(to_py)?;
    let p = pts(model_points, "model_points")?;
    let syms = self::symmetries(symmetries, metrics::DEFAULT_SYM_DISC_STEP)?;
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
    let n_correct = m.iter().filter(|g| g.is_some()).count();
    let flat: Vec<f64> = errors.iter().flatten().copied().collect();
    let d = PyDict::new(py);
    d.set_item(
        "errors",
        PyArray1::from_vec(py, flat).reshape([est.len(), gt.len()])?,
    )?;
    let mi: Vec<i64> = m.iter().map(|g| g.map_or(-1, |g| g as i64)).collect();
    d.set_item("matches", PyArray1::from_vec(py, mi))?;
    let tp: Vec<bool> = m.iter().map(|g| g.is_some()).collect();
    d.set_item("tp", PyArray1::from_vec(py, tp))?;
    d.set_item("n_gt", gt.len())?;
    d.set_item("n_correct", n_correct)?;
    d.set_item(
        "correct_detection_rate",
        if gt.is_empty() {
            0.0
        } else {
            n_correct as f64 / gt.len() as f64
        },
    )?;
    Ok(d)
}

/// Precision–recall over estimates pooled across scenes: {"thresholds", "precision", "recall",
/// "average_precision"}.
#[pyfunction]
fn precision_recall<'py>(
    py: Python<'py>,
    scores: &Bound<'py, PyAny>,
    tp: &Bound<'py, PyAny>,
    n_gt: usize,
) -> PyResult<Bound<'py, PyDict>> {
    let s = vec1(scores, "scores")?;
    let t: Vec<bool> = vec1(tp, "tp")?.into_iter().map(|v| v != 0.0).collect();
    let c = metrics::precision_recall(&s, &t, n_gt).map_err(to_py)?;
    let d = PyDict::new(py);
    d.set_item("thresholds", PyArray1::from_vec(py, c.thresholds))?;
    d.set_item("precision", PyArray1::from_vec(py, c.precision))?;
    d.set_item("recall", PyArray1::from_vec(py, c.recall))?;
    d.set_item("average_precision", c.average_precision)?;
    Ok(d)
}

pub(crate) fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PyModelIndex>()?;
    m.add_function(wrap_pyfunction!(project_points, m)?)?;
    m.add_function(wrap_pyfunction!(depth_to_cloud, m)?)?;
    m.add_function(wrap_pyfunction!(kabsch, m)?)?;
    m.add_function(wrap_pyfunction!(icp_py, m)?)?;
    m.add_function(wrap_pyfunction!(associate_detections, m)?)?;
    m.add_function(wrap_pyfunction!(keypoint_uncertainty, m)?)?;
    m.add_function(wrap_pyfunction!(ransac_pose, m)?)?;
    m.add_function(wrap_pyfunction!(estimate_poses, m)?)?;
    m.add_function(wrap_pyfunction!(refine_depth, m)?)?;
    m.add_function(wrap_pyfunction!(confidence, m)?)?;
    m.add_function(wrap_pyfunction!(fit_confidence, m)?)?;
    m.add_function(wrap_pyfunction!(symmetry_transforms, m)?)?;
    m.add_function(wrap_pyfunction!(pose_errors, m)?)?;
    m.add_function(wrap_pyfunction!(match_poses, m)?)?;
    m.add_function(wrap_pyfunction!(evaluate_scene, m)?)?;
    m.add_function(wrap_pyfunction!(precision_recall, m)?)?;
    Ok(())
}
