//! Estimate × ground-truth error matrices for BOP's matching (bop_toolkit's `eval_calc_errors`):
//! MSSD, MSPD and the ADD family, each entry computed only as far as it can still be under a cap,
//! since matching never looks at an error above its largest threshold.

use crate::error::{CoreError, Result};
use crate::geom::transform::Pose;
use crate::metrics::{self, ErrorType};
use nalgebra::{Matrix3, Vector3};
use rayon::prelude::*;

/// Which error fills the matrix; MSPD projects with the image's intrinsics.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum MatrixError {
    Mssd,
    Mspd(Matrix3<f64>),
    Table(ErrorType),
}

/// The model points' centroid and the largest distance from it (prunes far pairs).
fn extent(pts: &[Vector3<f64>]) -> (Vector3<f64>, f64) {
    let c = pts.iter().sum::<Vector3<f64>>() / pts.len() as f64;
    (c, pts.iter().map(|p| (p - c).norm()).fold(0.0, f64::max))
}

fn project(k: &Matrix3<f64>, p: &Vector3<f64>) -> Option<(f64, f64)> {
    let q = k * p;
    (q.z > 1e-9).then(|| (q.x / q.z, q.y / q.z))
}

/// The largest per-point distance under `dist`, or None as soon as it reaches `best`.
fn max_below(pts: &[Vector3<f64>], best: f64, dist: impl Fn(&Vector3<f64>) -> f64) -> Option<f64> {
    let mut m = 0.0_f64;
    for p in pts {
        m = m.max(dist(p));
        if m >= best {
            return None;
        }
    }
    Some(m)
}

/// min over S of max over points of `dist(est, gt·S, x)`, or ∞ when it is not below `cap`.
fn min_max(
    syms: &[Pose],
    gt: &Pose,
    pts: &[Vector3<f64>],
    cap: f64,
    dist: impl Fn(&Pose, &Vector3<f64>) -> f64,
) -> f64 {
    let identity = [Pose::identity()];
    let syms = if syms.is_empty() { &identity[..] } else { syms };
    let mut best = cap;
    for s in syms {
        let g = gt.compose(s);
        if let Some(m) = max_below(pts, best, |p| dist(&g, p)) {
            best = m;
        }
    }
    if best < cap {
        best
    } else {
        f64::INFINITY
    }
}

/// One entry: the error of `est` against `gt`, or ∞ when it is not below `cap`.
pub fn capped_error(
    kind: MatrixError,
    est: &Pose,
    gt: &Pose,
    pts: &[Vector3<f64>],
    syms: &[Pose],
    cap: f64,
) -> Result<f64> {
    let e = match kind {
        MatrixError::Mssd => min_max(syms, gt, pts, cap, |g, p| {
            (est.apply(p) - g.apply(p)).norm()
        }),
        MatrixError::Mspd(k) => min_max(syms, gt, pts, cap, |g, p| {
            match (project(&k, &est.apply(p)), project(&k, &g.apply(p))) {
                (Some(a), Some(b)) => (a.0 - b.0).hypot(a.1 - b.1),
                _ => f64::INFINITY, // behind the camera: never a match
            }
        }),
        MatrixError::Table(t) => metrics::pose_error(t, est, gt, pts, syms)?,
    };
    Ok(if e < cap { e } else { f64::INFINITY })
}

/// (E, G) errors of every estimate against every ground truth, ∞ where not below `cap`.
pub fn error_matrix(
    kind: MatrixError,
    est: &[Pose],
    gt: &[Pose],
    pts: &[Vector3<f64>],
    syms: &[Pose],
    cap: f64,
) -> Result<Vec<Vec<f64>>> {
    if pts.is_empty() {
        return Err(CoreError::input("model_points", "no points"));
    }
    crate::geom::transform::check_finite(pts, "model_points")?;
    if cap.is_nan() || cap <= 0.0 {
        return Err(CoreError::input("cap", "must be > 0"));
    }
    let (c, r) = extent(pts);
    est.par_iter()
        .map(|e| {
            gt.iter()
                .map(|g| {
                    // Every point pair is at least this far apart; projections have no such bound.
                    let gap = (e.apply(&c) - g.apply(&c)).norm() - 2.0 * r;
                    if !matches!(kind, MatrixError::Mspd(_)) && gap >= cap {
                        return Ok(f64::INFINITY);
                    }
                    capped_error(kind, e, g, pts, syms, cap)
                })
                .collect()
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geom::transform::axis_angle;

    fn cube() -> Vec<Vector3<f64>> {
        let mut v = Vec::new();
        for x in [-1.0, 1.0] {
            for y in [-1.0, 1.0] {
                for z in [-1.0, 1.0] {
                    v.push(Vector3::new(x, y, z) * 10.0);
                }
            }
        }
        v
    }

    fn at(t: [f64; 3]) -> Pose {
        Pose::new(Matrix3::identity(), Vector3::from(t))
    }

    #[test]
    fn capped_mssd_equals_mssd_below_the_cap_and_is_infinite_above() {
        let pts = cube();
        let gt = at([0.0, 0.0, 500.0]);
        let est = Pose::new(
            axis_angle(&Vector3::z(), 0.05),
            Vector3::new(1.0, 0.0, 500.0),
        );
        let exact = metrics::mssd(&est, &gt, &pts, &[]).unwrap();
        let e = capped_error(MatrixError::Mssd, &est, &gt, &pts, &[], 100.0).unwrap();
        assert!((e - exact).abs() < 1e-12);
        let e = capped_error(MatrixError::Mssd, &est, &gt, &pts, &[], exact * 0.99).unwrap();
        assert!(e.is_infinite());
    }

    #[test]
    fn mspd_is_the_largest_pixel_shift_up_to_the_symmetries() {
        let pts = cube();
        let k = Matrix3::new(1000.0, 0.0, 320.0, 0.0, 1000.0, 256.0, 0.0, 0.0, 1.0);
        let gt = at([0.0, 0.0, 500.0]);
        // A 1 mm shift along x at 490–510 mm depth moves points by 1000/490 px at most.
        let est = at([1.0, 0.0, 500.0]);
        let e = capped_error(MatrixError::Mspd(k), &est, &gt, &pts, &[], 50.0).unwrap();
        assert!((e - 1000.0 / 490.0).abs() < 1e-9, "{e}");
        // A quarter turn about z maps the cube onto itself: forgiven only with that symmetry.
        let turn = Pose::new(
            axis_angle(&Vector3::z(), std::f64::consts::FRAC_PI_2),
            Vector3::zeros(),
        );
        let est = gt.compose(&turn);
        let without = capped_error(MatrixError::Mspd(k), &est, &gt, &pts, &[], 50.0).unwrap();
        let with = capped_error(
            MatrixError::Mspd(k),
            &est,
            &gt,
            &pts,
            &[Pose::identity(), turn],
            50.0,
        )
        .unwrap();
        assert!(without > 30.0 && with < 1e-9, "{without} {with}");
    }

    #[test]
    fn far_pairs_are_pruned_to_infinity_and_near_ones_kept() {
        let pts = cube();
        let gts = [at([0.0, 0.0, 500.0]), at([200.0, 0.0, 500.0])];
        let ests = [at([0.5, 0.0, 500.0])];
        let m = error_matrix(
            MatrixError::Table(ErrorType::Add),
            &ests,
            &gts,
            &pts,
            &[],
            10.0,
        )
        .unwrap();
        assert!((m[0][0] - 0.5).abs() < 1e-12 && m[0][1].is_infinite());
    }

    #[test]
    fn no_points_or_a_bad_cap_are_errors() {
        let p = [at([0.0; 3])];
        assert!(error_matrix(MatrixError::Mssd, &p, &p, &[], &[], 1.0).is_err());
        assert!(error_matrix(MatrixError::Mssd, &p, &p, &cube(), &[], f64::NAN).is_err());
    }
}
