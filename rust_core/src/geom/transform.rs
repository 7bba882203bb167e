//! Rigid transforms, a small seeded RNG and input checks shared by the pose-estimation modules.
//!
//! Units are millimetres. A [`Pose`] maps points of its source frame into its target frame:
//! `x_target = R · x_source + t` (e.g. a model-to-world pose, or BOP's `T_w2c`).

use crate::error::{CoreError, Result};
use nalgebra::{Matrix3, Matrix4, Rotation3, Vector3};

/// A rigid transform `x ↦ R·x + t`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pose {
    pub r: Matrix3<f64>,
    pub t: Vector3<f64>,
}

impl Default for Pose {
    fn default() -> Self {
        Pose::identity()
    }
}

impl Pose {
    pub fn new(r: Matrix3<f64>, t: Vector3<f64>) -> Self {
        Pose { r, t }
    }
    pub fn identity() -> Self {
        Pose {
            r: Matrix3::identity(),
            t: Vector3::zeros(),
        }
    }
    #[inline]
    pub fn apply(&self, p: &Vector3<f64>) -> Vector3<f64> {
        self.r * p + self.t
    }
    /// The inverse, assuming `r` is a rotation (transpose instead of a general inverse).
    pub fn inverse(&self) -> Pose {
        let rt = self.r.transpose();
        Pose {
            r: rt,
            t: -(rt * self.t),
        }
    }
    /// `self ∘ other`: first `other`, then `self`.
    pub fn compose(&self, other: &Pose) -> Pose {
        Pose {
            r: self.r * other.r,
            t: self.r * other.t + self.t,
        }
    }
    pub fn to_matrix4(&self) -> Matrix4<f64> {
        let mut m = Matrix4::identity();
        m.fixed_view_mut::<3, 3>(0, 0).copy_from(&self.r);
        m.fixed_view_mut::<3, 1>(0, 3).copy_from(&self.t);
        m
    }
    pub fn from_matrix4(m: &Matrix4<f64>) -> Pose {
        Pose {
            r: m.fixed_view::<3, 3>(0, 0).into_owned(),
            t: m.fixed_view::<3, 1>(0, 3).into_owned(),
        }
    }
    pub fn is_finite(&self) -> bool {
        self.r.iter().all(|v| v.is_finite()) && self.t.iter().all(|v| v.is_finite())
    }
}

/// Rotation angle of `R` in radians. atan2 of the skew and trace parts instead of acos of the
/// trace alone: acos loses half the digits near 0 (1e-8 rad floor), atan2 does not.
pub fn rotation_angle(r: &Matrix3<f64>) -> f64 {
    let s = Vector3::new(
        r[(2, 1)] - r[(1, 2)],
        r[(0, 2)] - r[(2, 0)],
        r[(1, 0)] - r[(0, 1)],
    )
    .norm();
    let c = r.trace() - 1.0;
    s.atan2(c)
}

/// Angle between two rotations in radians.
pub fn rotation_distance(a: &Matrix3<f64>, b: &Matrix3<f64>) -> f64 {
    rotation_angle(&(a.transpose() * b))
}

/// Rotation about a unit axis (Rodrigues); a zero axis gives the identity.
pub fn axis_angle(axis: &Vector3<f64>, angle: f64) -> Matrix3<f64> {
    match nalgebra::Unit::try_new(*axis, 1e-12) {
        Some(u) => *Rotation3::from_axis_angle(&u, angle).matrix(),
        None => Matrix3::identity(),
    }
}

/// Exponential map of a rotation vector.
pub fn exp_so3(w: &Vector3<f64>) -> Matrix3<f64> {
    *Rotation3::new(*w).matrix()
}

/// Nearest rotation to a 3×3 matrix (SVD projection), so that slightly non-orthogonal inputs
/// (rounded JSON, float32) do not accumulate drift.
pub fn orthonormalize(m: &Matrix3<f64>) -> Matrix3<f64> {
    let svd = m.svd(true, true);
    match (svd.u, svd.v_t) {
        (Some(u), Some(vt)) => {
            let mut d = Matrix3::identity();
            if (u * vt).determinant() < 0.0 {
                d[(2, 2)] = -1.0;
            }
            u * d * vt
        }
        _ => *m,
    }
}

/// Deterministic SplitMix64 generator: tiny, fast, and good enough for sampling. One instance is
/// derived per RANSAC iteration from `(seed, index)`, which makes parallel runs reproducible
/// regardless of how rayon schedules them.
#[derive(Debug, Clone)]
pub struct Rng(u64);

impl Rng {
    pub fn new(seed: u64) -> Self {
        let mut r = Rng(seed ^ 0x5851_F42D_4C95_7F2D);
        r.next_u64();
        r
    }
    /// A generator for stream `index` of `seed`, independent of other streams.
    pub fn stream(seed: u64, index: u64) -> Self {
        Rng::new(
            seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ index.wrapping_add(0xD1B5_4A32_D192_ED03),
        )
    }
    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }
    /// Uniform in [0, 1).
    pub fn uniform(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
    }
    /// Uniform integer in `0..n` (`n > 0`).
    pub fn below(&mut self, n: usize) -> usize {
        ((self.uniform() * n as f64) as usize).min(n.saturating_sub(1))
    }
    /// Standard normal (Box–Muller).
    pub fn normal(&mut self) -> f64 {
        let u1 = self.uniform().max(1e-300);
        let u2 = self.uniform();
        (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
    }
    /// A uniformly distributed random rotation (from a uniform unit quaternion).
    pub fn rotation(&mut self) -> Matrix3<f64> {
        let q =
            nalgebra::Quaternion::new(self.normal(), self.normal(), self.normal(), self.normal());
        let uq = nalgebra::UnitQuaternion::from_quaternion(q);
        *uq.to_rotation_matrix().matrix()
    }
}

/// Checks that a flat array has `n·3` finite values and returns it as points.
pub fn points3(data: &[f64], field: &str) -> Result<Vec<Vector3<f64>>> {
    if !data.len().is_multiple_of(3) {
        return Err(CoreError::input(
            field,
            format!("expected N×3 values, got {}", data.len()),
        ));
    }
    if let Some(i) = data.iter().position(|v| !v.is_finite()) {
        return Err(CoreError::input(
            field,
            format!("non-finite value at flat index {i}"),
        ));
    }
    Ok(data
        .chunks_exact(3)
        .map(|c| Vector3::new(c[0], c[1], c[2]))
        .collect())
}

/// Error unless every coordinate of every point is finite.
pub fn check_finite(points: &[Vector3<f64>], field: &str) -> Result<()> {
    match points.iter().position(|p| !p.iter().all(|v| v.is_finite())) {
        Some(i) => Err(CoreError::input(field, format!("point {i} is not finite"))),
        None => Ok(()),
    }
}

/// Error unless the pose is finite and its rotation is orthonormal with det +1 (tolerance 1e-3,
/// loose enough for float32 round trips).
pub fn check_pose(p: &Pose, field: &str) -> Result<()> {
    if !p.is_finite() {
        return Err(CoreError::input(field, "pose has non-finite values"));
    }
    let e = (p.r.transpose() * p.r - Matrix3::identity()).abs().max();
    if e > 1e-3 || p.r.determinant() < 0.0 {
        return Err(CoreError::input(field, "R is not a rotation matrix"));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn compose_with_inverse_is_identity() {
        let mut rng = Rng::new(1);
        let p = Pose::new(rng.rotation(), Vector3::new(1.0, -2.0, 3.0));
        let q = p.compose(&p.inverse());
        assert!((q.r - Matrix3::identity()).abs().max() < 1e-12);
        assert!(q.t.norm() < 1e-12);
    }

    #[test]
    fn rng_streams_are_reproducible_and_distinct() {
        let a: Vec<u64> = (0..4).map(|_| Rng::stream(7, 3).next_u64()).collect();
        assert!(a.windows(2).all(|w| w[0] == w[1]));
        assert_ne!(Rng::stream(7, 3).next_u64(), Rng::stream(7, 4).next_u64());
        let mut r = Rng::new(9);
        let mean: f64 = (0..20000).map(|_| r.uniform()).sum::<f64>() / 20000.0;
        assert!((mean - 0.5).abs() < 0.01);
    }

    #[test]
    fn random_rotations_are_proper() {
        let mut rng = Rng::new(3);
        for _ in 0..100 {
            let r = rng.rotation();
            assert!((r.determinant() - 1.0).abs() < 1e-12);
            assert!(check_pose(&Pose::new(r, Vector3::zeros()), "p").is_ok());
        }
    }

    #[test]
    fn points3_rejects_nan_and_ragged() {
        assert!(points3(&[1.0, 2.0], "x").is_err());
        assert!(points3(&[1.0, f64::NAN, 3.0], "x").is_err());
        assert_eq!(points3(&[1.0, 2.0, 3.0], "x").unwrap().len(), 1);
    }
}
