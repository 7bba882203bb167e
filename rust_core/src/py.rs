//! Python bindings: thin conversions between numpy/dicts and the Rust types. No algorithm here.

use crate::bop::{self, Camera, GtInfo, GtPose, ResultRow, SceneCamera};
use crate::error::{CoreError, ErrorKind};
use crate::images::{self, Plane};
use crate::raster;
use crate::scene;
use nalgebra::{Matrix3, Vector3};
use numpy::{PyArray1, PyArrayMethods, PyReadonlyArrayDyn, PyUntypedArrayMethods};
use pyo3::create_exception;
use pyo3::exceptions::{PyFileNotFoundError, PyOSError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList};
use std::collections::BTreeMap;
use std::path::PathBuf;

create_exception!(
    rust_core,
    BopFormatError,
    PyValueError,
    "A BOP file is truncated, malformed or has a field of the wrong shape."
);

pub(crate) fn to_py(e: CoreError) -> PyErr {
    let msg = e.to_string();
    match e.kind {
        ErrorKind::Missing => PyFileNotFoundError::new_err(msg),
        ErrorKind::Io => PyOSError::new_err(msg),
        ErrorKind::Format => BopFormatError::new_err(msg),
        ErrorKind::Input => PyValueError::new_err(msg),
    }
}

/// Any array-like of numbers (float32, float64, ints, nested lists) as float64, with its shape.
pub(crate) fn f64_array(obj: &Bound<'_, PyAny>, name: &str) -> PyResult<(Vec<f64>, Vec<usize>)> {
    let np = PyModule::import(obj.py(), "numpy")?;
    let arr = np
        .call_method1("ascontiguousarray", (obj, "float64"))
        .map_err(|e| PyValueError::new_err(format!("{name}: not an array of numbers ({e})")))?;
    let ro: PyReadonlyArrayDyn<'_, f64> = arr.extract()?;
    let shape = ro.shape().to_vec();
    let data = ro.as_slice()?.to_vec();
    Ok((data, shape))
}

pub(crate) fn fixed<const N: usize>(obj: &Bound<'_, PyAny>, name: &str) -> PyResult<[f64; N]> {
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

pub(crate) fn mat3(obj: &Bound<'_, PyAny>, name: &str) -> PyResult<Matrix3<f64>> {
    Ok(Matrix3::from_row_slice(&fixed::<9>(obj, name)?))
}

pub(crate) fn vec3(obj: &Bound<'_, PyAny>, name: &str) -> PyResult<Vector3<f64>> {
    Ok(Vector3::from_row_slice(&fixed::<3>(obj, name)?))
}

pub(crate) fn np_mat3<'py>(py: Python<'py>, m: &Matrix3<f64>) -> PyResult<Bound<'py, PyAny>> {
    let rows: Vec<f64> = (0..3)
        .flat_map(|r| (0..3).map(move |c| m[(r, c)]))
        .collect();
    Ok(PyArray1::from_vec(py, rows).reshape([3, 3])?.into_any())
}

pub(crate) fn np_vec3<'py>(py: Python<'py>, v: &Vector3<f64>) -> Bound<'py, PyAny> {
    PyArray1::from_vec(py, vec![v.x, v.y, v.z]).into_any()
}

/// A triangle mesh from (N, 3) vertices and (M, 3) non-negative integer face indices (any numeric
/// dtype); `ctx` names it in errors. Index range is checked by the consumer.
pub(crate) type MeshArrays = (Vec<[f64; 3]>, Vec<[usize; 3]>);

pub(crate) fn mesh_arrays(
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

fn item<'py>(d: &Bound<'py, PyDict>, key: &str, ctx: &str) -> PyResult<Bound<'py, PyAny>> {
    d.get_item(key)?
        .ok_or_else(|| PyValueError::new_err(format!("{ctx}: missing key '{key}'")))
}

// ------------------------------------------------------------------------------------------
// JSON files

#[pyfunction]
fn read_camera(py: Python<'_>, path: PathBuf) -> PyResult<Bound<'_, PyDict>> {
    let c = bop::read_camera(&path).map_err(to_py)?;
    let d = PyDict::new(py);
    d.set_item("width", c.width)?;
    d.set_item("height", c.height)?;
    d.set_item("fx", c.fx)?;
    d.set_item("fy", c.fy)?;
    d.set_item("cx", c.cx)?;
    d.set_item("cy", c.cy)?;
    d.set_item("depth_scale", c.depth_scale)?;
    Ok(d)
}

#[pyfunction]
fn write_camera(path: PathBuf, cam: &Bound<'_, PyDict>) -> PyResult<()> {
    let num = |k: &str| -> PyResult<f64> { item(cam, k, "camera")?.extract() };
    let int = |k: &str| -> PyResult<u32> { item(cam, k, "camera")?.extract() };
    let c = Camera {
        width: int("width")?,
        height: int("height")?,
        fx: num("fx")?,
        fy: num("fy")?,
        cx: num("cx")?,
        cy: num("cy")?,
        depth_scale: num("depth_scale")?,
    };
    bop::write_camera(&path, &c).map_err(to_py)
}

#[pyfunction]
fn read_scene_camera(py: Python<'_>, path: PathBuf) -> PyResult<Bound<'_, PyDict>> {
    let cams = bop::read_scene_camera(&path).map_err(to_py)?;
    let out = PyDict::new(py);
    for (id, c) in cams {
        let d = PyDict::new(py);
        d.set_item("cam_K", np_mat3(py, &c.cam_k)?)?;
        d.set_item("depth_scale", c.depth_scale)?;
        if let (Some(r), Some(t)) = (c.r_w2c, c.t_w2c) {
            d.set_item("cam_R_w2c", np_mat3(py, &r)?)?;
            d.set_item("cam_t_w2c", np_vec3(py, &t))?;
        }
        out.set_item(id, d)?;
    }
    Ok(out)
}

#[pyfunction]
fn write_scene_camera(path: PathBuf, entries: &Bound<'_, PyDict>) -> PyResult<()> {
    let mut cams = BTreeMap::new();
    for (k, v) in entries.iter() {
        let id: u32 = k.extract()?;
        let d = v.cast::<PyDict>()?;
        let ctx = format!("scene_camera[{id}]");
        let r = d.get_item("cam_R_w2c")?;
        let t = d.get_item("cam_t_w2c")?;
        cams.insert(
            id,
            SceneCamera {
                cam_k: mat3(&item(d, "cam_K", &ctx)?, &format!("{ctx}.cam_K"))?,
                depth_scale: item(d, "depth_scale", &ctx)?.extract()?,
                r_w2c: r
                    .map(|r| mat3(&r, &format!("{ctx}.cam_R_w2c")))
                    .transpose()?,
                t_w2c: t
                    .map(|t| vec3(&t, &format!("{ctx}.cam_t_w2c")))
                    .transpose()?,
            },
        );
    }
    bop::write_scene_camera(&path, &cams).map_err(to_py)
}

#[pyfunction]
fn read_scene_gt(py: Python<'_>, path: PathBuf) -> PyResult<Bound<'_, PyDict>> {
    let gt = bop::read_scene_gt(&path).map_err(to_py)?;
    let out = PyDict::new(py);
    for (id, poses) in gt {
        let list = PyList::empty(py);
        for p in poses {
            let d = PyDict::new(py);
            d.set_item("cam_R_m2c", np_mat3(py, &p.r_m2c)?)?;
            d.set_item("cam_t_m2c", np_vec3(py, &p.t_m2c))?;
            d.set_item("obj_id", p.obj_id)?;
            list.append(d)?;
        }
        out.set_item(id, list)?;
    }
    Ok(out)
}

#[pyfunction]
fn write_scene_gt(path: PathBuf, entries: &Bound<'_, PyDict>) -> PyResult<()> {
    let mut gt = BTreeMap::new();
    for (k, v) in entries.iter() {
        let id: u32 = k.extract()?;
        let mut poses = Vec::new();
        for (i, p) in v.try_iter()?.enumerate() {
            let p = p?;
            let d = p.cast::<PyDict>()?;
            let ctx = format!("scene_gt[{id}][{i}]");
            poses.push(GtPose {
                r_m2c: mat3(&item(d, "cam_R_m2c", &ctx)?, &format!("{ctx}.cam_R_m2c"))?,
                t_m2c: vec3(&item(d, "cam_t_m2c", &ctx)?, &format!("{ctx}.cam_t_m2c"))?,
                obj_id: item(d, "obj_id", &ctx)?.extract()?,
            });
        }
        gt.insert(id, poses);
    }
    bop::write_scene_gt(&path, &gt).map_err(to_py)
}

fn gt_info_dict<'py>(py: Python<'py>, e: &GtInfo) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    d.set_item("bbox_obj", e.bbox_obj.to_vec())?;
    d.set_item("bbox_visib", e.bbox_visib.to_vec())?;
    d.set_item("px_count_all", e.px_count_all)?;
    d.set_item("px_count_valid", e.px_count_valid)?;
    d.set_item("px_count_visib", e.px_count_visib)?;
    d.set_item("visib_fract", e.visib_fract)?;
    Ok(d)
}

#[pyfunction]
fn read_scene_gt_info(py: Python<'_>, path: PathBuf) -> PyResult<Bound<'_, PyDict>> {
    let info = bop::read_scene_gt_info(&path).map_err(to_py)?;
    let out = PyDict::new(py);
    for (id, entries) in info {
        let list = PyList::empty(py);
        for e in &entries {
            list.append(gt_info_dict(py, e)?)?;
        }
        out.set_item(id, list)?;
    }
    Ok(out)
}

#[pyfunction]
fn write_scene_gt_info(path: PathBuf, entries: &Bound<'_, PyDict>) -> PyResult<()> {
    let mut info = BTreeMap::new();
    for (k, v) in entries.iter() {
        let id: u32 = k.extract()?;
        let mut list = Vec::new();
        for (i, e) in v.try_iter()?.enumerate() {
            let e = e?;
            let d = e.cast::<PyDict>()?;
            let ctx = format!("scene_gt_info[{id}][{i}]");
            list.push(GtInfo {
                bbox_obj: item(d, "bbox_obj", &ctx)?.extract()?,
                bbox_visib: item(d, "bbox_visib", &ctx)?.extract()?,
                px_count_all: item(d, "px_count_all", &ctx)?.extract()?,
                px_count_valid: item(d, "px_count_valid", &ctx)?.extract()?,
                px_count_visib: item(d, "px_count_visib", &ctx)?.extract()?,
                visib_fract: item(d, "visib_fract", &ctx)?.extract()?,
            });
        }
        info.insert(id, list);
    }
    bop::write_scene_gt_info(&path, &info).map_err(to_py)
}

#[pyfunction]
fn read_models_info(py: Python<'_>, path: PathBuf) -> PyResult<Bound<'_, PyDict>> {
    let models = bop::read_models_info(&path).map_err(to_py)?;
    let out = PyDict::new(py);
    for (id, m) in models {
        let d = PyDict::new(py);
        d.set_item("diameter", m.diameter)?;
        for (i, ax) in ["x", "y", "z"].iter().enumerate() {
            d.set_item(format!("min_{ax}"), m.min[i])?;
            d.set_item(format!("size_{ax}"), m.size[i])?;
        }
        let disc = PyList::empty(py);
        for s in &m.symmetries_discrete {
            let rows: Vec<f64> = (0..4)
                .flat_map(|r| (0..4).map(move |c| s[(r, c)]))
                .collect();
            disc.append(PyArray1::from_vec(py, rows).reshape([4, 4])?)?;
        }
        d.set_item("symmetries_discrete", disc)?;
        let cont = PyList::empty(py);
        for s in &m.symmetries_continuous {
            let sd = PyDict::new(py);
            sd.set_item("axis", np_vec3(py, &s.axis))?;
            sd.set_item("offset", np_vec3(py, &s.offset))?;
            cont.append(sd)?;
        }
        d.set_item("symmetries_continuous", cont)?;
        out.set_item(id, d)?;
    }
    Ok(out)
}

#[pyfunction]
fn read_results_csv(py: Python<'_>, path: PathBuf) -> PyResult<Bound<'_, PyList>> {
    let rows = bop::read_results_csv(&path).map_err(to_py)?;
    let out = PyList::empty(py);
    for r in rows {
        let d = PyDict::new(py);
        d.set_item("scene_id", r.scene_id)?;
        d.set_item("im_id", r.im_id)?;
        d.set_item("obj_id", r.obj_id)?;
        d.set_item("score", r.score)?;
        d.set_item("R", np_mat3(py, &r.r)?)?;
        d.set_item("t", np_vec3(py, &r.t))?;
        d.set_item("time", r.time)?;
        out.append(d)?;
    }
    Ok(out)
}

#[pyfunction]
fn write_results_csv(path: PathBuf, rows: &Bound<'_, PyAny>) -> PyResult<()> {
    let mut out = Vec::new();
    for (i, row) in rows.try_iter()?.enumerate() {
        let row = row?;
        let d = row.cast::<PyDict>()?;
        let ctx = format!("row {i}");
        out.push(ResultRow {
            scene_id: item(d, "scene_id", &ctx)?.extract()?,
            im_id: item(d, "im_id", &ctx)?.extract()?,
            obj_id: item(d, "obj_id", &ctx)?.extract()?,
            score: item(d, "score", &ctx)?.extract()?,
            r: mat3(&item(d, "R", &ctx)?, &format!("{ctx}.R"))?,
            t: vec3(&item(d, "t", &ctx)?, &format!("{ctx}.t"))?,
            time: item(d, "time", &ctx)?.extract()?,
        });
    }
    bop::write_results_csv(&path, &out).map_err(to_py)
}

// ------------------------------------------------------------------------------------------
// Images

fn plane_to_np<'py, T: numpy::Element + Copy>(
    py: Python<'py>,
    p: Plane<T>,
) -> PyResult<Bound<'py, PyAny>> {
    let (h, w) = (p.height, p.width);
    Ok(PyArray1::from_vec(py, p.data).reshape([h, w])?.into_any())
}

fn np_to_plane<T: numpy::Element + Copy>(arr: PyReadonlyArrayDyn<'_, T>) -> PyResult<Plane<T>> {
    let shape = arr.shape().to_vec();
    if shape.len() != 2 {
        return Err(PyValueError::new_err(format!(
            "image: expected a 2-D array, got shape {shape:?}"
        )));
    }
    let data = arr.as_array().iter().copied().collect();
    Plane::new(shape[1], shape[0], data).map_err(to_py)
}

#[pyfunction]
fn read_png_u8(py: Python<'_>, path: PathBuf) -> PyResult<Bound<'_, PyAny>> {
    plane_to_np(py, images::read_png_u8(&path).map_err(to_py)?)
}

#[pyfunction]
fn read_png_u16(py: Python<'_>, path: PathBuf) -> PyResult<Bound<'_, PyAny>> {
    plane_to_np(py, images::read_png_u16(&path).map_err(to_py)?)
}

#[pyfunction]
fn read_exr(py: Python<'_>, path: PathBuf) -> PyResult<Bound<'_, PyAny>> {
    plane_to_np(py, images::read_exr_f32(&path).map_err(to_py)?)
}

#[pyfunction]
fn write_png_u8(path: PathBuf, image: PyReadonlyArrayDyn<'_, u8>) -> PyResult<()> {
    images::write_png_u8(&path, &np_to_plane(image)?).map_err(to_py)
}

#[pyfunction]
fn write_png_u16(path: PathBuf, image: PyReadonlyArrayDyn<'_, u16>) -> PyResult<()> {
    images::write_png_u16(&path, &np_to_plane(image)?).map_err(to_py)
}

#[pyfunction]
fn write_exr(path: PathBuf, image: PyReadonlyArrayDyn<'_, f32>) -> PyResult<()> {
    images::write_exr_f32(&path, &np_to_plane(image)?).map_err(to_py)
}

// ------------------------------------------------------------------------------------------
// Scenes

/// Reads and cross-checks a whole scene folder (JSON files, every depth map and mask).
/// Returns {"im_ids", "width", "height", "n_gt"}.
#[pyfunction]
fn check_scene(py: Python<'_>, scene_dir: PathBuf) -> PyResult<Bound<'_, PyDict>> {
    let s = scene::load_scene(&scene_dir).map_err(to_py)?;
    let (w, h) = s.check_images().map_err(to_py)?;
    let d = PyDict::new(py);
    d.set_item("im_ids", s.cameras.keys().copied().collect::<Vec<u32>>())?;
    d.set_item("width", w)?;
    d.set_item("height", h)?;
    d.set_item("n_gt", s.gt.values().map(|v| v.len()).sum::<usize>())?;
    Ok(d)
}

/// Sensor depth of one image in mm (depth/ PNG times the image's depth_scale).
#[pyfunction]
fn scene_depth_mm(py: Python<'_>, scene_dir: PathBuf, im_id: u32) -> PyResult<Bound<'_, PyAny>> {
    let s = scene::load_scene(&scene_dir).map_err(to_py)?;
    plane_to_np(py, s.depth_mm(im_id).map_err(to_py)?)
}

/// Z-buffer rasterisation: `instances` is a sequence of (vertices (N, 3) in the camera frame, mm,
/// faces (M, 3)). Returns {"depth": (H, W) float32 planar z (0 = nothing), "index": (H, W) int32
/// instance seen (-1 = background)} and, with amodal=True, "amodal": (n, H, W) bool masks of each
/// instance alone.
#[pyfunction]
#[pyo3(signature = (instances, K, width, height, amodal=false))]
#[allow(non_snake_case)]
fn rasterize<'py>(
    py: Python<'py>,
    instances: &Bound<'py, PyAny>,
    K: &Bound<'py, PyAny>,
    width: usize,
    height: usize,
    amodal: bool,
) -> PyResult<Bound<'py, PyDict>> {
    let k = mat3(K, "K")?;
    let mut verts: Vec<Vec<[f64; 3]>> = Vec::new();
    let mut faces: Vec<Vec<[usize; 3]>> = Vec::new();
    for (n, item) in instances.try_iter()?.enumerate() {
        let item = item?;
        let v = item.get_item(0)?;
        let f = item.get_item(1)?;
        let (vv, ff) = mesh_arrays(&v, &f, &format!("instances[{n}]"))?;
        verts.push(vv);
        faces.push(ff);
    }
    let inst: Vec<raster::Instance> = verts
        .iter()
        .zip(&faces)
        .map(|(v, f)| raster::Instance {
            vertices: v,
            faces: f,
        })
        .collect();
    let (r, masks) = raster::rasterize(&k, &inst, width, height, amodal).map_err(to_py)?;
    let d = PyDict::new(py);
    d.set_item(
        "depth",
        PyArray1::from_vec(py, r.depth).reshape([height, width])?,
    )?;
    d.set_item(
        "index",
        PyArray1::from_vec(py, r.index).reshape([height, width])?,
    )?;
    if amodal {
        let n = masks.len();
        let flat: Vec<bool> = masks.into_iter().flatten().collect();
        d.set_item(
            "amodal",
            PyArray1::from_vec(py, flat).reshape([n, height, width])?,
        )?;
    }
    Ok(d)
}

#[pymodule]
fn rust_core(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("BopFormatError", m.py().get_type::<BopFormatError>())?;
    m.add_function(wrap_pyfunction!(read_camera, m)?)?;
    m.add_function(wrap_pyfunction!(write_camera, m)?)?;
    m.add_function(wrap_pyfunction!(read_scene_camera, m)?)?;
    m.add_function(wrap_pyfunction!(write_scene_camera, m)?)?;
    m.add_function(wrap_pyfunction!(read_scene_gt, m)?)?;
    m.add_function(wrap_pyfunction!(write_scene_gt, m)?)?;
    m.add_function(wrap_pyfunction!(read_scene_gt_info, m)?)?;
    m.add_function(wrap_pyfunction!(write_scene_gt_info, m)?)?;
    m.add_function(wrap_pyfunction!(read_models_info, m)?)?;
    m.add_function(wrap_pyfunction!(read_results_csv, m)?)?;
    m.add_function(wrap_pyfunction!(write_results_csv, m)?)?;
    m.add_function(wrap_pyfunction!(read_png_u8, m)?)?;
    m.add_function(wrap_pyfunction!(read_png_u16, m)?)?;
    m.add_function(wrap_pyfunction!(read_exr, m)?)?;
    m.add_function(wrap_pyfunction!(write_png_u8, m)?)?;
    m.add_function(wrap_pyfunction!(write_png_u16, m)?)?;
    m.add_function(wrap_pyfunction!(write_exr, m)?)?;
    m.add_function(wrap_pyfunction!(check_scene, m)?)?;
    m.add_function(wrap_pyfunction!(scene_depth_mm, m)?)?;
    m.add_function(wrap_pyfunction!(rasterize, m)?)?;
    crate::py_algo::register(m)?;
    Ok(())
}
