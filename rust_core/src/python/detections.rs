//! Detections from Python: heatmaps read in place from their numpy arrays, candidates parsed.

use super::convert::{all_finite, err, f32_view, f64_array, f64_view, ints, key, pts};
use crate::pose::fusion::{Candidate, CropBox, Detection, Heatmaps};
use nalgebra::Vector3;
use numpy::{PyReadonlyArrayDyn, PyUntypedArrayMethods};
use pyo3::prelude::*;
use pyo3::types::PyDict;
use std::borrow::Cow;

/// A detection as read from Python: the heatmaps stay in their (float32, C-contiguous) numpy
/// array and are read in place, the candidates are parsed. [`as_detections`] borrows them.
pub(super) struct DetInput<'py> {
    view: usize,
    heatmaps: PyReadonlyArrayDyn<'py, f32>,
    shape: (usize, usize, usize),
    crop: CropBox,
    candidates: Vec<Candidate>,
}

pub(super) fn detection<'py>(obj: &Bound<'py, PyAny>, ctx: &str) -> PyResult<DetInput<'py>> {
    let d = obj
        .cast::<PyDict>()
        .map_err(|_| err(format!("{ctx}: expected a dict")))?;
    let view: usize = key(d, &["view"], ctx)?
        .extract()
        .map_err(|_| err(format!("{ctx}.view: expected an integer >= 0")))?;
    let (hm, hs) = heatmaps_of(d, ctx)?;
    let crop = crop_of(d, ctx)?;
    let k = hs[0];
    // Validation only (shape, NaN, crop); `as_detections` builds the borrowing value.
    Heatmaps::new(k, hs[1], hs[2], hm.as_slice()?, crop).map_err(|e| err(format!("{ctx}: {e}")))?;
    let candidates = candidates_of(d, ctx, k)?;
    Ok(DetInput {
        view,
        heatmaps: hm,
        shape: (k, hs[1], hs[2]),
        crop,
        candidates,
    })
}

/// The (K, h, w) float32 heatmaps, read in place, and their shape.
fn heatmaps_of<'py>(
    d: &Bound<'py, PyDict>,
    ctx: &str,
) -> PyResult<(PyReadonlyArrayDyn<'py, f32>, Vec<usize>)> {
    let hm = f32_view(&key(d, &["heatmaps"], ctx)?, &format!("{ctx}.heatmaps"))?;
    let hs = hm.shape().to_vec();
    if hs.len() != 3 {
        return Err(err(format!(
            "{ctx}.heatmaps: expected shape (K, h, w), got {hs:?}"
        )));
    }
    Ok((hm, hs))
}

fn crop_of(d: &Bound<'_, PyDict>, ctx: &str) -> PyResult<CropBox> {
    let (cd, cs) = f64_array(&key(d, &["crop"], ctx)?, &format!("{ctx}.crop"))?;
    if cd.len() != 4 {
        return Err(err(format!(
            "{ctx}.crop: expected (x0, y0, sx, sy), got shape {cs:?}"
        )));
    }
    Ok(CropBox {
        x0: cd[0],
        y0: cd[1],
        sx: cd[2],
        sy: cd[3],
    })
}

/// The candidates of a detection with `k` heatmaps, dense (P, K, 3) or flat (N, 3).
fn candidates_of(d: &Bound<'_, PyDict>, ctx: &str, k: usize) -> PyResult<Vec<Candidate>> {
    let cand = f64_view(&key(d, &["candidates"], ctx)?, &format!("{ctx}.candidates"))?;
    let ps = cand.shape().to_vec();
    let pd = cand.as_slice()?;
    let src = pts(&key(d, &["points"], ctx)?, &format!("{ctx}.points"))?;
    if !all_finite(pd) {
        return Err(err(format!("{ctx}.candidates: non-finite value")));
    }
    match ps.as_slice() {
        [p, kk, 3] => dense_candidates(d, ctx, k, (*p, *kk), pd, &src),
        [n, 3] => flat_candidates(d, ctx, k, *n, pd, &src),
        [0] => Ok(Vec::new()),
        _ => Err(err(format!(
            "{ctx}.candidates: expected (N, 3) or (P, K, 3), got {ps:?}"
        ))),
    }
}

/// Dense: one row per source pixel, K candidates each; `shape` is (P, K) of the candidates.
fn dense_candidates(
    d: &Bound<'_, PyDict>,
    ctx: &str,
    k: usize,
    (p, kk): (usize, usize),
    pd: &[f64],
    src: &[Vector3<f64>],
) -> PyResult<Vec<Candidate>> {
    if kk != k {
        return Err(err(format!(
            "{ctx}.candidates: {kk} keypoints per pixel but {k} heatmaps"
        )));
    }
    if src.len() != p {
        return Err(err(format!(
            "{ctx}.points: {} rows but {p} candidate rows",
            src.len()
        )));
    }
    let pixels = match d.get_item("pixels")? {
        Some(v) => ints(&v, &format!("{ctx}.pixels"), u32::MAX as f64)?,
        None => (0..p).collect(),
    };
    if pixels.len() != p {
        return Err(err(format!(
            "{ctx}.pixels: {} values but {p} candidate rows",
            pixels.len()
        )));
    }
    let mut candidates = Vec::new();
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
    Ok(candidates)
}

/// Flat: one row per candidate with its keypoint index, pixel and source point.
fn flat_candidates(
    d: &Bound<'_, PyDict>,
    ctx: &str,
    k: usize,
    n: usize,
    pd: &[f64],
    src: &[Vector3<f64>],
) -> PyResult<Vec<Candidate>> {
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
    if kps.len() != n || pixels.len() != n || src.len() != n {
        return Err(err(format!(
            "{ctx}: candidates, kp_index, pixels and points need {n} rows each"
        )));
    }
    let mut candidates = Vec::new();
    candidates.reserve_exact(n);
    for i in 0..n {
        candidates.push(Candidate {
            kp: kps[i],
            p: Vector3::new(pd[3 * i], pd[3 * i + 1], pd[3 * i + 2]),
            pixel: pixels[i] as u32,
            src: src[i],
        });
    }
    Ok(candidates)
}

pub(super) fn detections<'py>(obj: &Bound<'py, PyAny>) -> PyResult<Vec<DetInput<'py>>> {
    let mut out = Vec::new();
    for (i, d) in obj.try_iter()?.enumerate() {
        out.push(detection(&d?, &format!("detections[{i}]"))?);
    }
    Ok(out)
}

/// The detections, their heatmaps borrowed from the numpy arrays (validated in `detection`).
/// The candidates are moved out of `inputs`, which must not be used again for them.
pub(super) fn as_detections<'a>(inputs: &'a mut [DetInput<'_>]) -> PyResult<Vec<Detection<'a>>> {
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

pub(super) fn group_of(obj: &Bound<'_, PyAny>, n: usize) -> PyResult<Vec<usize>> {
    ints(obj, "group", n as f64)
}
