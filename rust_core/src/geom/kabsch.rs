//! Weighted Kabsch (Umeyama without scale): the rigid transform minimising Σ wᵢ‖R·srcᵢ + t − dstᵢ‖².

use crate::error::{CoreError, Result};
use crate::geom::transform::Pose;
use nalgebra::{Matrix3, Vector3};

/// Relative size of the second singular value of the cross-covariance below which the point
/// sets are treated as collinear: the rotation about that line would be arbitrary.
const DEGENERATE: f64 = 1e-10;

/// Rigid transform mapping `src` onto `dst` (least squares, optional non-negative weights).
///
/// Errors on fewer than 3 pairs, length mismatch, non-finite values, zero total weight, or
/// collinear/coincident point sets.
pub fn kabsch(src: &[Vector3<f64>], dst: &[Vector3<f64>], weights: Option<&[f64]>) -> Result<Pose> {
    check_pairs(src, dst, weights)?;
    let (cs, cd) = weighted_centroids(src, dst, weights)?;
    let mut h = Matrix3::zeros();
    for i in 0..src.len() {
        h += (src[i] - cs) * (dst[i] - cd).transpose() * weight_at(weights, i);
    }
    let r = rotation_of_covariance(&h)?;
    Ok(Pose::new(r, cd - r * cs))
}

/// [`kabsch`], or where `src` is collinear (the keypoints of a part with a continuous symmetry all
/// lie on its axis) the smallest rotation that turns src's line onto dst's: the turn about the
/// line is the symmetry, so any one will do. Errors as [`kabsch`] on coincident or collinear `dst`.
pub fn rigid_fit(
    src: &[Vector3<f64>],
    dst: &[Vector3<f64>],
    weights: Option<&[f64]>,
) -> Result<Pose> {
    check_pairs(src, dst, weights)?; // the line fallback indexes the weights by src
    kabsch(src, dst, weights).or_else(|e| match line_direction(src, weights) {
        Some((_, true)) => line_fit(src, dst, weights),
        _ => Err(e),
    })
}

/// The principal direction of a point set's weighted scatter, and whether the set is collinear
/// (its second principal spread below [`DEGENERATE`] of the first); None for coincident points.
fn line_direction(pts: &[Vector3<f64>], weights: Option<&[f64]>) -> Option<(Vector3<f64>, bool)> {
    let (c, _) = weighted_centroids(pts, pts, weights).ok()?;
    let mut s = Matrix3::zeros();
    for (i, p) in pts.iter().enumerate() {
        s += (p - c) * (p - c).transpose() * weight_at(weights, i);
    }
    let e = s.symmetric_eigen();
    let mut order: Vec<usize> = (0..3).collect();
    order.sort_by(|&a, &b| e.eigenvalues[b].total_cmp(&e.eigenvalues[a]));
    let (l0, l1) = (e.eigenvalues[order[0]], e.eigenvalues[order[1]]);
    if l0.is_nan() || l0 <= 0.0 {
        return None;
    }
    Some((
        e.eigenvectors.column(order[0]).into_owned(),
        l1 < DEGENERATE * l0,
    ))
}

/// The smallest rotation taking collinear `src`'s line onto `dst`'s principal line, ordered alike.
fn line_fit(src: &[Vector3<f64>], dst: &[Vector3<f64>], weights: Option<&[f64]>) -> Result<Pose> {
    check_pairs(src, dst, weights)?;
    let (cs, cd) = weighted_centroids(src, dst, weights)?;
    let (Some((a, _)), Some((mut b, _))) =
        (line_direction(src, weights), line_direction(dst, weights))
    else {
        return Err(CoreError::input("dst", "points are coincident"));
    };
    let order: f64 = (0..src.len())
        .map(|i| (src[i] - cs).dot(&a) * (dst[i] - cd).dot(&b) * weight_at(weights, i))
        .sum();
    if order < 0.0 {
        b = -b;
    }
    let r = nalgebra::Rotation3::rotation_between(&a, &b)
        .map(|r| r.into_inner())
        .unwrap_or_else(|| {
            // Opposite directions: a half turn about any axis perpendicular to a.
            let p = if a.x.abs() < 0.9 {
                Vector3::x()
            } else {
                Vector3::y()
            };
            let n = a.cross(&p).normalize();
            Matrix3::identity() * -1.0 + 2.0 * n * n.transpose()
        });
    Ok(Pose::new(r, cd - r * cs))
}

fn check_pairs(src: &[Vector3<f64>], dst: &[Vector3<f64>], weights: Option<&[f64]>) -> Result<()> {
    if src.len() != dst.len() {
        return Err(CoreError::input(
            "dst",
            format!(
                "{} source points but {} destination points",
                src.len(),
                dst.len()
            ),
        ));
    }
    if src.len() < 3 {
        return Err(CoreError::input("src", "need at least 3 point pairs"));
    }
    if let Some(w) = weights {
        if w.len() != src.len() {
            return Err(CoreError::input(
                "weights",
                "one weight per point pair required",
            ));
        }
        if w.iter().any(|v| !v.is_finite() || *v < 0.0) {
            return Err(CoreError::input(
                "weights",
                "weights must be finite and >= 0",
            ));
        }
    }
    Ok(())
}

/// Weight of pair `i`: 1 when unweighted.
fn weight_at(weights: Option<&[f64]>, i: usize) -> f64 {
    weights.map_or(1.0, |w| w[i])
}

/// Weighted centroids of `src` and `dst`; errors on zero total weight or non-finite points.
fn weighted_centroids(
    src: &[Vector3<f64>],
    dst: &[Vector3<f64>],
    weights: Option<&[f64]>,
) -> Result<(Vector3<f64>, Vector3<f64>)> {
    let mut wsum = 0.0;
    let mut cs = Vector3::zeros();
    let mut cd = Vector3::zeros();
    for i in 0..src.len() {
        let w = weight_at(weights, i);
        wsum += w;
        cs += src[i] * w;
        cd += dst[i] * w;
    }
    if wsum.is_nan() || wsum <= 0.0 {
        return Err(CoreError::input("weights", "total weight is zero"));
    }
    if !(cs.iter().chain(cd.iter()).all(|v| v.is_finite())) {
        return Err(CoreError::input("src", "non-finite coordinates"));
    }
    cs /= wsum;
    cd /= wsum;
    Ok((cs, cd))
}

/// The proper rotation maximising tr(R·H) for the cross-covariance `h`; errors when the point
/// sets are collinear or coincident.
fn rotation_of_covariance(h: &Matrix3<f64>) -> Result<Matrix3<f64>> {
    let svd = h.svd(true, true);
    let (u, vt) = match (svd.u, svd.v_t) {
        (Some(u), Some(vt)) => (u, vt),
        _ => return Err(CoreError::input("src", "SVD failed")),
    };
    let mut sv = svd.singular_values;
    sv.as_mut_slice().sort_by(|a, b| b.total_cmp(a));
    if sv[0].is_nan() || sv[0] <= 0.0 || sv[1] < DEGENERATE * sv[0] {
        return Err(CoreError::input(
            "src",
            "points are collinear or coincident",
        ));
    }
    // Reflection guard: flip the axis of the smallest singular value if det < 0.
    let v = vt.transpose();
    let mut d = Matrix3::identity();
    if (v * u.transpose()).determinant() < 0.0 {
        // nalgebra does not sort singular values; find the smallest one's column.
        let (imin, _) =
            svd.singular_values
                .iter()
                .enumerate()
                .fold(
                    (0, f64::INFINITY),
                    |acc, (i, &s)| if s < acc.1 { (i, s) } else { acc },
                );
        d[(imin, imin)] = -1.0;
    }
    Ok(v * d * u.transpose())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geom::transform::Rng;

    fn random_cloud(rng: &mut Rng, n: usize, scale: f64) -> Vec<Vector3<f64>> {
        (0..n)
            .map(|_| Vector3::new(rng.normal(), rng.normal(), rng.normal()) * scale)
            .collect()
    }

    #[test]
    fn rigid_fit_refuses_weights_of_the_wrong_length_on_a_collinear_set() {
        // Found by the `geometry` fuzz target: the collinear fallback indexed the weights by src.
        let line: Vec<_> = (0..4)
            .map(|i| Vector3::new(f64::from(i), 0.0, 0.0))
            .collect();
        let err = rigid_fit(&line, &line, Some(&[1.0])).unwrap_err();
        assert!(err.to_string().contains("weights"), "{err}");
    }

    #[test]
    fn recovers_random_rigid_transforms_to_1e9() {
        let mut rng = Rng::new(42);
        for trial in 0..200 {
            let n = 3 + trial % 20;
            let src = random_cloud(&mut rng, n, 50.0);
            let truth = Pose::new(
                rng.rotation(),
                Vector3::new(rng.normal(), rng.normal(), rng.normal()) * 300.0,
            );
            let dst: Vec<_> = src.iter().map(|p| truth.apply(p)).collect();
            let est = kabsch(&src, &dst, None).unwrap();
            assert!((est.r - truth.r).abs().max() < 1e-9, "trial {trial}");
            assert!((est.t - truth.t).abs().max() < 1e-9, "trial {trial}");
            assert!((est.r.determinant() - 1.0).abs() < 1e-9);
        }
    }

    #[test]
    fn weights_ignore_zero_weighted_outliers() {
        let mut rng = Rng::new(5);
        let src = random_cloud(&mut rng, 10, 30.0);
        let truth = Pose::new(rng.rotation(), Vector3::new(1.0, 2.0, 3.0));
        let mut dst: Vec<_> = src.iter().map(|p| truth.apply(p)).collect();
        dst[0] += Vector3::new(100.0, 0.0, 0.0);
        let mut w = vec![1.0; 10];
        w[0] = 0.0;
        let est = kabsch(&src, &dst, Some(&w)).unwrap();
        assert!((est.r - truth.r).abs().max() < 1e-9);
    }

    #[test]
    fn planar_point_sets_still_give_a_proper_rotation() {
        // Three points are coplanar; the reflection guard must keep det = +1.
        let src = vec![
            Vector3::new(0.0, 0.0, 0.0),
            Vector3::new(10.0, 0.0, 0.0),
            Vector3::new(0.0, 20.0, 0.0),
        ];
        let truth = Pose::new(
            crate::geom::transform::axis_angle(&Vector3::new(1.0, 1.0, 0.0), 2.5),
            Vector3::new(5.0, 5.0, 5.0),
        );
        let dst: Vec<_> = src.iter().map(|p| truth.apply(p)).collect();
        let est = kabsch(&src, &dst, None).unwrap();
        assert!((est.r - truth.r).abs().max() < 1e-9);
        assert!((est.r.determinant() - 1.0).abs() < 1e-12);
    }

    #[test]
    fn degenerate_inputs_are_errors() {
        let line: Vec<_> = (0..5).map(|i| Vector3::new(i as f64, 0.0, 0.0)).collect();
        assert!(kabsch(&line, &line, None).is_err());
        let same = vec![Vector3::new(1.0, 1.0, 1.0); 4];
        assert!(kabsch(&same, &same, None).is_err());
        let two = vec![Vector3::zeros(), Vector3::x()];
        assert!(kabsch(&two, &two, None).is_err());
        let mut rng = Rng::new(1);
        let a = random_cloud(&mut rng, 4, 1.0);
        assert!(kabsch(&a, &a[..3], None).is_err());
        let mut nan = a.clone();
        nan[2].y = f64::NAN;
        assert!(kabsch(&a, &nan, None).is_err());
        assert!(kabsch(&a, &a, Some(&[0.0; 4])).is_err());
        assert!(kabsch(&a, &a, Some(&[1.0, -1.0, 1.0, 1.0])).is_err());
    }

    #[test]
    fn collinear_sources_are_fitted_up_to_the_turn_about_their_line() {
        let line: Vec<_> = (0..5)
            .map(|i| Vector3::new(0.0, 0.0, i as f64 * 10.0 - 20.0))
            .collect();
        let mut rng = Rng::new(9);
        for _ in 0..20 {
            let truth = Pose::new(rng.rotation(), Vector3::new(1.0, -2.0, 300.0));
            let dst: Vec<_> = line.iter().map(|p| truth.apply(p)).collect();
            let est = rigid_fit(&line, &dst, None).unwrap();
            for (p, q) in line.iter().zip(&dst) {
                assert!((est.apply(p) - q).norm() < 1e-9); // every point, in order
            }
            assert!((est.r.determinant() - 1.0).abs() < 1e-12);
        }
        // Not collinear: the same as kabsch. Collinear targets of a spread source: still an error.
        let a = random_cloud(&mut rng, 6, 20.0);
        let moved: Vec<_> = a.iter().map(|p| p + Vector3::x()).collect();
        assert_eq!(
            rigid_fit(&a, &moved, None).unwrap(),
            kabsch(&a, &moved, None).unwrap()
        );
        assert!(rigid_fit(&a[..5], &line, None).is_err());
        let same = vec![Vector3::new(1.0, 1.0, 1.0); 4];
        assert!(rigid_fit(&same, &same, None).is_err());
    }
}
