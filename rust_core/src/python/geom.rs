//! Bindings of the geometry: rasterisation, projection, depth back-projection and Kabsch.

use super::convert::{
    err, f64_array, mat3, mesh_arrays, np_mat3, np_points, np_vec3, pts, shaped, to_py, vec1, vec3,
};
use crate::geom::camera::{depth_to_world, Camera};
use crate::geom::raster;
use crate::geom::transform::Pose;
use numpy::{PyArray1, PyArrayMethods};
use pyo3::prelude::*;
use pyo3::types::PyDict;

/// Z-buffer rasterisation: `instances` is a sequence of (vertices (N, 3) in the camera frame, mm,
/// faces (M, 3)). Returns {"depth": (H, W) float32 planar z (0 = nothing), "index": (H, W) int32
/// instance seen (-1 = background)} and, with amodal=True, "amodal": (n, H, W) bool masks of each
/// instance alone.
#[pyfunction]
#[pyo3(signature = (instances, K, width, height, amodal=false))]
#[allow(non_snake_case)]
pub(super) fn rasterize<'py>(
    py: Python<'py>,
    instances: &Bound<'py, PyAny>,
    K: &Bound<'py, PyAny>,
    width: usize,
    height: usize,
    amodal: bool,
) -> PyResult<Bound<'py, PyDict>> {
    super::guard::guarded("rasterize", || {
        let k = mat3(K, "K")?;
        let mut verts: Vec<Vec<[f64; 3]>> = Vec::new();
        let mut faces: Vec<Vec<[usize; 3]>> = Vec::new();
        for (n, item) in instances.try_iter()?.enumerate() {
            let name = format!("instances[{n}]");
            let (v, f) = super::convert::pair(&item?, &name)?;
            let (vv, ff) = mesh_arrays(&v, &f, &name)?;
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
    })
}
/// Pixel coordinates (N, 2) of world points; rows of points behind a camera are NaN.
#[pyfunction]
#[pyo3(signature = (points, K, R_w2c, t_w2c))]
#[allow(non_snake_case)]
pub(super) fn project_points<'py>(
    py: Python<'py>,
    points: &Bound<'py, PyAny>,
    K: &Bound<'py, PyAny>,
    R_w2c: &Bound<'py, PyAny>,
    t_w2c: &Bound<'py, PyAny>,
) -> PyResult<Bound<'py, PyAny>> {
    super::guard::guarded("project_points", || {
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
    })
}

/// Masked depth (H, W) → world points. Returns {"points": (N, 3), "pixels": (N,) flat index}.
#[pyfunction]
#[pyo3(signature = (depth, K, R_w2c, t_w2c, mask=None, depth_scale=1.0, min_depth=0.0, max_depth=f64::INFINITY))]
#[allow(non_snake_case, clippy::too_many_arguments)]
pub(super) fn depth_to_cloud<'py>(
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
    super::guard::guarded("depth_to_cloud", || {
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
    })
}

/// Rigid transform (R (3,3), t (3,)) minimising Σ w‖R·src + t − dst‖².
#[pyfunction]
#[pyo3(signature = (src, dst, weights=None))]
pub(super) fn kabsch<'py>(
    py: Python<'py>,
    src: &Bound<'py, PyAny>,
    dst: &Bound<'py, PyAny>,
    weights: Option<&Bound<'py, PyAny>>,
) -> PyResult<(Bound<'py, PyAny>, Bound<'py, PyAny>)> {
    super::guard::guarded("kabsch", || {
        let s = pts(src, "src")?;
        let d = pts(dst, "dst")?;
        let w = weights
            .filter(|w| !w.is_none())
            .map(|w| vec1(w, "weights"))
            .transpose()?;
        let p = crate::geom::kabsch::kabsch(&s, &d, w.as_deref()).map_err(to_py)?;
        Ok((np_mat3(py, &p.r)?, np_vec3(py, &p.t)))
    })
}
