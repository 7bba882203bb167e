//! The whole per-scene method: association → uncertainty → RANSAC → filtered ICP → confidence.

use crate::error::{CoreError, Result};
use crate::geom::camera::Camera;
use crate::geom::transform::{check_finite, Pose};
use crate::pose::associate::{associate_centres, detection_centres, Group};
use crate::pose::fusion::{
    check_detections, Candidate, Detection, Field, ViewMode, VoteAcc, WorldCandidate,
};
use crate::pose::icp::{icp_stats, IcpParams, IcpResult, IcpRun, ModelIndex};
use crate::pose::labels::{align, keypoint_permutations, relabel};
use crate::pose::ransac::{ransac_buckets, Hypothesis, RansacParams};
use crate::pose::score::{confidence, ScoreWeights};
use nalgebra::Vector3;
use rayon::prelude::*;

#[derive(Debug, Clone, PartialEq)]
pub struct PipelineParams {
    /// Association radius (mm) for centre keypoints across views.
    pub assoc_radius: f64,
    pub views: ViewMode,
    /// Probability floor ε in −ln(max(h, ε)).
    pub eps: f64,
    pub ransac: RansacParams,
    pub icp: IcpParams,
    /// Keep this fraction of the object cloud, the points with the lowest vote uncertainty.
    pub cloud_keep_fraction: f64,
    /// ... and only points whose vote uncertainty (mean per-view −ln probability) is below this.
    pub cloud_max_uncertainty: f64,
    /// Refine only the best this many RANSAC hypotheses with ICP (0 = all `top_k`).
    pub icp_hypotheses: usize,
    /// Every ICP start first runs this many iterations; only the `icp_finalists` most confident
    /// then go on to ICP's limit (0 = every start runs to the limit).
    pub icp_first_iterations: usize,
    pub icp_finalists: usize,
    /// Score each vote on at most this many views (0 = all), see [`Field::eval_sampled`].
    /// Hypotheses are always scored on all views.
    pub max_uncertainty_views: usize,
    pub weights: ScoreWeights,
    /// Model-frame transforms of the part's near-symmetries (e.g. a 180° turn that looks alike from
    /// the cameras): ICP also starts from each refined hypothesis composed with each of them, and
    /// the confidence picks among all. Empty = off.
    pub twins: Vec<Pose>,
}

impl Default for PipelineParams {
    fn default() -> Self {
        PipelineParams {
            assoc_radius: 10.0,
            views: ViewMode::Detected,
            eps: 1e-4,
            // 1000 rather than RANSAC's own 300: more objects found at little cost (docs/method.md).
            ransac: RansacParams {
                iterations: 1000,
                ..RansacParams::default()
            },
            icp: IcpParams {
                max_corr_dist: 10.0,
                max_points: 1000,
                coarse_points: 250,
                ..IcpParams::default()
            },
            cloud_keep_fraction: 0.7,
            cloud_max_uncertainty: f64::INFINITY,
            // all of top_k: the best two alone lost 6 of the nozzle's 160 parts (docs/method.md 7.5)
            icp_hypotheses: 0,
            // off: 15 then the best 4 saved 5% of a scene but lost nozzle parts (docs/method.md 7.5)
            icp_first_iterations: 0,
            icp_finalists: 4,
            max_uncertainty_views: 8,
            weights: ScoreWeights::default(),
            twins: Vec::new(),
        }
    }
}

/// An object's point cloud: one point per (detection, source pixel), world frame, with the mean
/// normalised uncertainty (U/n over the views) of the votes that pixel cast.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct ObjectCloud {
    pub points: Vec<Vector3<f64>>,
    pub uncertainty: Vec<f64>,
}

/// Builds the object cloud from candidates and their per-view-normalised uncertainties.
pub fn object_cloud(cands: &[WorldCandidate], u_norm: &[f64]) -> ObjectCloud {
    let mut idx: Vec<usize> = (0..cands.len()).collect();
    idx.sort_by_key(|&i| (cands[i].det, cands[i].pixel));
    let mut out = ObjectCloud::default();
    let mut i = 0;
    while i < idx.len() {
        let key = (cands[idx[i]].det, cands[idx[i]].pixel);
        let (mut s, mut n) = (0.0, 0usize);
        let src = cands[idx[i]].src;
        while i < idx.len() && (cands[idx[i]].det, cands[idx[i]].pixel) == key {
            s += u_norm[idx[i]];
            n += 1;
            i += 1;
        }
        out.points.push(src);
        out.uncertainty.push(s / n as f64);
    }
    out
}

/// The reliable part of a cloud: the `keep_fraction` lowest-uncertainty points, and only those
/// at or below `max_uncertainty`.
pub fn filter_cloud(
    cloud: &ObjectCloud,
    keep_fraction: f64,
    max_uncertainty: f64,
) -> Result<Vec<Vector3<f64>>> {
    if !(keep_fraction > 0.0 && keep_fraction <= 1.0) {
        return Err(CoreError::input("cloud_keep_fraction", "must be in (0, 1]"));
    }
    if max_uncertainty.is_nan() {
        return Err(CoreError::input("cloud_max_uncertainty", "NaN"));
    }
    let n = cloud.points.len();
    if n == 0 {
        return Ok(Vec::new());
    }
    let mut idx: Vec<usize> = (0..n).collect();
    idx.sort_by(|&a, &b| {
        cloud.uncertainty[a]
            .total_cmp(&cloud.uncertainty[b])
            .then(a.cmp(&b))
    });
    let keep = ((n as f64 * keep_fraction).ceil() as usize).clamp(1, n);
    let mut sel: Vec<usize> = idx
        .into_iter()
        .take(keep)
        .filter(|&i| cloud.uncertainty[i] <= max_uncertainty)
        .collect();
    // Original order: a stride subsample in ICP then spreads over all views.
    sel.sort_unstable();
    Ok(sel.into_iter().map(|i| cloud.points[i]).collect())
}

/// The final estimate for one object.
#[derive(Debug, Clone, PartialEq)]
pub struct ObjectEstimate {
    pub detections: Vec<usize>,
    pub centre: Option<Vector3<f64>>,
    /// Model-to-world pose: of each refined hypothesis, its ICP result (and its RANSAC pose
    /// when ICP did not succeed), the one with the highest confidence.
    pub pose: Pose,
    pub confidence: f64,
    /// Normalised keypoint uncertainty at `pose`.
    pub uncertainty: f64,
    /// ICP terms at `pose` (inlier RMSE, inlier fraction) and ICP's own report.
    pub rmse: f64,
    pub inlier_fraction: f64,
    pub icp: Option<IcpResult>,
    /// Index into `hypotheses` of the one that gave `pose`.
    pub chosen: usize,
    pub hypotheses: Vec<Hypothesis>,
    /// Points of the object cloud before / after filtering.
    pub cloud_points: usize,
    pub cloud_filtered: usize,
}

/// Candidate uncertainties U and U/n (per view) of an object, in parallel. `group` maps each
/// candidate's detection to its view term; with more than `max_views` terms each vote is scored
/// on `max_views` of them ([`Field::eval_sampled`]), 0 = all.
pub fn candidate_uncertainty(
    field: &Field<'_>,
    dets: &[Detection],
    group: &[usize],
    cands: &[WorldCandidate],
    max_views: usize,
) -> (Vec<f64>, Vec<f64>) {
    let nle = field.neg_log_eps();
    let own = |det: usize| {
        let pos = group.iter().position(|&d| d == det).unwrap_or(0);
        field.term_of(dets.get(det).map_or(0, |d| d.view), pos)
    };
    let owns: Vec<usize> = group.iter().map(|&d| own(d)).collect();
    let both: Vec<(f64, f64)> = cands
        .par_iter()
        .with_min_len(256)
        .map(|c| {
            let o = group
                .iter()
                .position(|&d| d == c.det)
                .map_or(0, |i| owns[i]);
            let (u, n) = field.eval_sampled(c.kp, &c.p, o, max_views);
            (u, if n > 0 { u / n as f64 } else { nle })
        })
        .collect();
    both.into_iter().unzip()
}

/// An object's votes laid out for the per-object stages: world points grouped by keypoint (in
/// candidate order within a keypoint, i.e. the order of the group's candidates flattened), each
/// keypoint's range split by detection, and each vote's source pixel.
struct ObjectVotes {
    /// World points, keypoint-major.
    p: Vec<Vector3<f64>>,
    /// `kp_start[k]..kp_start[k + 1]`: the votes of keypoint k.
    kp_start: Vec<usize>,
    /// `seg[k * group_len + pos]`: the range of keypoint k's votes cast by the group's detection
    /// `pos`.
    seg: Vec<(usize, usize)>,
    /// Per candidate in flattened order: its index in `p`, and its source id.
    soa_of: Vec<u32>,
    src_of: Vec<u32>,
    /// Per source (detection, pixel) in (group position, pixel) order: its measured world point.
    src_pts: Vec<Vector3<f64>>,
}

impl ObjectVotes {
    fn new(cams: &[Camera], dets: &[Detection<'_>], group: &[usize], k: usize) -> Self {
        let gl = group.len();
        let (seg, kp_start, n) = Self::layout(dets, group, k);
        let mut cursor: Vec<usize> = seg.iter().map(|s| s.0).collect();
        let mut p = vec![Vector3::zeros(); n];
        let mut soa_of = Vec::with_capacity(n);
        let mut src_of = Vec::with_capacity(n);
        let mut src_pts = Vec::new();
        let mut runs: Vec<(u32, u32)> = Vec::new();
        let mut run_id: Vec<u32> = Vec::new();
        for (pos, &d) in group.iter().enumerate() {
            let cam = &cams[dets[d].view];
            let cs = &dets[d].candidates;
            for c in cs {
                let slot = &mut cursor[c.kp * gl + pos];
                p[*slot] = cam.to_world(&c.p);
                soa_of.push(*slot as u32);
                *slot += 1;
            }
            Self::push_sources(cam, cs, &mut runs, &mut run_id, &mut src_pts, &mut src_of);
        }
        ObjectVotes {
            p,
            kp_start,
            seg,
            soa_of,
            src_of,
            src_pts,
        }
    }

    /// The keypoint-major layout of the group's votes: `seg`, `kp_start` and the number of votes.
    fn layout(
        dets: &[Detection<'_>],
        group: &[usize],
        k: usize,
    ) -> (Vec<(usize, usize)>, Vec<usize>, usize) {
        let gl = group.len();
        let mut count = vec![0usize; k * gl];
        let mut n = 0;
        for (pos, &d) in group.iter().enumerate() {
            for c in &dets[d].candidates {
                count[c.kp * gl + pos] += 1;
            }
            n += dets[d].candidates.len();
        }
        let mut seg = Vec::with_capacity(k * gl);
        let mut kp_start = Vec::with_capacity(k + 1);
        let mut at = 0;
        for kp in 0..k {
            kp_start.push(at);
            for pos in 0..gl {
                seg.push((at, at + count[kp * gl + pos]));
                at += count[kp * gl + pos];
            }
        }
        kp_start.push(at);
        (seg, kp_start, n)
    }

    /// Appends one detection's sources to `src_pts` and each of its candidates' source id to
    /// `src_of`; `runs` and `run_id` are scratch reused across detections.
    fn push_sources(
        cam: &Camera,
        cs: &[Candidate],
        runs: &mut Vec<(u32, u32)>,
        run_id: &mut Vec<u32>,
        src_pts: &mut Vec<Vector3<f64>>,
        src_of: &mut Vec<u32>,
    ) {
        // Sources: runs of equal pixels (a dense detection's rows), sorted by (pixel, first
        // candidate), equal pixels merged; a source's point is its first candidate's.
        runs.clear();
        let mut run_of = Vec::with_capacity(cs.len());
        for (i, c) in cs.iter().enumerate() {
            if runs.last().is_none_or(|r| r.0 != c.pixel) {
                runs.push((c.pixel, i as u32));
            }
            run_of.push((runs.len() - 1) as u32);
        }
        let mut order: Vec<u32> = (0..runs.len() as u32).collect();
        order.sort_unstable_by_key(|&r| runs[r as usize]);
        run_id.clear();
        run_id.resize(runs.len(), 0);
        let mut last_pixel = None;
        for &r in &order {
            let (pixel, first) = runs[r as usize];
            if last_pixel != Some(pixel) {
                src_pts.push(cam.to_world(&cs[first as usize].src));
                last_pixel = Some(pixel);
            }
            run_id[r as usize] = (src_pts.len() - 1) as u32;
        }
        src_of.extend(run_of.iter().map(|&r| run_id[r as usize]));
    }

    /// (U, U/n) of every vote (keypoint-major), as [`candidate_uncertainty`] computes them:
    /// per keypoint and detection, the views one by one over all its votes (one heatmap in cache
    /// at a time), multiplied in `eval_sampled`'s order, so bit-identical to it.
    fn uncertainty(&self, field: &Field<'_>, owns: &[usize], max_views: usize) -> Vec<(f64, f64)> {
        let nle = field.neg_log_eps();
        let gl = owns.len();
        let terms: Vec<(Vec<usize>, Option<f64>)> = owns
            .iter()
            .map(|&o| field.sampled_terms(o, max_views))
            .collect();
        let mut out = vec![(0.0, 0.0); self.p.len()];
        if terms.iter().all(|(_, scale)| scale.is_none()) {
            // Every vote is scored on every term, in term order: per keypoint, term by term over
            // all its votes, so that one heatmap stays in cache while the votes stream past.
            let nt = field.num_terms();
            let mut rest: &mut [(f64, f64)] = &mut out;
            let mut jobs = Vec::with_capacity(self.kp_start.len());
            for (kp, w) in self.kp_start.windows(2).enumerate() {
                let (head, tail) = rest.split_at_mut(w[1] - w[0]);
                rest = tail;
                jobs.push((kp, &self.p[w[0]..w[1]], head));
            }
            jobs.into_par_iter().for_each(|(kp, pts, out)| {
                let mut acc = vec![VoteAcc::default(); pts.len()];
                for t in 0..nt {
                    field.accumulate_term(t, kp, pts, &mut acc);
                }
                for (o, a) in out.iter_mut().zip(&acc) {
                    let (u, n) = a.finish(None);
                    *o = (u, if n > 0 { u / n as f64 } else { nle });
                }
            });
            return out;
        }
        let mut rest: &mut [(f64, f64)] = &mut out;
        let mut jobs = Vec::with_capacity(self.seg.len());
        for (si, &(a, b)) in self.seg.iter().enumerate() {
            let (head, tail) = rest.split_at_mut(b - a);
            rest = tail;
            if a < b {
                jobs.push((si / gl, si % gl, &self.p[a..b], head));
            }
        }
        jobs.into_par_iter().for_each(|(kp, pos, pts, out)| {
            let mut acc = vec![VoteAcc::default(); pts.len()];
            let (ts, scale) = &terms[pos];
            for &t in ts {
                field.accumulate_term(t, kp, pts, &mut acc);
            }
            for (o, a) in out.iter_mut().zip(&acc) {
                let (u, n) = a.finish(*scale);
                *o = (u, if n > 0 { u / n as f64 } else { nle });
            }
        });
        out
    }

    /// [`object_cloud`] of these votes from their U/n (keypoint-major): the same points, order
    /// and sums.
    fn cloud(&self, u_norm: &[f64]) -> ObjectCloud {
        let mut sum = vec![0.0; self.src_pts.len()];
        let mut cnt = vec![0usize; self.src_pts.len()];
        for (&soa, &src) in self.soa_of.iter().zip(&self.src_of) {
            sum[src as usize] += u_norm[soa as usize];
            cnt[src as usize] += 1;
        }
        ObjectCloud {
            points: self.src_pts.clone(),
            uncertainty: sum.iter().zip(&cnt).map(|(s, &n)| s / n as f64).collect(),
        }
    }
}

/// Runs the method on one scene for one object type. Objects whose group yields no pose (too
/// few keypoints with candidates, no rigid sample) are left out of the result.
pub fn estimate_poses(
    cams: &[Camera],
    dets: &[Detection],
    model_kps: &[Vector3<f64>],
    model: &ModelIndex,
    syms: &[Pose],
    p: &PipelineParams,
) -> Result<Vec<ObjectEstimate>> {
    estimate_poses_grouped(cams, dets, None, model_kps, model, syms, p)
}

/// Detections the caller has already grouped as one object, e.g. crops made around an earlier
/// estimate's projection in every view: their single-view centres may lie further apart than any
/// association radius, yet they are one object.
#[derive(Debug, Clone, PartialEq)]
pub struct GivenGroup {
    /// Indices into the detections, at most one per view.
    pub detections: Vec<usize>,
    /// A pose (model → world) that ICP also starts from beside the RANSAC hypotheses, e.g. that
    /// earlier estimate; the confidence on this group's views chooses among all.
    pub start: Option<Pose>,
}

fn given_groups(
    cams: &[Camera],
    dets: &[Detection],
    groups: &[GivenGroup],
    radius: f64,
) -> Result<Vec<Group>> {
    let centres = detection_centres(cams, dets, radius);
    groups
        .iter()
        .map(|g| &g.detections)
        .enumerate()
        .map(|(gi, g)| {
            if g.is_empty() {
                return Err(CoreError::input(format!("groups[{gi}]"), "is empty"));
            }
            let mut views = Vec::with_capacity(g.len());
            let (mut sum, mut w) = (Vector3::zeros(), 0.0);
            for &d in g {
                if d >= dets.len() {
                    return Err(CoreError::input(
                        format!("groups[{gi}]"),
                        format!("detection {d} out of range ({} detections)", dets.len()),
                    ));
                }
                if views.contains(&dets[d].view) {
                    return Err(CoreError::input(
                        format!("groups[{gi}]"),
                        format!("two detections of view {}", dets[d].view),
                    ));
                }
                views.push(dets[d].view);
                if let (Some(c), n) = centres[d] {
                    sum += c * n as f64;
                    w += n as f64;
                }
            }
            Ok(Group {
                detections: g.clone(),
                centre: (w > 0.0).then(|| sum / w),
            })
        })
        .collect()
}

/// [`estimate_poses`], with the association replaced by `groups` when given (see
/// [`GivenGroup`]; detections in no group are not used). An estimate whose pose came from a
/// group's start has `chosen == hypotheses.len()`.
pub fn estimate_poses_grouped(
    cams: &[Camera],
    dets: &[Detection],
    groups: Option<&[GivenGroup]>,
    model_kps: &[Vector3<f64>],
    model: &ModelIndex,
    syms: &[Pose],
    p: &PipelineParams,
) -> Result<Vec<ObjectEstimate>> {
    check_inputs(cams, dets, model_kps, p)?;
    let (groups, given_starts): (Vec<Group>, Vec<Option<Pose>>) = match groups {
        Some(g) => (
            given_groups(cams, dets, g, p.assoc_radius)?,
            g.iter().map(|x| x.start).collect(),
        ),
        None => {
            let centres = detection_centres(cams, dets, p.assoc_radius);
            let a = associate_centres(dets, centres, p.assoc_radius)?;
            let n = a.len();
            (a, vec![None; n])
        }
    };
    // Symmetry-aware keypoints are permuted by the symmetries; 1e-3 of their spread absorbs rounding.
    let spread = model_kps.iter().map(|o| o.norm()).fold(0.0, f64::max);
    let scene = Scene {
        cams,
        dets,
        model_kps,
        model,
        syms,
        perms: keypoint_permutations(model_kps, syms, 1e-3 * spread.max(1e-9)),
        p,
    };
    let results: Vec<Result<Option<ObjectEstimate>>> = groups
        .par_iter()
        .zip(given_starts.par_iter())
        .map(|(g, given_start)| scene.estimate_object(g, given_start))
        .collect();
    let mut out = Vec::new();
    for r in results {
        if let Some(e) = r? {
            out.push(e);
        }
    }
    Ok(out)
}

fn check_inputs(
    cams: &[Camera],
    dets: &[Detection],
    model_kps: &[Vector3<f64>],
    p: &PipelineParams,
) -> Result<()> {
    if cams.is_empty() {
        return Err(CoreError::input("cameras", "no cameras"));
    }
    check_finite(model_kps, "model_keypoints")?;
    if let Some(d) = dets.iter().position(|d| d.heatmaps.k != model_kps.len()) {
        return Err(CoreError::input(
            format!("detections[{d}].heatmaps"),
            format!(
                "{} heatmaps but {} model keypoints",
                dets[d].heatmaps.k,
                model_kps.len()
            ),
        ));
    }
    p.ransac.validate()?;
    p.icp.validate()?;
    p.weights.validate()?;
    check_detections(cams, dets)?;
    if !(p.assoc_radius > 0.0 && p.assoc_radius.is_finite()) {
        return Err(CoreError::input(
            "assoc_radius",
            "must be a finite number > 0",
        ));
    }
    Ok(())
}

/// What every object of one scene is estimated against.
struct Scene<'a> {
    cams: &'a [Camera],
    dets: &'a [Detection<'a>],
    model_kps: &'a [Vector3<f64>],
    model: &'a ModelIndex,
    syms: &'a [Pose],
    /// The keypoint permutations the symmetries induce ([`keypoint_permutations`]), identity first.
    perms: Vec<Vec<usize>>,
    p: &'a PipelineParams,
}

impl Scene<'_> {
    /// One object, its detections' keypoint labels first aligned up to the part's symmetries
    /// ([`crate::pose::labels`]).
    fn estimate_object(
        &self,
        g: &Group,
        given_start: &Option<Pose>,
    ) -> Result<Option<ObjectEstimate>> {
        let choice = align(self.cams, self.dets, &g.detections, &self.perms);
        if choice.iter().all(|&c| c == 0) {
            return self.estimate_aligned(g, given_start);
        }
        let mut local: Vec<Detection<'_>> = g
            .detections
            .iter()
            .zip(&choice)
            .map(|(&d, &c)| relabel(&self.dets[d], &self.perms[c]))
            .collect();
        if self.p.views == ViewMode::AllViews {
            let others = (0..self.dets.len()).filter(|d| !g.detections.contains(d));
            local.extend(others.map(|d| self.dets[d].clone()));
        }
        let aligned = Scene {
            dets: &local,
            perms: Vec::new(),
            ..*self
        };
        let lg = Group {
            detections: (0..g.detections.len()).collect(),
            centre: g.centre,
        };
        let est = aligned.estimate_aligned(&lg, given_start)?;
        Ok(est.map(|mut e| {
            e.detections = g.detections.clone();
            e
        }))
    }

    /// One object: RANSAC on its candidates, ICP from the best hypotheses (and the given start),
    /// the most confident result kept; None when there is no hypothesis and no start.
    fn estimate_aligned(
        &self,
        g: &Group,
        given_start: &Option<Pose>,
    ) -> Result<Option<ObjectEstimate>> {
        let (cams, dets, model_kps, p) = (self.cams, self.dets, self.model_kps, self.p);
        let field = Field::new(cams, dets, &g.detections, p.views, p.eps)?;
        let votes = ObjectVotes::new(cams, dets, &g.detections, model_kps.len());
        let owns: Vec<usize> = g
            .detections
            .iter()
            .enumerate()
            .map(|(pos, &d)| field.term_of(dets[d].view, pos))
            .collect();
        let un = votes.uncertainty(&field, &owns, p.max_uncertainty_views);
        let (u, u_norm): (Vec<f64>, Vec<f64>) = un.into_iter().unzip();
        let buckets: Vec<(&[Vector3<f64>], &[f64])> = votes
            .kp_start
            .windows(2)
            .map(|w| (&votes.p[w[0]..w[1]], &u[w[0]..w[1]]))
            .collect();
        let hyps = ransac_buckets(&field, &buckets, model_kps, self.syms, &p.ransac)?;
        if hyps.is_empty() && given_start.is_none() {
            return Ok(None);
        }
        let cloud = votes.cloud(&u_norm);
        let filtered = filter_cloud(&cloud, p.cloud_keep_fraction, p.cloud_max_uncertainty)?;
        let best = self.best_start(&field, g, &hyps, given_start, &cloud, &filtered)?;
        Ok(best.map(|mut b| {
            b.hypotheses = hyps;
            b
        }))
    }

    /// ICP from each of the first `icp_hypotheses` hypotheses and the given start (each also
    /// composed with every twin); the option the confidence ranks highest wins, earlier on ties.
    fn best_start(
        &self,
        field: &Field<'_>,
        g: &Group,
        hyps: &[Hypothesis],
        given_start: &Option<Pose>,
        cloud: &ObjectCloud,
        filtered: &[Vector3<f64>],
    ) -> Result<Option<ObjectEstimate>> {
        let p = self.p;
        let n_icp = if p.icp_hypotheses == 0 {
            hyps.len()
        } else {
            p.icp_hypotheses.min(hyps.len())
        };
        let given = given_start.map(|s| (hyps.len(), s));
        let starts: Vec<(usize, Pose)> = hyps
            .iter()
            .take(n_icp)
            .map(|h| h.pose)
            .enumerate()
            .chain(given)
            .flat_map(|(hi, pose)| {
                std::iter::once((hi, pose))
                    .chain(p.twins.iter().map(move |tw| (hi, pose.compose(tw))))
            })
            .collect();
        let mut best: Option<ObjectEstimate> = None;
        for t in self.try_starts(field, filtered, &starts)? {
            for &(pose, rmse, frac, conf, un) in &t.options {
                if best.as_ref().is_none_or(|b| conf > b.confidence) {
                    best = Some(ObjectEstimate {
                        detections: g.detections.clone(),
                        centre: g.centre,
                        pose,
                        confidence: conf,
                        uncertainty: un,
                        rmse,
                        inlier_fraction: frac,
                        icp: t.icp.clone(),
                        chosen: t.hypothesis,
                        hypotheses: Vec::new(),
                        cloud_points: cloud.points.len(),
                        cloud_filtered: filtered.len(),
                    });
                }
            }
        }
        Ok(best)
    }

    /// ICP from every start for `icp_first_iterations`, then the `icp_finalists` most confident
    /// of those not yet done on to ICP's limit (wrong starts rarely overtake after a few
    /// iterations, docs/method.md 7.5); each start with its scored options, in order.
    fn try_starts<'m>(
        &'m self,
        field: &Field<'_>,
        filtered: &[Vector3<f64>],
        starts: &[(usize, Pose)],
    ) -> Result<Vec<Tried<'m>>> {
        let p = self.p;
        let first = match p.icp_first_iterations {
            0 => p.icp.max_iterations,
            n => n.min(p.icp.max_iterations),
        };
        let mut tried = Vec::with_capacity(starts.len());
        for &(hypothesis, start) in starts {
            let mut run = match filtered.is_empty() {
                true => None,
                false => Some(IcpRun::new(self.model, filtered, &start, &p.icp)?),
            };
            if let Some(r) = run.as_mut() {
                r.run_to(first);
            }
            let (options, icp) = self.start_options(field, filtered, start, run.as_ref());
            tried.push(Tried {
                hypothesis,
                start,
                run,
                options,
                icp,
            });
        }
        let top = |t: &Tried<'_>| {
            t.options
                .iter()
                .map(|x| x.3)
                .fold(f64::NEG_INFINITY, f64::max)
        };
        let mut open: Vec<usize> = (0..tried.len())
            .filter(|&i| tried[i].run.as_ref().is_some_and(|r| !r.done()))
            .collect();
        open.sort_by(|&a, &b| top(&tried[b]).total_cmp(&top(&tried[a])).then(a.cmp(&b)));
        for &i in open.iter().take(p.icp_finalists) {
            let t = &mut tried[i];
            if let Some(r) = t.run.as_mut() {
                r.run_to(p.icp.max_iterations);
            }
            (t.options, t.icp) = self.start_options(field, filtered, t.start, t.run.as_ref());
        }
        Ok(tried)
    }

    /// The scored options one start gives with its ICP so far, and that ICP's result: the ICP
    /// pose, and the start itself when ICP has not succeeded (a failed ICP may have wandered off a
    /// good start).
    fn start_options(
        &self,
        field: &Field<'_>,
        filtered: &[Vector3<f64>],
        start: Pose,
        run: Option<&IcpRun<'_>>,
    ) -> (Vec<ScoredOption>, Option<IcpResult>) {
        let (model, p) = (self.model, self.p);
        let mut options: Vec<(Pose, f64, f64)> = Vec::new();
        let res = run.map(IcpRun::result);
        match &res {
            None => options.push((start, f64::INFINITY, 0.0)),
            Some(r) => {
                options.push((r.pose, r.rmse, r.inlier_fraction));
                if !r.success {
                    let (rmse, frac) = icp_stats(model, filtered, &start, &p.icp);
                    options.push((start, rmse, frac));
                }
            }
        }
        let scored = options
            .into_iter()
            .map(|(pose, rmse, frac)| {
                let kw: Vec<Vector3<f64>> = self.model_kps.iter().map(|o| pose.apply(o)).collect();
                let (_, un) = field.pose_uncertainty(&kw);
                (pose, rmse, frac, confidence(un, rmse, frac, &p.weights), un)
            })
            .collect();
        (scored, res)
    }
}

/// One option of a start: pose, rmse, inlier fraction, confidence, keypoint uncertainty.
type ScoredOption = (Pose, f64, f64, f64, f64);

/// One ICP start: the hypothesis it came from, its pose, its ICP so far, its scored options.
struct Tried<'m> {
    hypothesis: usize,
    start: Pose,
    run: Option<IcpRun<'m>>,
    options: Vec<ScoredOption>,
    icp: Option<IcpResult>,
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geom::transform::Rng;
    use crate::metrics::{add, re, te};
    use crate::pose::associate::associate;
    use crate::pose::fusion::{to_world, Candidate};
    use crate::pose::ransac::ransac;
    use crate::synth;

    fn ransac_of_scene(
        cams: &[Camera],
        dets: &[Detection],
        m: &synth::Model,
        p: &RansacParams,
    ) -> Vec<Hypothesis> {
        let world = to_world(cams, dets).unwrap();
        let groups = associate(dets, &world, 10.0).unwrap();
        assert_eq!(groups.len(), 1, "one object must give one group");
        let g = &groups[0];
        let field = Field::new(cams, dets, &g.detections, ViewMode::Detected, 1e-4).unwrap();
        let cands: Vec<_> = g
            .detections
            .iter()
            .flat_map(|&d| world[d].iter().copied())
            .collect();
        let (u, _) = candidate_uncertainty(&field, dets, &g.detections, &cands, 0);
        ransac(&field, &cands, &u, &m.keypoints, &[], p).unwrap()
    }

    #[test]
    fn fusion_recovers_the_pose_from_8_views_with_30_percent_outliers() {
        let mut rng = Rng::new(1);
        let m = synth::model(&mut rng);
        for trial in 0..4 {
            let gt = synth::pose(0.7 + trial as f64 * 1.3, Vector3::new(5.0, -8.0, 20.0));
            let cams = synth::cameras(8, gt.t);
            let dets = synth::detections(&mut rng, &cams, &m, &[gt], &synth::SceneSpec::default());
            let p = RansacParams {
                seed: trial,
                ..RansacParams::default()
            };
            let hyps = ransac_of_scene(&cams, &dets, &m, &p);
            assert!(!hyps.is_empty() && hyps.len() <= 5);
            let best = &hyps[0];
            let (e_t, e_r) = (te(&best.pose, &gt), re(&best.pose, &gt));
            eprintln!(
                "8 views trial {trial}: te {e_t:.4} mm re {e_r:.4} deg, {} hypotheses",
                hyps.len()
            );
            assert!(
                e_t <= 0.2 && e_r <= 0.5,
                "trial {trial}: te {e_t} mm, re {e_r} deg"
            );
            assert!(add(&best.pose, &gt, &m.points).unwrap() <= 0.2);
            // Hypotheses are sorted by Σ U.
            assert!(hyps.windows(2).all(|w| w[0].score <= w[1].score));
        }
    }

    #[test]
    fn fusion_still_gives_a_pose_from_one_view() {
        let mut rng = Rng::new(2);
        let m = synth::model(&mut rng);
        let gt = synth::pose(-1.1, Vector3::new(0.0, 3.0, 15.0));
        let cams = synth::cameras(8, gt.t);
        let dets = synth::detections(
            &mut rng,
            &cams[..1],
            &m,
            &[gt],
            &synth::SceneSpec::default(),
        );
        let hyps = ransac_of_scene(&cams[..1], &dets, &m, &RansacParams::default());
        assert!(!hyps.is_empty());
        // One view cannot triangulate; the pose comes from the depth of the votes, still close.
        let e = add(&hyps[0].pose, &gt, &m.points).unwrap();
        eprintln!("1 view: ADD {e:.3} mm");
        assert!(e < 2.0, "ADD {e}");
    }

    #[test]
    fn ransac_is_deterministic_for_a_seed() {
        let mut rng = Rng::new(3);
        let m = synth::model(&mut rng);
        let gt = synth::pose(0.2, Vector3::zeros());
        let cams = synth::cameras(4, gt.t);
        let dets = synth::detections(&mut rng, &cams, &m, &[gt], &synth::SceneSpec::default());
        let p = RansacParams {
            iterations: 300,
            seed: 99,
            ..RansacParams::default()
        };
        let a = ransac_of_scene(&cams, &dets, &m, &p);
        let b = ransac_of_scene(&cams, &dets, &m, &p);
        assert_eq!(a, b);
        // Same result on a single thread: no dependence on rayon's scheduling.
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(1)
            .build()
            .unwrap();
        let c = pool.install(|| ransac_of_scene(&cams, &dets, &m, &p));
        assert_eq!(a, c);
    }

    /// Two parts apart, seen by 8 cameras: the model, the true poses, cameras, detections, index.
    fn two_parts_in_8_views() -> (
        synth::Model,
        [Pose; 2],
        Vec<Camera>,
        Vec<Detection<'static>>,
        ModelIndex,
    ) {
        let mut rng = Rng::new(4);
        let m = synth::model(&mut rng);
        let gts = [
            synth::pose(0.3, Vector3::new(-60.0, 0.0, 20.0)),
            synth::pose(2.0, Vector3::new(70.0, 10.0, 20.0)),
        ];
        let cams = synth::cameras(8, Vector3::new(0.0, 0.0, 20.0));
        let dets = synth::detections(&mut rng, &cams, &m, &gts, &synth::SceneSpec::default());
        let model = ModelIndex::new(m.points.clone(), m.normals.clone()).unwrap();
        (m, gts, cams, dets, model)
    }

    #[test]
    fn full_pipeline_finds_two_objects_with_high_confidence() {
        let (m, gts, cams, dets, model) = two_parts_in_8_views();
        let est = estimate_poses(
            &cams,
            &dets,
            &m.keypoints,
            &model,
            &[],
            &PipelineParams::default(),
        )
        .unwrap();
        assert_eq!(est.len(), 2);
        for gt in &gts {
            let e = est
                .iter()
                .map(|o| add(&o.pose, gt, &m.points).unwrap())
                .fold(f64::INFINITY, f64::min);
            assert!(e < 0.05, "ADD {e} mm");
        }
        for o in &est {
            assert_eq!(o.detections.len(), 8);
            assert!(o.icp.as_ref().is_some_and(|r| r.success), "{o:?}");
            assert!(
                o.confidence > 0.3 && o.inlier_fraction > 0.95,
                "{} {}",
                o.confidence,
                o.inlier_fraction
            );
            assert!(o.cloud_filtered < o.cloud_points);
        }
    }

    #[test]
    fn brief_icp_from_every_start_then_the_finalists_to_the_end_finds_the_same_objects() {
        let (m, _, cams, dets, model) = two_parts_in_8_views();
        let run = |first: usize, finalists: usize| {
            let p = PipelineParams {
                icp_first_iterations: first,
                icp_finalists: finalists,
                ..PipelineParams::default()
            };
            estimate_poses(&cams, &dets, &m.keypoints, &model, &[], &p).unwrap()
        };
        let all = run(0, 2);
        // Stopping at the limit itself is no stop.
        assert_eq!(run(30, 1), all);
        let brief = run(4, 1);
        assert_eq!(brief.len(), 2);
        for (a, b) in all.iter().zip(&brief) {
            assert!(add(&a.pose, &b.pose, &m.points).unwrap() < 0.01);
        }
        // The finalist runs on past the first iterations; with none, no start does.
        assert!(brief
            .iter()
            .all(|o| o.icp.as_ref().is_some_and(|r| r.iterations > 4)));
        let none = run(4, 0);
        assert!(none
            .iter()
            .all(|o| o.icp.as_ref().is_some_and(|r| r.iterations <= 4)));
    }

    #[test]
    fn views_whose_labels_differ_by_a_symmetry_still_fuse_into_one_pose() {
        let mut rng = Rng::new(8);
        let mut m = synth::model(&mut rng);
        // Keypoints a half turn about z through the centre permutes: 10, their turned copies, centre.
        let c = m.keypoints[10];
        let turn = Pose::new(
            crate::geom::transform::axis_angle(&Vector3::z(), std::f64::consts::PI),
            c - crate::geom::transform::axis_angle(&Vector3::z(), std::f64::consts::PI) * c,
        );
        let base: Vec<_> = m.keypoints[..10].to_vec();
        m.keypoints = base
            .iter()
            .copied()
            .chain(base.iter().map(|o| turn.apply(o)))
            .collect();
        m.keypoints.push(c);
        let gt = synth::pose(0.4, Vector3::new(0.0, 0.0, 20.0));
        let cams = synth::cameras(8, gt.t);
        let mut dets = synth::detections(&mut rng, &cams, &m, &[gt], &synth::SceneSpec::default());
        let perms = keypoint_permutations(&m.keypoints, &[turn], 1e-6);
        assert_eq!(perms.len(), 2);
        // Every other view labels the part as its turned twin, as canonical training labels would.
        for d in dets.iter_mut().skip(1).step_by(2) {
            *d = relabel(d, &perms[1]);
        }
        let model = ModelIndex::new(m.points.clone(), m.normals.clone()).unwrap();
        let p = PipelineParams::default();
        let run = |syms: &[Pose]| {
            let est = estimate_poses(&cams, &dets, &m.keypoints, &model, syms, &p).unwrap();
            assert_eq!(est.len(), 1);
            assert_eq!(est[0].detections.len(), 8);
            (
                add(&est[0].pose, &gt, &m.points).unwrap(),
                est[0].uncertainty,
            )
        };
        let (aligned, u_aligned) = run(&[turn]);
        let (unaligned, u_unaligned) = run(&[]);
        eprintln!("ADD {aligned} / {unaligned} mm, U {u_aligned} / {u_unaligned}");
        assert!(aligned < 0.1, "ADD {aligned} mm with the labels aligned");
        // Unaligned, half of the views disagree with any pose about every keypoint.
        assert!(u_unaligned > 2.0 * u_aligned);
    }

    #[test]
    fn a_part_with_a_continuous_symmetry_is_found_from_keypoints_on_its_axis() {
        // A 12 mm pin 60 mm long: its surface, and keypoints on its axis (z) and the centre.
        let (mut points, mut normals) = (Vec::new(), Vec::new());
        for i in 0..4000 {
            let a = i as f64 * 2.399_963; // golden angle: evenly round and along
            let z = (i as f64 / 4000.0 - 0.5) * 60.0;
            points.push(Vector3::new(6.0 * a.cos(), 6.0 * a.sin(), z));
            normals.push(Vector3::new(a.cos(), a.sin(), 0.0));
        }
        let keypoints = [-30.0, -10.0, 10.0, 30.0, 0.0]
            .map(|z| Vector3::new(0.0, 0.0, z))
            .to_vec();
        let m = synth::Model {
            points,
            normals,
            keypoints,
        };
        let gt = Pose::new(
            crate::geom::transform::axis_angle(&Vector3::new(1.0, 0.2, 0.1), 1.3),
            Vector3::new(0.0, 0.0, 20.0),
        );
        let cams = synth::cameras(6, gt.t);
        let dets = synth::detections(
            &mut Rng::new(3),
            &cams,
            &m,
            &[gt],
            &synth::SceneSpec::default(),
        );
        let model = ModelIndex::new(m.points.clone(), m.normals.clone()).unwrap();
        let spin: Vec<Pose> = (0..36)
            .map(|k| {
                Pose::new(
                    crate::geom::transform::axis_angle(&Vector3::z(), k as f64 * 0.1745),
                    Vector3::zeros(),
                )
            })
            .collect();
        let est = estimate_poses(
            &cams,
            &dets,
            &m.keypoints,
            &model,
            &spin,
            &PipelineParams::default(),
        )
        .unwrap();
        assert_eq!(est.len(), 1);
        let e = &est[0];
        let tilt = (e.pose.r * Vector3::z())
            .angle(&(gt.r * Vector3::z()))
            .to_degrees();
        assert!(
            tilt < 0.5 && (e.pose.t - gt.t).norm() < 0.2,
            "axis {tilt} deg, centre {} mm",
            (e.pose.t - gt.t).norm()
        );
    }

    #[test]
    fn given_groups_fuse_detections_the_association_would_split() {
        let mut rng = Rng::new(6);
        let m = synth::model(&mut rng);
        let gt = synth::pose(0.7, Vector3::new(10.0, -5.0, 20.0));
        let cams = synth::cameras(6, gt.t);
        let dets = synth::detections(&mut rng, &cams, &m, &[gt], &synth::SceneSpec::default());
        let model = ModelIndex::new(m.points.clone(), m.normals.clone()).unwrap();
        // A radius far below the single-view centre noise: association leaves every view alone.
        let p = PipelineParams {
            assoc_radius: 1e-3,
            ..PipelineParams::default()
        };
        let split = estimate_poses(&cams, &dets, &m.keypoints, &model, &[], &p).unwrap();
        assert!(
            split.iter().all(|o| o.detections.len() == 1),
            "{}",
            split.len()
        );
        let all: Vec<usize> = (0..dets.len()).collect();
        let given = GivenGroup {
            detections: all.clone(),
            start: None,
        };
        let est = estimate_poses_grouped(
            &cams,
            &dets,
            Some(std::slice::from_ref(&given)),
            &m.keypoints,
            &model,
            &[],
            &p,
        )
        .unwrap();
        assert_eq!(est.len(), 1);
        assert_eq!(est[0].detections, all);
        assert!(add(&est[0].pose, &gt, &m.points).unwrap() < 0.05);
        let centre = gt.apply(m.keypoints.last().unwrap());
        assert!(est[0].centre.is_some_and(|c| (c - centre).norm() < 5.0));
    }

    #[test]
    fn a_given_start_gives_a_pose_where_ransac_has_none() {
        let mut rng = Rng::new(8);
        let m = synth::model(&mut rng);
        let gt = synth::pose(1.1, Vector3::new(-20.0, 15.0, 20.0));
        let cams = synth::cameras(4, gt.t);
        let mut dets = synth::detections(&mut rng, &cams, &m, &[gt], &synth::SceneSpec::default());
        // Votes for one keypoint only: no rigid sample, so RANSAC has no hypothesis.
        for d in &mut dets {
            d.candidates.retain(|c| c.kp == 0);
        }
        let model = ModelIndex::new(m.points.clone(), m.normals.clone()).unwrap();
        let p = PipelineParams::default();
        let detections: Vec<usize> = (0..dets.len()).collect();
        let run = |start: Option<Pose>| {
            let g = [GivenGroup {
                detections: detections.clone(),
                start,
            }];
            estimate_poses_grouped(&cams, &dets, Some(&g), &m.keypoints, &model, &[], &p).unwrap()
        };
        assert!(run(None).is_empty());
        let start = Pose::new(gt.r, gt.t + Vector3::new(1.5, -1.0, 0.5));
        let est = run(Some(start));
        assert_eq!(est.len(), 1);
        assert!(est[0].hypotheses.is_empty());
        assert_eq!(est[0].chosen, est[0].hypotheses.len());
        let (e_start, e) = (
            add(&start, &gt, &m.points).unwrap(),
            add(&est[0].pose, &gt, &m.points).unwrap(),
        );
        assert!(
            e < 0.5 * e_start,
            "ADD {e} mm from a start {e_start} mm off"
        );
    }

    #[test]
    fn given_groups_are_checked() {
        let mut rng = Rng::new(7);
        let m = synth::model(&mut rng);
        let gt = synth::pose(0.0, Vector3::zeros());
        let cams = synth::cameras(2, gt.t);
        let dets = synth::detections(&mut rng, &cams, &m, &[gt, gt], &synth::SceneSpec::default());
        let model = ModelIndex::new(m.points.clone(), m.normals.clone()).unwrap();
        let p = PipelineParams::default();
        let run = |g: Vec<Vec<usize>>| {
            let g: Vec<GivenGroup> = g
                .into_iter()
                .map(|detections| GivenGroup {
                    detections,
                    start: None,
                })
                .collect();
            estimate_poses_grouped(&cams, &dets, Some(&g), &m.keypoints, &model, &[], &p)
                .unwrap_err()
                .to_string()
        };
        // Detections 0 and 1 are the two objects in view 0.
        assert!(run(vec![vec![0, 1]]).contains("groups[0]"));
        assert!(run(vec![vec![0, 1]]).contains("two detections of view 0"));
        assert!(run(vec![vec![2], vec![99]]).contains("groups[1]"));
        assert!(run(vec![vec![]]).contains("is empty"));
    }

    #[test]
    fn degenerate_inputs_give_no_pose_or_errors_never_panics() {
        let mut rng = Rng::new(5);
        let m = synth::model(&mut rng);
        let gt = synth::pose(0.0, Vector3::zeros());
        let cams = synth::cameras(2, gt.t);
        let mut dets = synth::detections(&mut rng, &cams, &m, &[gt], &synth::SceneSpec::default());
        let model = ModelIndex::new(m.points.clone(), m.normals.clone()).unwrap();
        let pp = PipelineParams::default();
        // No detections: nothing to estimate.
        assert!(estimate_poses(&cams, &[], &m.keypoints, &model, &[], &pp)
            .unwrap()
            .is_empty());
        // No cameras: an error.
        assert!(estimate_poses(&[], &dets, &m.keypoints, &model, &[], &pp).is_err());
        // Zero candidates: no pose.
        let mut empty = dets.clone();
        for d in &mut empty {
            d.candidates.clear();
        }
        assert!(
            estimate_poses(&cams, &empty, &m.keypoints, &model, &[], &pp)
                .unwrap()
                .is_empty()
        );
        // Candidates for only two keypoints: no pose.
        let mut two = dets.clone();
        for d in &mut two {
            d.candidates.retain(|c| c.kp < 2);
        }
        assert!(estimate_poses(&cams, &two, &m.keypoints, &model, &[], &pp)
            .unwrap()
            .is_empty());
        // Coincident model keypoints: an error (collinear ones are a continuous symmetry's axis).
        let point = vec![Vector3::new(1.0, 0.0, 0.0); m.keypoints.len()];
        assert!(estimate_poses(&cams, &dets, &point, &model, &[], &pp).is_err());
        // Wrong number of model keypoints: an error.
        assert!(estimate_poses(&cams, &dets, &m.keypoints[..5], &model, &[], &pp).is_err());
        // A NaN candidate: an error naming the detection.
        dets[1].candidates[0] = Candidate {
            p: Vector3::new(f64::NAN, 0.0, 0.0),
            ..dets[1].candidates[0]
        };
        let e = estimate_poses(&cams, &dets, &m.keypoints, &model, &[], &pp).unwrap_err();
        assert!(e.to_string().contains("detections[1]"), "{e}");
        // All candidates at one point (collinear samples): no rigid fit, no pose, no panic.
        let mut same = synth::detections(&mut rng, &cams, &m, &[gt], &synth::SceneSpec::default());
        for d in &mut same {
            for c in &mut d.candidates {
                c.p = Vector3::new(1.0, 2.0, 600.0);
            }
        }
        assert!(estimate_poses(&cams, &same, &m.keypoints, &model, &[], &pp)
            .unwrap()
            .is_empty());
    }

    #[test]
    fn batched_votes_match_per_candidate_evaluation_bit_for_bit() {
        let mut rng = Rng::new(6);
        let m = synth::model(&mut rng);
        let gts = [
            synth::pose(0.3, Vector3::new(-60.0, 0.0, 20.0)),
            synth::pose(2.0, Vector3::new(70.0, 10.0, 20.0)),
        ];
        let cams = synth::cameras(12, Vector3::new(0.0, 0.0, 20.0));
        let mut dets = synth::detections(&mut rng, &cams, &m, &gts, &synth::SceneSpec::default());
        // A repeated pixel in another row: merged into one source, as object_cloud does.
        let px = dets[0].candidates[0].pixel;
        for c in dets[0].candidates.iter_mut().skip(40).take(3) {
            c.pixel = px;
        }
        let k = m.keypoints.len();
        let world = to_world(&cams, &dets).unwrap();
        let groups = associate(&dets, &world, 10.0).unwrap();
        for g in &groups {
            let cands: Vec<_> = g
                .detections
                .iter()
                .flat_map(|&d| world[d].iter().copied())
                .collect();
            let votes = ObjectVotes::new(&cams, &dets, &g.detections, k);
            for mode in [ViewMode::Detected, ViewMode::AllViews] {
                let field = Field::new(&cams, &dets, &g.detections, mode, 1e-4).unwrap();
                let owns: Vec<usize> = g
                    .detections
                    .iter()
                    .enumerate()
                    .map(|(pos, &d)| field.term_of(dets[d].view, pos))
                    .collect();
                for max_views in [0, 5, 8] {
                    let (u, un) =
                        candidate_uncertainty(&field, &dets, &g.detections, &cands, max_views);
                    let fast = votes.uncertainty(&field, &owns, max_views);
                    for (i, c) in cands.iter().enumerate() {
                        let j = votes.soa_of[i] as usize;
                        assert_eq!(votes.p[j], c.p);
                        assert_eq!(fast[j], (u[i], un[i]), "{mode:?} {max_views} {i}");
                        assert!(votes.kp_start[c.kp] <= j && j < votes.kp_start[c.kp + 1]);
                    }
                    let fu: Vec<f64> = fast.iter().map(|v| v.1).collect();
                    assert_eq!(votes.cloud(&fu), object_cloud(&cands, &un));
                }
            }
        }
    }

    #[test]
    fn filtering_keeps_the_most_certain_points() {
        let cloud = ObjectCloud {
            points: (0..10).map(|i| Vector3::new(i as f64, 0.0, 0.0)).collect(),
            uncertainty: (0..10).map(|i| (10 - i) as f64).collect(),
        };
        let f = filter_cloud(&cloud, 0.3, f64::INFINITY).unwrap();
        assert_eq!(
            f.iter().map(|p| p.x as usize).collect::<Vec<_>>(),
            vec![7, 8, 9]
        );
        let g = filter_cloud(&cloud, 1.0, 2.5).unwrap();
        assert_eq!(g.len(), 2);
        assert!(filter_cloud(&cloud, 0.0, 1.0).is_err());
    }
}
