//! RANSAC over keypoint candidates: the pose minimising Σ_k U_k(R·o_k + t) subject to rigidity.
//!
//! Each iteration picks 3 different keypoints, one candidate each with probability
//! ∝ exp(−U/T) (T = `temperature`, 1 in the paper), fits R, t by Kabsch (no scale) from the model
//! keypoints o_k, and scores the pose by Σ_k U_k(R·o_k + t) over all K keypoints. Iteration i
//! draws from its own generator seeded by (seed, i), so the parallel result is identical for a
//! seed whatever the thread count. The best poses are de-duplicated in pose space (modulo the
//! object's symmetries), refined by a local optimisation (mean of the candidates near each
//! predicted keypoint, weighted Kabsch, kept only while Σ U decreases), and the `top_k`
//! distinct ones returned, best first.

use crate::error::{CoreError, Result};
use crate::geom::kabsch::rigid_fit;
use crate::geom::transform::{rotation_distance, Pose, Rng};
use crate::pose::fusion::{Field, VoteAcc, WorldCandidate};
use nalgebra::Vector3;
use rayon::prelude::*;

#[derive(Debug, Clone, PartialEq)]
pub struct RansacParams {
    pub iterations: usize,
    pub seed: u64,
    /// Number of distinct poses returned.
    pub top_k: usize,
    /// Sampling temperature T in exp(−U/T).
    pub temperature: f64,
    /// A sample is skipped when a pairwise distance of its 3 candidates differs from the model's
    /// by more than this (mm): it cannot be a rigid placement, so Kabsch and scoring are wasted.
    pub rigidity_tol: f64,
    /// Candidates within this distance (mm) of a predicted keypoint are its inliers in the
    /// local optimisation.
    pub inlier_radius: f64,
    pub lo_iterations: usize,
    /// Two poses closer than both thresholds (modulo a symmetry) are the same hypothesis.
    pub nms_rotation_deg: f64,
    pub nms_translation: f64,
    /// Per keypoint, sample only among the this many lowest-U candidates (0 = all).
    pub max_candidates: usize,
    /// Per keypoint, the local optimisation averages only the this many lowest-U candidates
    /// (0 = all): the most reliable votes, and a bounded cost per refinement.
    pub lo_max_candidates: usize,
}

impl Default for RansacParams {
    fn default() -> Self {
        RansacParams {
            iterations: 300,
            seed: 0,
            top_k: 5,
            temperature: 1.0,
            rigidity_tol: 5.0,
            inlier_radius: 3.0,
            lo_iterations: 5,
            nms_rotation_deg: 15.0,
            nms_translation: 10.0,
            max_candidates: 0,
            lo_max_candidates: 256,
        }
    }
}

impl RansacParams {
    pub fn validate(&self) -> Result<()> {
        let pos = crate::error::positive;
        pos(self.temperature, "temperature")?;
        pos(self.rigidity_tol, "rigidity_tol")?;
        pos(self.inlier_radius, "inlier_radius")?;
        if !(self.nms_rotation_deg >= 0.0 && self.nms_translation >= 0.0) {
            return Err(CoreError::input("nms", "thresholds must be >= 0"));
        }
        if self.iterations == 0 || self.top_k == 0 {
            return Err(CoreError::input(
                "iterations",
                "iterations and top_k must be > 0",
            ));
        }
        Ok(())
    }
}

/// A pose hypothesis (model to world).
#[derive(Debug, Clone, PartialEq)]
pub struct Hypothesis {
    pub pose: Pose,
    /// Σ_k U_k(R·o_k + t).
    pub score: f64,
    /// (1/K)·Σ_k U_k/n_k, see [`Field::pose_uncertainty`].
    pub uncertainty: f64,
    /// Candidates within `inlier_radius` of their predicted keypoint.
    pub inliers: usize,
}

/// Whether two poses are the same up to one of the symmetries (model-frame transforms S with
/// model ≡ S·model, identity included or not).
pub fn same_pose(a: &Pose, b: &Pose, syms: &[Pose], max_rot_rad: f64, max_trans: f64) -> bool {
    let close =
        |b: &Pose| rotation_distance(&a.r, &b.r) <= max_rot_rad && (a.t - b.t).norm() <= max_trans;
    close(b) || syms.iter().any(|s| close(&b.compose(s)))
}

/// Model keypoints with inliers, the inlier means, their counts (as weights), and the total.
type Consensus = (Vec<Vector3<f64>>, Vec<Vector3<f64>>, Vec<f64>, usize);

struct PerKp {
    pts: Vec<Vector3<f64>>,
    cdf: Vec<f64>,
}

impl PerKp {
    fn sample(&self, rng: &mut Rng) -> Option<&Vector3<f64>> {
        let total = *self.cdf.last()?;
        let r = rng.uniform() * total;
        let i = self
            .cdf
            .partition_point(|&c| c <= r)
            .min(self.pts.len() - 1);
        self.pts.get(i)
    }
}

/// `cands`: the object's world candidates; `cand_u[i]`: U of candidate i (as [`Field::eval`]).
/// Returns up to `top_k` distinct hypotheses, best first; empty when fewer than 3 keypoints
/// have candidates or no sample gave a rigid, non-degenerate fit ("no pose", not an error).
pub fn ransac(
    field: &Field<'_>,
    cands: &[WorldCandidate],
    cand_u: &[f64],
    model_kps: &[Vector3<f64>],
    syms: &[Pose],
    p: &RansacParams,
) -> Result<Vec<Hypothesis>> {
    check_inputs(model_kps, p)?;
    let k = model_kps.len();
    if cand_u.len() != cands.len() {
        return Err(CoreError::input(
            "cand_u",
            "one uncertainty per candidate required",
        ));
    }
    if let Some(c) = cands.iter().find(|c| c.kp >= k) {
        return Err(CoreError::input(
            "kp_index",
            format!("keypoint {} but {k} model keypoints", c.kp),
        ));
    }
    // One pass to bucket the candidates by keypoint (not one scan per keypoint).
    let mut bp: Vec<Vec<Vector3<f64>>> = vec![Vec::new(); k];
    let mut bu: Vec<Vec<f64>> = vec![Vec::new(); k];
    for (c, &u) in cands.iter().zip(cand_u) {
        bp[c.kp].push(c.p);
        bu[c.kp].push(u);
    }
    let buckets: Vec<(&[Vector3<f64>], &[f64])> = bp
        .iter()
        .zip(&bu)
        .map(|(p, u)| (p.as_slice(), u.as_slice()))
        .collect();
    ransac_core(field, &buckets, model_kps, syms, p)
}

fn check_inputs(model_kps: &[Vector3<f64>], p: &RansacParams) -> Result<()> {
    p.validate()?;
    if model_kps.len() < 3 {
        return Err(CoreError::input(
            "model_keypoints",
            "need at least 3 model keypoints",
        ));
    }
    crate::geom::transform::check_finite(model_kps, "model_keypoints")?;
    rigid_fit(model_kps, model_kps, None)
        .map_err(|_| CoreError::input("model_keypoints", "model keypoints are coincident"))?;
    Ok(())
}

/// f64 → u64 with the order of `f64::total_cmp`.
#[inline]
fn total_key(v: f64) -> u64 {
    let b = v.to_bits() as i64;
    ((b ^ ((((b >> 63) as u64) >> 1) as i64)) as u64) ^ (1 << 63)
}

/// [`ransac`] from the candidates already bucketed by keypoint: `buckets[k]` = (points, U) of
/// keypoint k's candidates, in candidate order (ties in U keep that order).
pub fn ransac_buckets(
    field: &Field<'_>,
    buckets: &[(&[Vector3<f64>], &[f64])],
    model_kps: &[Vector3<f64>],
    syms: &[Pose],
    p: &RansacParams,
) -> Result<Vec<Hypothesis>> {
    check_inputs(model_kps, p)?;
    if buckets.len() != model_kps.len() {
        return Err(CoreError::input(
            "kp_index",
            "one candidate bucket per model keypoint required",
        ));
    }
    if let Some((pts, u)) = buckets.iter().find(|(pts, u)| pts.len() != u.len()) {
        return Err(CoreError::input(
            "cand_u",
            format!("{} uncertainties for {} candidates", u.len(), pts.len()),
        ));
    }
    ransac_core(field, buckets, model_kps, syms, p)
}

/// Puts the `n` smallest entries first, in order; the rest follow in an unspecified but
/// deterministic order.
fn sort_head(idx: &mut [(u64, u32)], n: usize) {
    if n == 0 {
        return;
    }
    if n < idx.len() {
        idx.select_nth_unstable(n - 1);
    }
    let n = n.min(idx.len());
    idx[..n].sort_unstable();
}

fn ransac_core(
    field: &Field<'_>,
    buckets: &[(&[Vector3<f64>], &[f64])],
    model_kps: &[Vector3<f64>],
    syms: &[Pose],
    p: &RansacParams,
) -> Result<Vec<Hypothesis>> {
    let k = model_kps.len();
    // Per keypoint, in parallel (see `prepare_keypoint`).
    let prepared: Vec<(PerKp, Vec<Vector3<f64>>)> = buckets
        .par_iter()
        .map(|&(pts, us)| prepare_keypoint(pts, us, p))
        .collect();
    let (per, all_pts): (Vec<PerKp>, Vec<Vec<Vector3<f64>>>) = prepared.into_iter().unzip();
    let avail: Vec<usize> = (0..k).filter(|&kp| !per[kp].pts.is_empty()).collect();
    if avail.len() < 3 {
        return Ok(Vec::new());
    }
    let samples: Vec<(usize, Pose)> = (0..p.iterations)
        .into_par_iter()
        .filter_map(|it| draw_sample(it, &avail, &per, model_kps, p))
        .collect();
    let raw = score_samples(field, &samples, model_kps);
    let rot = p.nms_rotation_deg.to_radians();
    let mut kept: Vec<Pose> = Vec::new();
    for (_, _, pose) in &raw {
        if kept.len() >= p.top_k {
            break;
        }
        if !kept
            .iter()
            .any(|k| same_pose(k, pose, syms, rot, p.nms_translation))
        {
            kept.push(*pose);
        }
    }
    let mut refined: Vec<Hypothesis> = kept
        .par_iter()
        .map(|pose| local_optimisation(field, pose, model_kps, &all_pts, p))
        .collect();
    refined.sort_by(|a, b| a.score.total_cmp(&b.score));
    let mut out: Vec<Hypothesis> = Vec::new();
    for h in refined {
        if !out
            .iter()
            .any(|o| same_pose(&o.pose, &h.pose, syms, rot, p.nms_translation))
        {
            out.push(h);
        }
    }
    Ok(out)
}

/// One keypoint's candidates with finite U, the lowest ones sorted by U (ties by candidate order)
/// as far as the truncations need them, with the cumulative sampling weights, and the candidates
/// the local optimisation uses. Only that head is sorted: the sampling weights do not depend on
/// the order of the rest, which `select_nth_unstable` leaves deterministic for the same input.
fn prepare_keypoint(
    pts: &[Vector3<f64>],
    us: &[f64],
    p: &RansacParams,
) -> (PerKp, Vec<Vector3<f64>>) {
    let mut idx: Vec<(u64, u32)> = us
        .iter()
        .enumerate()
        .filter(|(_, u)| u.is_finite())
        .map(|(i, &u)| (total_key(u), i as u32))
        .collect();
    let n_lo = if p.lo_max_candidates == 0 {
        idx.len()
    } else {
        p.lo_max_candidates.min(idx.len())
    };
    let n_head = if p.max_candidates > 0 {
        p.max_candidates.max(n_lo)
    } else {
        n_lo
    };
    sort_head(&mut idx, n_head);
    let lo_pts = idx[..n_lo].iter().map(|&(_, i)| pts[i as usize]).collect();
    if p.max_candidates > 0 {
        idx.truncate(p.max_candidates);
    }
    let umin = idx.first().map_or(0.0, |&(_, i)| us[i as usize]);
    let mut acc = 0.0;
    let cdf = idx
        .iter()
        .map(|&(_, i)| {
            acc += (-(us[i as usize] - umin) / p.temperature).exp();
            acc
        })
        .collect();
    let per = PerKp {
        pts: idx.iter().map(|&(_, i)| pts[i as usize]).collect(),
        cdf,
    };
    (per, lo_pts)
}

/// Iteration `it`'s sample: 3 different available keypoints, one candidate each, fitted by
/// Kabsch; None when a candidate is missing, the triple is not rigid or the fit degenerate.
fn draw_sample(
    it: usize,
    avail: &[usize],
    per: &[PerKp],
    model_kps: &[Vector3<f64>],
    p: &RansacParams,
) -> Option<(usize, Pose)> {
    let mut rng = Rng::stream(p.seed, it as u64);
    let n = avail.len();
    let a = rng.below(n);
    let mut b = rng.below(n - 1);
    if b >= a {
        b += 1;
    }
    let mut c = rng.below(n - 2);
    for lo in [a.min(b), a.max(b)] {
        if c >= lo {
            c += 1;
        }
    }
    let ks = [avail[a], avail[b], avail[c]];
    let mut q = [Vector3::zeros(); 3];
    for (j, &kp) in ks.iter().enumerate() {
        q[j] = *per[kp].sample(&mut rng)?;
    }
    let o = [model_kps[ks[0]], model_kps[ks[1]], model_kps[ks[2]]];
    for (i, j) in [(0, 1), (0, 2), (1, 2)] {
        if ((q[i] - q[j]).norm() - (o[i] - o[j]).norm()).abs() > p.rigidity_tol {
            return None;
        }
    }
    let pose = rigid_fit(&o, &q, None).ok()?;
    Some((it, pose))
}

/// Σ_k U_k of every sample with its iteration and pose, best first (ties by iteration). Scored
/// per keypoint and view over all samples at once (one heatmap in cache at a time); the same
/// arithmetic, in the same order, as [`Field::pose_uncertainty`].
fn score_samples(
    field: &Field<'_>,
    samples: &[(usize, Pose)],
    model_kps: &[Vector3<f64>],
) -> Vec<(f64, usize, Pose)> {
    let per_kp: Vec<Vec<f64>> = (0..model_kps.len())
        .into_par_iter()
        .map(|kp| {
            let pts: Vec<Vector3<f64>> = samples
                .iter()
                .map(|(_, pose)| pose.apply(&model_kps[kp]))
                .collect();
            let mut acc = vec![VoteAcc::default(); pts.len()];
            for t in 0..field.num_terms() {
                field.accumulate_term(t, kp, &pts, &mut acc);
            }
            acc.iter().map(|a| a.finish(None).0).collect()
        })
        .collect();
    let mut raw: Vec<(f64, usize, Pose)> = samples
        .iter()
        .enumerate()
        .map(|(i, &(it, pose))| {
            let s = per_kp.iter().fold(0.0, |s, u| s + u[i]);
            (s, it, pose)
        })
        .collect();
    raw.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
    raw
}

/// The candidates within `inlier_radius` of each keypoint `pose` predicts: their means, counts
/// and total (see [`Consensus`]).
fn inliers_of(
    pose: &Pose,
    model_kps: &[Vector3<f64>],
    all_pts: &[Vec<Vector3<f64>>],
    r2: f64,
) -> Consensus {
    let (mut src, mut dst, mut w, mut total) = (Vec::new(), Vec::new(), Vec::new(), 0);
    for kp in 0..model_kps.len() {
        let pred = pose.apply(&model_kps[kp]);
        let (mut s, mut n) = (Vector3::zeros(), 0usize);
        for c in &all_pts[kp] {
            if (c - pred).norm_squared() <= r2 {
                s += c;
                n += 1;
            }
        }
        if n > 0 {
            src.push(model_kps[kp]);
            dst.push(s / n as f64);
            w.push(n as f64);
            total += n;
        }
    }
    (src, dst, w, total)
}

/// A kept sample refined by weighted Kabsch on its inlier means, then scored. A step is accepted
/// while the consensus does not shrink. U itself is not the criterion: bilinear heatmaps have
/// their maxima at cell centres, so U is quantised at the cell size and would stop the
/// refinement short of the candidates' precision.
fn local_optimisation(
    field: &Field<'_>,
    pose: &Pose,
    model_kps: &[Vector3<f64>],
    all_pts: &[Vec<Vector3<f64>>],
    p: &RansacParams,
) -> Hypothesis {
    let r2 = p.inlier_radius * p.inlier_radius;
    let mut best = *pose;
    let mut cur = inliers_of(&best, model_kps, all_pts, r2);
    for _ in 0..p.lo_iterations {
        let Ok(next) = rigid_fit(&cur.0, &cur.1, Some(&cur.2)) else {
            break;
        };
        let nxt = inliers_of(&next, model_kps, all_pts, r2);
        if nxt.3 < cur.3 {
            break;
        }
        let moved = (next.t - best.t).norm() + rotation_distance(&next.r, &best.r);
        best = next;
        cur = nxt;
        if moved < 1e-9 {
            break;
        }
    }
    let best_n = cur.3;
    let kw: Vec<Vector3<f64>> = model_kps.iter().map(|o| best.apply(o)).collect();
    let (score, uncertainty) = field.pose_uncertainty(&kw);
    Hypothesis {
        pose: best,
        score,
        uncertainty,
        inliers: best_n,
    }
}
