//! Pose errors with the definitions of bop_toolkit's `pose_error` (add, adi, mssd, re, te) and
//! symmetry handling of `misc.get_symmetry_transformations`, plus BOP-style matching of
//! estimates to ground truth and precision–recall.

use crate::error::{CoreError, Result};
use crate::geom::transform::{axis_angle, rotation_angle, Pose};
use kiddo::{ImmutableKdTree, SquaredEuclidean};
use nalgebra::{Matrix4, Vector3};

/// A continuous symmetry of a models_info entry: rotations about `axis` through `offset`.
#[derive(Debug, Clone, PartialEq)]
pub struct ContinuousSymmetry {
    pub axis: Vector3<f64>,
    pub offset: Vector3<f64>,
}

/// bop_toolkit's default `max_sym_disc_step` (fraction of the diameter travelled per step).
pub const DEFAULT_SYM_DISC_STEP: f64 = 0.01;

/// All symmetry transforms of a model, identity first, exactly as bop_toolkit builds them:
/// identity + discrete ones, each combined with `ceil(π / max_sym_disc_step)` rotations about
/// every continuous axis (the offset keeps the axis in place: `t = −R·offset + offset`).
pub fn symmetry_transforms(
    discrete: &[Matrix4<f64>],
    continuous: &[ContinuousSymmetry],
    max_sym_disc_step: f64,
) -> Result<Vec<Pose>> {
    if !(max_sym_disc_step > 0.0 && max_sym_disc_step.is_finite()) {
        return Err(CoreError::input("max_sym_disc_step", "must be > 0"));
    }
    let mut disc = vec![Pose::identity()];
    for m in discrete {
        if !m.iter().all(|v| v.is_finite()) {
            return Err(CoreError::input(
                "symmetries_discrete",
                "non-finite transform",
            ));
        }
        disc.push(Pose::from_matrix4(m));
    }
    let mut cont = Vec::new();
    for s in continuous {
        if !(s.axis.iter().chain(s.offset.iter()).all(|v| v.is_finite())) || s.axis.norm() < 1e-12 {
            return Err(CoreError::input(
                "symmetries_continuous",
                "axis must be finite and non-zero",
            ));
        }
        let steps = (std::f64::consts::PI / max_sym_disc_step).ceil() as usize;
        if steps > 100_000 {
            return Err(CoreError::input(
                "max_sym_disc_step",
                "too small (over 100000 steps)",
            ));
        }
        let step = std::f64::consts::TAU / steps as f64;
        for i in 0..steps {
            let r = axis_angle(&s.axis, i as f64 * step);
            cont.push(Pose::new(r, -(r * s.offset) + s.offset));
        }
    }
    if cont.is_empty() {
        return Ok(disc);
    }
    let mut out = Vec::with_capacity(disc.len() * cont.len());
    for d in &disc {
        for c in &cont {
            out.push(c.compose(d));
        }
    }
    Ok(out)
}

fn check_pts(pts: &[Vector3<f64>]) -> Result<()> {
    if pts.is_empty() {
        return Err(CoreError::input("model_points", "no points"));
    }
    crate::geom::transform::check_finite(pts, "model_points")
}

/// ADD: mean distance between model points under the two poses.
pub fn add(est: &Pose, gt: &Pose, pts: &[Vector3<f64>]) -> Result<f64> {
    check_pts(pts)?;
    let s: f64 = pts
        .iter()
        .map(|p| (est.apply(p) - gt.apply(p)).norm())
        .sum();
    Ok(s / pts.len() as f64)
}

/// ADI / ADD-S: mean over ground-truth-posed points of the distance to the nearest
/// estimate-posed point (a kd-tree over the estimate, as bop_toolkit's cKDTree).
pub fn adi(est: &Pose, gt: &Pose, pts: &[Vector3<f64>]) -> Result<f64> {
    check_pts(pts)?;
    let pe: Vec<[f64; 3]> = pts.iter().map(|p| est.apply(p).into()).collect();
    let tree: ImmutableKdTree<f64, 3> = ImmutableKdTree::new_from_slice(&pe)
        .map_err(|e| CoreError::input("model_points", format!("kd-tree: {e}")))?;
    let s: f64 = pts
        .iter()
        .map(|p| {
            let q: [f64; 3] = gt.apply(p).into();
            tree.query(&q)
                .nearest_one::<SquaredEuclidean<f64>>()
                .execute()
                .distance
                .sqrt()
        })
        .sum();
    Ok(s / pts.len() as f64)
}

/// ADD over a symmetry set: the minimum over S of ADD(est, gt·S), MSSD's minimisation with ADD's
/// mean, so a discrete symmetry is forgiven and nothing else (ADI forgives any turn that lands the
/// surface near itself: a gear a quarter of a tooth off). `syms` empty means the identity only.
pub fn add_sym(est: &Pose, gt: &Pose, pts: &[Vector3<f64>], syms: &[Pose]) -> Result<f64> {
    check_pts(pts)?;
    let identity = [Pose::identity()];
    let syms = if syms.is_empty() { &identity[..] } else { syms };
    let bound = |g: &Pose, best: f64| {
        // Stops summing once this symmetry cannot beat the best so far.
        let limit = best * pts.len() as f64;
        let mut sum = 0.0;
        for p in pts {
            sum += (est.apply(p) - g.apply(p)).norm();
            if sum > limit {
                return f64::INFINITY;
            }
        }
        sum / pts.len() as f64
    };
    Ok(syms.iter().fold(f64::INFINITY, |best, s| {
        best.min(bound(&gt.compose(s), best))
    }))
}

/// MSSD: minimum over symmetries S of the maximum distance between `est·x` and `gt·S·x`.
pub fn mssd(est: &Pose, gt: &Pose, pts: &[Vector3<f64>], syms: &[Pose]) -> Result<f64> {
    check_pts(pts)?;
    let identity = [Pose::identity()];
    let syms = if syms.is_empty() { &identity[..] } else { syms };
    let mut best = f64::INFINITY;
    for s in syms {
        let g = gt.compose(s);
        let m = pts
            .iter()
            .map(|p| (est.apply(p) - g.apply(p)).norm())
            .fold(0.0, f64::max);
        best = best.min(m);
    }
    Ok(best)
}

/// Rotation error in degrees (bop_toolkit `re`: arccos((tr(R_e R_gᵀ) − 1)/2)).
pub fn re(est: &Pose, gt: &Pose) -> f64 {
    rotation_angle(&(est.r * gt.r.transpose())).to_degrees()
}

/// Translation error in mm (bop_toolkit `te`).
pub fn te(est: &Pose, gt: &Pose) -> f64 {
    (est.t - gt.t).norm()
}

/// Symmetry-aware rotation and translation errors: the symmetry S minimising the rotation error
/// of `est` against `gt·S` is chosen, and both errors are reported for that same S (so a
/// translation error is never paired with a different symmetry than its rotation error).
pub fn re_te_sym(est: &Pose, gt: &Pose, syms: &[Pose]) -> (f64, f64) {
    let mut best = (re(est, gt), te(est, gt));
    for s in syms {
        let g = gt.compose(s);
        let r = re(est, &g);
        if r < best.0 {
            best = (r, te(est, &g));
        }
    }
    best
}

/// Which pose error decides correctness.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ErrorType {
    Add,
    Adi,
    AddSym,
    Mssd,
}

impl std::str::FromStr for ErrorType {
    type Err = CoreError;
    fn from_str(s: &str) -> Result<Self> {
        match s.to_ascii_lowercase().as_str() {
            "add" => Ok(ErrorType::Add),
            "adi" | "add-s" | "adds" => Ok(ErrorType::Adi),
            "add_sym" => Ok(ErrorType::AddSym),
            "mssd" => Ok(ErrorType::Mssd),
            _ => Err(CoreError::input(
                "error_type",
                format!("unknown error type '{s}'"),
            )),
        }
    }
}

pub fn pose_error(
    kind: ErrorType,
    est: &Pose,
    gt: &Pose,
    pts: &[Vector3<f64>],
    syms: &[Pose],
) -> Result<f64> {
    match kind {
        ErrorType::Add => add(est, gt, pts),
        ErrorType::Adi => adi(est, gt, pts),
        ErrorType::AddSym => add_sym(est, gt, pts, syms),
        ErrorType::Mssd => mssd(est, gt, pts, syms),
    }
}

/// Matches estimates to ground truths as bop_toolkit's `match_poses`: estimates in decreasing
/// score order (ties keep input order); each takes the still unmatched ground truth with the
/// smallest error below its threshold. `errors[e][g]` is the error of estimate e against ground
/// truth g; `thresholds[g]` is ground truth g's threshold (e.g. 0.1·diameter). Returns, per
/// estimate in input order, the matched ground-truth index.
pub fn match_poses(
    scores: &[f64],
    errors: &[Vec<f64>],
    thresholds: &[f64],
) -> Result<Vec<Option<usize>>> {
    if errors.len() != scores.len() {
        return Err(CoreError::input(
            "errors",
            "one row of errors per estimate required",
        ));
    }
    if let Some(i) = errors.iter().position(|row| row.len() != thresholds.len()) {
        return Err(CoreError::input(
            "errors",
            format!(
                "row {i} has {} entries, expected one per ground truth ({})",
                errors[i].len(),
                thresholds.len()
            ),
        ));
    }
    if scores.iter().any(|s| s.is_nan()) {
        return Err(CoreError::input("scores", "NaN score"));
    }
    let mut order: Vec<usize> = (0..scores.len()).collect();
    order.sort_by(|&a, &b| scores[b].total_cmp(&scores[a]));
    let mut taken = vec![false; thresholds.len()];
    let mut out = vec![None; scores.len()];
    for e in order {
        let mut best: Option<(usize, f64)> = None;
        for (g, (&err, &th)) in errors[e].iter().zip(thresholds).enumerate() {
            // NaN errors compare false and are never matched.
            if taken[g] || err.is_nan() || err >= th {
                continue;
            }
            if best.is_none_or(|(_, b)| err < b) {
                best = Some((g, err));
            }
        }
        if let Some((g, _)) = best {
            taken[g] = true;
            out[e] = Some(g);
        }
    }
    Ok(out)
}

/// A precision–recall curve over estimates pooled across scenes.
#[derive(Debug, Clone, PartialEq)]
pub struct PrCurve {
    /// Score thresholds, decreasing: entry i keeps estimates with score ≥ thresholds[i].
    pub thresholds: Vec<f64>,
    pub precision: Vec<f64>,
    pub recall: Vec<f64>,
    /// Area under the curve with the monotone (interpolated) precision envelope,
    /// AP = Σ (r_i − r_{i−1}) · max_{j ≥ i} p_j, as in VOC/COCO since 2010.
    pub average_precision: f64,
}

/// Precision and recall as the score threshold goes down. `tp[i]` says whether estimate i was
/// matched to a ground truth; `n_gt` counts all ground truths (matched or not), so recall at the
/// lowest threshold is the correct-detection rate. Estimates with equal scores enter together.
pub fn precision_recall(scores: &[f64], tp: &[bool], n_gt: usize) -> Result<PrCurve> {
    if scores.len() != tp.len() {
        return Err(CoreError::input("tp", "one flag per score required"));
    }
    if scores.iter().any(|s| s.is_nan()) {
        return Err(CoreError::input("scores", "NaN score"));
    }
    let n_tp = tp.iter().filter(|&&t| t).count();
    if n_tp > n_gt {
        return Err(CoreError::input(
            "n_gt",
            "more true positives than ground truths",
        ));
    }
    let mut order: Vec<usize> = (0..scores.len()).collect();
    order.sort_by(|&a, &b| scores[b].total_cmp(&scores[a]));
    let (mut th, mut p, mut r) = (Vec::new(), Vec::new(), Vec::new());
    let (mut ntp, mut n) = (0usize, 0usize);
    let mut i = 0;
    while i < order.len() {
        let s = scores[order[i]];
        while i < order.len() && scores[order[i]] == s {
            n += 1;
            ntp += tp[order[i]] as usize;
            i += 1;
        }
        th.push(s);
        p.push(ntp as f64 / n as f64);
        r.push(if n_gt == 0 {
            0.0
        } else {
            ntp as f64 / n_gt as f64
        });
    }
    let mut ap = 0.0;
    let mut envelope = 0.0f64;
    let mut pmax = vec![0.0; p.len()];
    for k in (0..p.len()).rev() {
        envelope = envelope.max(p[k]);
        pmax[k] = envelope;
    }
    let mut prev_r = 0.0;
    for k in 0..p.len() {
        ap += (r[k] - prev_r) * pmax[k];
        prev_r = r[k];
    }
    Ok(PrCurve {
        thresholds: th,
        precision: p,
        recall: r,
        average_precision: ap,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geom::transform::Rng;
    use nalgebra::Matrix3;

    fn cloud(rng: &mut Rng, n: usize) -> Vec<Vector3<f64>> {
        (0..n)
            .map(|_| {
                Vector3::new(
                    rng.normal() * 30.0,
                    rng.normal() * 20.0,
                    rng.normal() * 10.0,
                )
            })
            .collect()
    }

    #[test]
    fn add_of_a_pure_translation_is_its_length() {
        let mut rng = Rng::new(1);
        let pts = cloud(&mut rng, 500);
        let gt = Pose::new(rng.rotation(), Vector3::new(0.0, 0.0, 500.0));
        let mut est = gt;
        est.t += Vector3::new(3.0, 4.0, 0.0);
        assert!((add(&est, &gt, &pts).unwrap() - 5.0).abs() < 1e-9);
        assert!((te(&est, &gt) - 5.0).abs() < 1e-12);
        assert!(re(&est, &gt).abs() < 1e-6);
        assert!(adi(&est, &gt, &pts).unwrap() <= 5.0 + 1e-9);
        assert!((mssd(&est, &gt, &pts, &[]).unwrap() - 5.0).abs() < 1e-9);
    }

    #[test]
    fn adi_and_mssd_forgive_a_symmetry_but_add_does_not() {
        // A box sampled symmetrically about its z axis: 180° about z is a symmetry.
        let mut rng = Rng::new(2);
        let half = cloud(&mut rng, 300);
        let flip = Pose::new(
            crate::geom::transform::axis_angle(&Vector3::z(), std::f64::consts::PI),
            Vector3::zeros(),
        );
        let pts: Vec<_> = half.iter().flat_map(|p| [*p, flip.apply(p)]).collect();
        let gt = Pose::new(rng.rotation(), Vector3::new(10.0, 0.0, 400.0));
        let est = gt.compose(&flip);
        assert!(add(&est, &gt, &pts).unwrap() > 10.0);
        assert!(adi(&est, &gt, &pts).unwrap() < 1e-9);
        let syms = symmetry_transforms(&[flip.to_matrix4()], &[], DEFAULT_SYM_DISC_STEP).unwrap();
        assert_eq!(syms.len(), 2);
        assert!(mssd(&est, &gt, &pts, &syms).unwrap() < 1e-9);
        let (r, t) = re_te_sym(&est, &gt, &syms);
        assert!(r < 1e-5 && t < 1e-9, "{r} {t}");
        assert!((re(&est, &gt) - 180.0).abs() < 1e-6);
    }

    #[test]
    fn add_sym_forgives_the_group_but_not_a_turn_that_only_lands_near_itself() {
        // A dense ring of 12 teeth (48 mm across): C12. Turned by whole teeth it is itself.
        let n = 12;
        let mut pts = Vec::new();
        for i in 0..720 {
            let a = i as f64 * std::f64::consts::TAU / 720.0;
            let r = if (a * n as f64 / std::f64::consts::TAU).fract() < 0.5 {
                24.0
            } else {
                20.0
            };
            pts.push(Vector3::new(r * a.cos(), r * a.sin(), (i % 5) as f64));
        }
        let turn = |a: f64| {
            Pose::new(
                crate::geom::transform::axis_angle(&Vector3::z(), a),
                Vector3::zeros(),
            )
        };
        let tooth = std::f64::consts::TAU / n as f64;
        let group: Vec<_> = (1..n)
            .map(|k| turn(k as f64 * tooth).to_matrix4())
            .collect();
        let syms = symmetry_transforms(&group, &[], DEFAULT_SYM_DISC_STEP).unwrap();
        let gt = Pose::new(Matrix3::identity(), Vector3::new(0.0, 0.0, 500.0));
        let by_tooth = gt.compose(&turn(5.0 * tooth));
        assert!(add(&by_tooth, &gt, &pts).unwrap() > 20.0);
        assert!(add_sym(&by_tooth, &gt, &pts, &syms).unwrap() < 1e-9);
        // Half a tooth: correct at 0.1 d (4.8 mm) by ADI, not by ADD-sym.
        let half = gt.compose(&turn(0.5 * tooth));
        let (a, s) = (
            adi(&half, &gt, &pts).unwrap(),
            add_sym(&half, &gt, &pts, &syms).unwrap(),
        );
        assert!(a < 4.8 && s > 4.8, "adi {a} add_sym {s}");
        assert!(add_sym(&gt, &gt, &pts, &[]).unwrap() < 1e-12);
    }

    #[test]
    fn continuous_symmetries_follow_bop_discretisation() {
        let s = ContinuousSymmetry {
            axis: Vector3::z(),
            offset: Vector3::new(1.0, 2.0, 0.0),
        };
        let syms = symmetry_transforms(&[], std::slice::from_ref(&s), 0.01).unwrap();
        assert_eq!(syms.len(), 315); // ceil(π / 0.01)
        assert!((syms[0].r - Matrix3::identity()).abs().max() < 1e-12);
        // Every transform keeps the axis point fixed.
        for p in &syms {
            assert!((p.apply(&s.offset) - s.offset).norm() < 1e-9);
        }
        let flip = Pose::new(
            crate::geom::transform::axis_angle(&Vector3::x(), std::f64::consts::PI),
            Vector3::zeros(),
        );
        let both = symmetry_transforms(&[flip.to_matrix4()], &[s], 0.01).unwrap();
        assert_eq!(both.len(), 630);
        assert!(symmetry_transforms(&[], &[], 0.0).is_err());
    }

    #[test]
    fn matching_takes_highest_score_first_and_each_gt_once() {
        // Two estimates both close to gt 0; the higher-scored one gets it.
        let errs = vec![vec![1.0, 50.0], vec![0.5, 50.0], vec![9.0, 3.0]];
        let m = match_poses(&[0.2, 0.9, 0.5], &errs, &[5.0, 5.0]).unwrap();
        assert_eq!(m, vec![None, Some(0), Some(1)]);
        assert!(match_poses(&[0.1], &[vec![1.0]], &[1.0, 2.0]).is_err());
        assert!(match_poses(&[f64::NAN], &[vec![1.0]], &[1.0]).is_err());
    }

    #[test]
    fn precision_recall_and_ap_on_a_known_ranking() {
        // Ranking: TP, FP, TP with 4 ground truths.
        let c = precision_recall(&[0.9, 0.8, 0.7], &[true, false, true], 4).unwrap();
        assert_eq!(c.precision, vec![1.0, 0.5, 2.0 / 3.0]);
        assert_eq!(c.recall, vec![0.25, 0.25, 0.5]);
        // Envelope: 1.0 up to r=0.25, then 2/3 up to 0.5.
        assert!((c.average_precision - (0.25 + 0.25 * 2.0 / 3.0)).abs() < 1e-12);
        let perfect = precision_recall(&[3.0, 2.0], &[true, true], 2).unwrap();
        assert!((perfect.average_precision - 1.0).abs() < 1e-12);
        assert!(precision_recall(&[1.0], &[true], 0).is_err());
        let empty = precision_recall(&[], &[], 3).unwrap();
        assert_eq!(empty.average_precision, 0.0);
    }

    #[test]
    fn empty_or_nan_model_points_are_errors() {
        let p = Pose::identity();
        assert!(add(&p, &p, &[]).is_err());
        assert!(adi(&p, &p, &[]).is_err());
        assert!(mssd(&p, &p, &[Vector3::new(f64::NAN, 0.0, 0.0)], &[]).is_err());
    }
}
