//! Multi-view fusion: keypoint candidates of every view moved to the world frame and the keypoint
//! uncertainty `U_k(p) = Σ_i −ln(max(h_{i,k}(π_i(p)), ε))` evaluated over an object's views
//! (grouping the detections into objects is [`crate::pose::associate`]'s).
//!
//! Heatmap crops: a detection's K heatmaps (h × w cells) cover an image crop given by
//! [`CropBox`] `(x0, y0, sx, sy)`: `(x0, y0)` is the top-left image pixel of the crop and
//! `(sx, sy)` the image pixels per heatmap cell. With pixel centres at integer coordinates (OpenCV),
//! the centre of cell `(a, b)` is the image point
//! `u = x0 + (a + 0.5)·sx − 0.5`, `v = y0 + (b + 0.5)·sy − 0.5`
//! (the convention of `cv2.resize` / `align_corners=False`), hence
//! `a = (u + 0.5 − x0)/sx − 0.5`. Lookup is bilinear between cell centres; a point inside the
//! crop but within half a cell of its border takes the border cells' value; a point outside the
//! crop (or behind the camera) gets probability ε.

use crate::error::{CoreError, Result};
use crate::geom::camera::Camera;
use nalgebra::Vector3;
use std::borrow::Cow;

/// Image-to-heatmap mapping of a detection crop (see the module docs).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CropBox {
    pub x0: f64,
    pub y0: f64,
    pub sx: f64,
    pub sy: f64,
}

/// The K keypoint probability maps of one detection, row-major `[k][row][col]`. The data is
/// owned or borrowed (the Python binding reads a float32 numpy array in place).
#[derive(Debug, Clone, PartialEq)]
pub struct Heatmaps<'a> {
    pub k: usize,
    pub h: usize,
    pub w: usize,
    pub data: Cow<'a, [f32]>,
    pub crop: CropBox,
}

impl<'a> Heatmaps<'a> {
    pub fn new(
        k: usize,
        h: usize,
        w: usize,
        data: impl Into<Cow<'a, [f32]>>,
        crop: CropBox,
    ) -> Result<Self> {
        let data = data.into();
        if k == 0 || h == 0 || w == 0 {
            return Err(CoreError::input(
                "heatmaps",
                "shape (K, h, w) must be non-empty",
            ));
        }
        if data.len() != k * h * w {
            return Err(CoreError::input(
                "heatmaps",
                "data length does not match (K, h, w)",
            ));
        }
        // Branch-free per chunk so that it vectorises (heatmaps are the bulk of the input).
        if data
            .chunks(256)
            .any(|c| c.iter().fold(false, |acc, v| acc | v.is_nan()))
        {
            return Err(CoreError::input("heatmaps", "NaN probability"));
        }
        let c = crop;
        if !(c.x0.is_finite()
            && c.y0.is_finite()
            && c.sx > 0.0
            && c.sy > 0.0
            && c.sx.is_finite()
            && c.sy.is_finite())
        {
            return Err(CoreError::input(
                "crop",
                "crop must be finite with positive scales",
            ));
        }
        Ok(Heatmaps {
            k,
            h,
            w,
            data,
            crop,
        })
    }

    /// Bilinear probability of keypoint `k` at image pixel (u, v); `None` outside the crop.
    #[inline]
    pub fn sample(&self, k: usize, u: f64, v: f64) -> Option<f64> {
        let a = (u + 0.5 - self.crop.x0) / self.crop.sx - 0.5;
        let b = (v + 0.5 - self.crop.y0) / self.crop.sy - 0.5;
        self.sample_cell(k, a, b)
    }

    /// Bilinear probability at heatmap cell coordinates (a, b) (cell centres at integers).
    #[inline]
    pub fn sample_cell(&self, k: usize, a: f64, b: f64) -> Option<f64> {
        if k >= self.k {
            return None;
        }
        let (wf, hf) = (self.w as f64, self.h as f64);
        if !(a >= -0.5 && a <= wf - 0.5 && b >= -0.5 && b <= hf - 0.5) {
            return None;
        }
        let a = a.clamp(0.0, wf - 1.0);
        let b = b.clamp(0.0, hf - 1.0);
        let (a0, b0) = (a as usize, b as usize);
        let (a1, b1) = ((a0 + 1).min(self.w - 1), (b0 + 1).min(self.h - 1));
        let (fa, fb) = (a - a0 as f64, b - b0 as f64);
        let base = k * self.h * self.w;
        let row0 = &self.data[base + b0 * self.w..base + (b0 + 1) * self.w];
        let row1 = &self.data[base + b1 * self.w..base + (b1 + 1) * self.w];
        let top = row0[a0] as f64 * (1.0 - fa) + row0[a1] as f64 * fa;
        let bot = row1[a0] as f64 * (1.0 - fa) + row1[a1] as f64 * fa;
        Some(top * (1.0 - fb) + bot * fb)
    }

    /// The projective map world point → heatmap cell coordinates through `cam`:
    /// `diag(1/sx, 1/sy, 1)·[offsets]·K·[R|t]` as a 3×4 matrix (rows).
    fn cell_projection(&self, cam: &Camera) -> [[f64; 4]; 3] {
        let (isx, isy) = (1.0 / self.crop.sx, 1.0 / self.crop.sy);
        let (ox, oy) = (
            (0.5 - self.crop.x0) * isx - 0.5,
            (0.5 - self.crop.y0) * isy - 0.5,
        );
        let k = cam.k;
        let (r, t) = (cam.w2c.r, cam.w2c.t);
        let mut kp = [[0.0; 4]; 3];
        for i in 0..3 {
            for j in 0..3 {
                kp[i][j] = (0..3).map(|m| k[(i, m)] * r[(m, j)]).sum();
            }
            kp[i][3] = (0..3).map(|m| k[(i, m)] * t[m]).sum();
        }
        let mut out = [[0.0; 4]; 3];
        for j in 0..4 {
            out[0][j] = isx * kp[0][j] + ox * kp[2][j];
            out[1][j] = isy * kp[1][j] + oy * kp[2][j];
            out[2][j] = kp[2][j];
        }
        out
    }
}

/// One keypoint vote: keypoint index, its 3D position in the camera frame, the flat index
/// (`row·width + col`) of the pixel that cast it and that pixel's measured 3D point (camera frame).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Candidate {
    pub kp: usize,
    pub p: Vector3<f64>,
    pub pixel: u32,
    pub src: Vector3<f64>,
}

/// A detection of one object in one view.
#[derive(Debug, Clone, PartialEq)]
pub struct Detection<'a> {
    pub view: usize,
    pub heatmaps: Heatmaps<'a>,
    pub candidates: Vec<Candidate>,
}

/// A candidate moved into the world frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WorldCandidate {
    pub det: usize,
    pub kp: usize,
    pub p: Vector3<f64>,
    pub pixel: u32,
    pub src: Vector3<f64>,
}

/// Checks detections against the cameras (view in range, one K for all, keypoint indices below
/// K, finite candidates), naming the first offending detection and candidate.
pub fn check_detections(cams: &[Camera], dets: &[Detection<'_>]) -> Result<()> {
    let k = dets.first().map(|d| d.heatmaps.k);
    for (i, d) in dets.iter().enumerate() {
        if d.view >= cams.len() {
            return Err(CoreError::input(
                format!("detections[{i}].view"),
                format!("view {} but {} cameras", d.view, cams.len()),
            ));
        }
        if Some(d.heatmaps.k) != k {
            return Err(CoreError::input(
                format!("detections[{i}].heatmaps"),
                "all detections need the same K",
            ));
        }
        // Fast pass first; the slow one below only runs to name the offending candidate.
        let ok = d.candidates.iter().fold(true, |ok, c| {
            ok & (c.kp < d.heatmaps.k) & c.p.iter().chain(c.src.iter()).all(|v| v.is_finite())
        });
        if ok {
            continue;
        }
        for (j, c) in d.candidates.iter().enumerate() {
            if c.kp >= d.heatmaps.k {
                return Err(CoreError::input(
                    format!("detections[{i}].kp_index"),
                    format!(
                        "candidate {j} has keypoint {} but K = {}",
                        c.kp, d.heatmaps.k
                    ),
                ));
            }
            if !(c.p.iter().chain(c.src.iter()).all(|v| v.is_finite())) {
                return Err(CoreError::input(
                    format!("detections[{i}].candidates"),
                    format!("candidate {j} is not finite"),
                ));
            }
        }
    }
    Ok(())
}
/// Checks detections against the cameras ([`check_detections`]) and moves every candidate to the
/// world frame. Returns, per detection, its world candidates. All detections must have the same K.
pub fn to_world(cams: &[Camera], dets: &[Detection]) -> Result<Vec<Vec<WorldCandidate>>> {
    check_detections(cams, dets)?;
    Ok(dets
        .iter()
        .enumerate()
        .map(|(i, d)| {
            let cam = &cams[d.view];
            d.candidates
                .iter()
                .map(|c| WorldCandidate {
                    det: i,
                    kp: c.kp,
                    p: cam.to_world(&c.p),
                    pixel: c.pixel,
                    src: cam.to_world(&c.src),
                })
                .collect()
        })
        .collect())
}
/// Which views contribute to an object's uncertainty.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ViewMode {
    /// Only the object's own detections (one heatmap per view where it was detected). A view that
    /// missed the object adds nothing, so U stays a clean sum over evidence for this object; a
    /// point outside a detection's crop gets −ln ε from that view. Default.
    Detected,
    /// Every view whose image contains the point: the maximum over that view's detection
    /// heatmaps (−ln ε if none covers the point). More evidence and tolerant of association
    /// misses, but a view where the object is occluded or undetected penalises it with −ln ε, a
    /// neighbouring instance's heatmap can lend support, and the number of terms varies with the
    /// point (near image borders fewer views count), which biases U towards such points.
    AllViews,
}

impl std::str::FromStr for ViewMode {
    type Err = CoreError;
    fn from_str(s: &str) -> Result<Self> {
        match s.to_ascii_lowercase().as_str() {
            "detected" => Ok(ViewMode::Detected),
            "all" | "all_views" | "allviews" => Ok(ViewMode::AllViews),
            _ => Err(CoreError::input(
                "views",
                format!("unknown view mode '{s}' (detected | all)"),
            )),
        }
    }
}

/// One view's contribution to U: its camera and, per heatmap, the world → cell map.
struct Term<'a> {
    cam: usize,
    maps: Vec<([[f64; 4]; 3], &'a Heatmaps<'a>)>,
}

/// Running state of one vote's U in [`Field::accumulate_term`].
#[derive(Debug, Clone, Copy)]
pub struct VoteAcc {
    pub prod: f64,
    pub log_acc: f64,
    pub n: u32,
}

impl Default for VoteAcc {
    fn default() -> Self {
        VoteAcc {
            prod: 1.0,
            log_acc: 0.0,
            n: 0,
        }
    }
}

impl VoteAcc {
    /// (U, n) as [`Field::eval`] (scale `None`) or [`Field::eval_sampled`] returns them.
    #[inline]
    pub fn finish(&self, scale: Option<f64>) -> (f64, usize) {
        let u = -(self.log_acc + self.prod.ln());
        match scale {
            None => (u, self.n as usize),
            Some(s) => (u * s, (self.n as f64 * s).round() as usize),
        }
    }
}

/// The uncertainty field of one object: which (camera, heatmaps) pairs enter U.
pub struct Field<'a> {
    cams: &'a [Camera],
    terms: Vec<Term<'a>>,
    mode: ViewMode,
    neg_log_eps: f64,
    eps: f64,
}

impl<'a> Field<'a> {
    /// `group`: the object's detection indices.
    pub fn new(
        cams: &'a [Camera],
        dets: &'a [Detection<'a>],
        group: &[usize],
        mode: ViewMode,
        eps: f64,
    ) -> Result<Self> {
        if !(eps > 0.0 && eps < 1.0) {
            return Err(CoreError::input("eps", "must be in (0, 1)"));
        }
        let mut terms = Vec::new();
        let term = |v: usize, hms: Vec<&'a Heatmaps<'a>>| Term {
            cam: v,
            maps: hms
                .into_iter()
                .map(|h| (h.cell_projection(&cams[v]), h))
                .collect(),
        };
        match mode {
            ViewMode::Detected => {
                for &d in group {
                    let det = dets
                        .get(d)
                        .ok_or_else(|| CoreError::input("group", format!("no detection {d}")))?;
                    if det.view >= cams.len() {
                        return Err(CoreError::input(
                            "detections.view",
                            format!("view {} out of range", det.view),
                        ));
                    }
                    terms.push(term(det.view, vec![&det.heatmaps]));
                }
            }
            ViewMode::AllViews => {
                if let Some(d) = dets.iter().position(|d| d.view >= cams.len()) {
                    return Err(CoreError::input(
                        format!("detections[{d}].view"),
                        "view out of range",
                    ));
                }
                for v in 0..cams.len() {
                    let hms = dets
                        .iter()
                        .filter(|d| d.view == v)
                        .map(|d| &d.heatmaps)
                        .collect();
                    terms.push(term(v, hms));
                }
            }
        }
        Ok(Field {
            cams,
            terms,
            mode,
            neg_log_eps: -eps.ln(),
            eps,
        })
    }

    /// `(U_k(p), number of views that contributed)`.
    ///
    /// The per-view probabilities (each ≥ ε) are multiplied and a single logarithm taken: the
    /// same sum of −ln terms, at one `ln` per point instead of one per view. With ε = 1e-4 the
    /// product stays above 1e-300 for up to 75 views; beyond, the product is renormalised.
    #[inline]
    pub fn eval(&self, k: usize, p: &Vector3<f64>) -> (f64, usize) {
        let mut prod = 1.0f64;
        let mut log_acc = 0.0f64;
        let mut n = 0;
        for term in &self.terms {
            if self.mode == ViewMode::AllViews && !self.cams[term.cam].sees(p) {
                continue;
            }
            n += 1;
            let prob = self.term_prob(term, k, p);
            prod *= if prob > self.eps { prob } else { self.eps };
            if prod < 1e-280 {
                log_acc += prod.ln();
                prod = 1.0;
            }
        }
        (-(log_acc + prod.ln()), n)
    }

    /// Number of view terms (detections in `Detected` mode, cameras in `AllViews` mode).
    pub fn num_terms(&self) -> usize {
        self.terms.len()
    }

    /// Index of the term a detection contributes to (its position in the group, or its view).
    pub fn term_of(&self, det_view: usize, group_pos: usize) -> usize {
        match self.mode {
            ViewMode::Detected => group_pos,
            ViewMode::AllViews => det_view,
        }
    }

    /// U_k(p) estimated from at most `max_terms` views: the term `own` (the vote's own view)
    /// and evenly spaced others, scaled to the full number of terms. Returns (U, n) like
    /// [`Field::eval`] with n the full count. Scoring every vote in every view costs
    /// votes × views, which grows with the square of the number of views; this keeps it linear.
    pub fn eval_sampled(
        &self,
        k: usize,
        p: &Vector3<f64>,
        own: usize,
        max_terms: usize,
    ) -> (f64, usize) {
        let t = self.terms.len();
        if max_terms == 0 || t <= max_terms {
            return self.eval(k, p);
        }
        let mut prod = 1.0f64;
        let mut log_acc = 0.0f64;
        let mut n = 0;
        for j in 0..max_terms {
            let term = &self.terms[(own + j * t / max_terms) % t];
            if self.mode == ViewMode::AllViews && !self.cams[term.cam].sees(p) {
                continue;
            }
            n += 1;
            prod *= self.term_prob(term, k, p).max(self.eps);
            if prod < 1e-280 {
                log_acc += prod.ln();
                prod = 1.0;
            }
        }
        let u = -(log_acc + prod.ln());
        let scale = t as f64 / max_terms as f64;
        (u * scale, (n as f64 * scale).round() as usize)
    }

    /// The terms [`Field::eval_sampled`] scores a vote of term `own` on, in its order, and the
    /// scale it applies to (U, n) (`None`: all terms, unscaled, as [`Field::eval`]).
    pub fn sampled_terms(&self, own: usize, max_terms: usize) -> (Vec<usize>, Option<f64>) {
        let t = self.terms.len();
        if max_terms == 0 || t <= max_terms {
            ((0..t).collect(), None)
        } else {
            (
                (0..max_terms)
                    .map(|j| (own + j * t / max_terms) % t)
                    .collect(),
                Some(t as f64 / max_terms as f64),
            )
        }
    }

    /// One step of [`Field::eval`]'s loop for many points of keypoint `k` at once: multiplies
    /// each point's running product by its probability (≥ ε) in term `term` and counts the view.
    /// Going term by term over a batch keeps one heatmap in cache, and gives bit-identical
    /// results to `eval` / `eval_sampled` when the terms come in [`Field::sampled_terms`] order.
    pub fn accumulate_term(
        &self,
        term: usize,
        k: usize,
        pts: &[Vector3<f64>],
        acc: &mut [VoteAcc],
    ) {
        let Some(t) = self.terms.get(term) else {
            return;
        };
        let all = self.mode == ViewMode::AllViews;
        if let ([(m, h)], false) = (t.maps.as_slice(), all) {
            if k < h.k {
                self.accumulate_one(m, h, k, pts, acc);
                return;
            }
        }
        let cam = &self.cams[t.cam];
        for (p, a) in pts.iter().zip(acc.iter_mut()) {
            if all && !cam.sees(p) {
                continue;
            }
            a.n += 1;
            let prob = self.term_prob(t, k, p);
            a.prod *= if prob > self.eps { prob } else { self.eps };
            if a.prod < 1e-280 {
                a.log_acc += a.prod.ln();
                a.prod = 1.0;
            }
        }
    }

    /// [`Field::accumulate_term`] for a term with a single heatmap (`Detected` mode): the same
    /// arithmetic as `term_prob` + `sample_cell`, without branches on the data (a vote outside
    /// the crop or behind the camera is a select, not a mispredicted jump).
    fn accumulate_one(
        &self,
        m: &[[f64; 4]; 3],
        h: &Heatmaps<'_>,
        k: usize,
        pts: &[Vector3<f64>],
        acc: &mut [VoteAcc],
    ) {
        let (w, hh) = (h.w, h.h);
        let plane = &h.data[k * hh * w..(k + 1) * hh * w];
        let (wf, hf) = (w as f64, hh as f64);
        let (wm, hm) = (wf - 1.0, hf - 1.0);
        let eps = self.eps;
        // Two passes per block: the projections first (no memory access but the points, so the
        // compiler can keep it in registers), then the four gathers and the bilinear blend.
        const B: usize = 64;
        let mut cell = [0usize; B];
        let mut step = [(0usize, 0usize); B];
        let mut frac = [(0.0f64, 0.0f64); B];
        let mut inside = [false; B];
        for (pb, ab) in pts.chunks(B).zip(acc.chunks_mut(B)) {
            for (i, p) in pb.iter().enumerate() {
                let z = m[2][0] * p.x + m[2][1] * p.y + m[2][2] * p.z + m[2][3];
                let iz = 1.0 / z;
                let ca = (m[0][0] * p.x + m[0][1] * p.y + m[0][2] * p.z + m[0][3]) * iz;
                let cb = (m[1][0] * p.x + m[1][1] * p.y + m[1][2] * p.z + m[1][3]) * iz;
                inside[i] =
                    z > 1e-9 && ca >= -0.5 && ca <= wf - 0.5 && cb >= -0.5 && cb <= hf - 0.5;
                let ca = ca.clamp(0.0, wm);
                let cb = cb.clamp(0.0, hm);
                // NaN (z = 0) clamps to NaN and casts to 0: a valid cell, masked by `inside`.
                let (a0, b0) = ((ca as usize).min(w - 1), (cb as usize).min(hh - 1));
                cell[i] = b0 * w + a0;
                step[i] = (usize::from(a0 + 1 < w), if b0 + 1 < hh { w } else { 0 });
                frac[i] = (ca - a0 as f64, cb - b0 as f64);
            }
            for (i, a) in ab.iter_mut().enumerate() {
                let (c, (da, db), (fa, fb)) = (cell[i], step[i], frac[i]);
                let top = plane[c] as f64 * (1.0 - fa) + plane[c + da] as f64 * fa;
                let bot = plane[c + db] as f64 * (1.0 - fa) + plane[c + db + da] as f64 * fa;
                let v = top * (1.0 - fb) + bot * fb;
                a.n += 1;
                a.prod *= if inside[i] && v > eps { v } else { eps };
                if a.prod < 1e-280 {
                    a.log_acc += a.prod.ln();
                    a.prod = 1.0;
                }
            }
        }
    }

    #[inline]
    fn term_prob(&self, term: &Term<'_>, k: usize, p: &Vector3<f64>) -> f64 {
        let mut prob = 0.0f64;
        for (m, h) in &term.maps {
            let z = m[2][0] * p.x + m[2][1] * p.y + m[2][2] * p.z + m[2][3];
            if z <= 1e-9 {
                continue;
            }
            let iz = 1.0 / z;
            let a = (m[0][0] * p.x + m[0][1] * p.y + m[0][2] * p.z + m[0][3]) * iz;
            let b = (m[1][0] * p.x + m[1][1] * p.y + m[1][2] * p.z + m[1][3]) * iz;
            if let Some(v) = h.sample_cell(k, a, b) {
                prob = prob.max(v);
            }
        }
        prob
    }

    /// Σ_k U_k(pose·o_k) over all model keypoints, and the normalised uncertainty
    /// (1/K)·Σ_k U_k/n_k (mean −ln probability per keypoint and view, comparable across objects
    /// seen in different numbers of views; a keypoint no view sees counts −ln ε).
    pub fn pose_uncertainty(&self, kps_world: &[Vector3<f64>]) -> (f64, f64) {
        let mut sum = 0.0;
        let mut norm = 0.0;
        for (k, p) in kps_world.iter().enumerate() {
            let (u, n) = self.eval(k, p);
            sum += u;
            norm += if n > 0 {
                u / n as f64
            } else {
                self.neg_log_eps
            };
        }
        let kn = kps_world.len().max(1) as f64;
        (sum, norm / kn)
    }

    pub fn neg_log_eps(&self) -> f64 {
        self.neg_log_eps
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geom::transform::Pose;
    use nalgebra::Matrix3;

    fn cam() -> Camera {
        let k = Matrix3::new(500.0, 0.0, 320.0, 0.0, 500.0, 240.0, 0.0, 0.0, 1.0);
        Camera::new(k, Pose::identity(), Some((640, 480))).unwrap()
    }

    #[test]
    fn crop_mapping_puts_cell_centres_where_documented() {
        // Cell (a=2, b=1) of a crop at (100, 50) with 4 px per cell has its centre at
        // u = 100 + 2.5·4 − 0.5 = 109.5, v = 50 + 1.5·4 − 0.5 = 55.5.
        let mut data = vec![0.0f32; 3 * 5];
        data[5 + 2] = 1.0;
        let hm = Heatmaps::new(
            1,
            3,
            5,
            data,
            CropBox {
                x0: 100.0,
                y0: 50.0,
                sx: 4.0,
                sy: 4.0,
            },
        )
        .unwrap();
        assert!((hm.sample(0, 109.5, 55.5).unwrap() - 1.0).abs() < 1e-12);
        // Half a cell to the right: halfway to the next (zero) cell.
        assert!((hm.sample(0, 111.5, 55.5).unwrap() - 0.5).abs() < 1e-12);
        // The crop spans image x in [99.5, 119.5): outside is None, the border clamps.
        assert!(hm.sample(0, 99.0, 55.5).is_none());
        assert!(hm.sample(0, 99.6, 55.5).is_some());
        assert!(hm.sample(0, 120.0, 55.5).is_none());
        assert!(hm.sample(1, 109.5, 55.5).is_none());
    }

    #[test]
    fn heatmap_validation_rejects_bad_shapes_and_nan() {
        let c = CropBox {
            x0: 0.0,
            y0: 0.0,
            sx: 1.0,
            sy: 1.0,
        };
        assert!(Heatmaps::new(1, 2, 2, vec![0.0; 3], c).is_err());
        assert!(Heatmaps::new(0, 2, 2, vec![], c).is_err());
        assert!(Heatmaps::new(1, 1, 1, vec![f32::NAN], c).is_err());
        assert!(Heatmaps::new(1, 1, 1, vec![0.5], CropBox { sx: 0.0, ..c }).is_err());
    }

    #[test]
    fn uncertainty_is_minus_log_probability_summed_over_views() {
        let cams = vec![cam(), cam()];
        let crop = CropBox {
            x0: 0.0,
            y0: 0.0,
            sx: 1.0,
            sy: 1.0,
        };
        let det = |view, val: f32| Detection {
            view,
            heatmaps: Heatmaps::new(1, 480, 640, vec![val; 640 * 480], crop).unwrap(),
            candidates: vec![],
        };
        let dets = vec![det(0, 0.5), det(1, 0.25)];
        let f = Field::new(&cams, &dets, &[0, 1], ViewMode::Detected, 1e-4).unwrap();
        let (u, n) = f.eval(0, &Vector3::new(0.0, 0.0, 500.0));
        assert_eq!(n, 2);
        assert!((u - (-(0.5f64).ln() - (0.25f64).ln())).abs() < 1e-6);
        // Behind the camera: ε in every view.
        let (u2, _) = f.eval(0, &Vector3::new(0.0, 0.0, -500.0));
        assert!((u2 - 2.0 * -(1e-4f64).ln()).abs() < 1e-9);
        // All-views mode skips views that cannot see the point.
        let fa = Field::new(&cams, &dets[..1], &[0], ViewMode::AllViews, 1e-4).unwrap();
        assert_eq!(fa.eval(0, &Vector3::new(0.0, 0.0, -500.0)).1, 0);
        // A view that sees the point but has no detection counts −ln ε there.
        let (u3, n3) = fa.eval(0, &Vector3::new(0.0, 0.0, 500.0));
        assert_eq!(n3, 2);
        assert!((u3 - (-(0.5f64).ln() - (1e-4f64).ln())).abs() < 1e-6);
    }
}
