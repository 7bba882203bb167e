//! Fuzz bytes to the core's input types: mostly plausible values (so the fuzzer reaches the
//! algorithms' depths), with NaN, ±∞, zero, huge and tiny values mixed in.

use crate::geom::transform::{exp_so3, Pose};
use arbitrary::Unstructured;
use nalgebra::{Matrix3, Vector3};

pub struct Src<'a>(Unstructured<'a>);

impl<'a> Src<'a> {
    pub fn new(data: &'a [u8]) -> Self {
        Src(Unstructured::new(data))
    }
    pub fn byte(&mut self) -> u8 {
        self.0.arbitrary().unwrap_or(0)
    }
    pub fn flag(&mut self) -> bool {
        self.byte() & 1 == 1
    }
    /// A count in 0..=max.
    pub fn count(&mut self, max: usize) -> usize {
        self.0.int_in_range(0..=max).unwrap_or(0)
    }
    /// A number: one of the special values one time in eight, else a plausible one (mm, px).
    pub fn num(&mut self) -> f64 {
        let raw: i16 = self.0.arbitrary().unwrap_or(0);
        match self.byte() {
            0 => f64::NAN,
            1 => f64::INFINITY,
            2 => f64::NEG_INFINITY,
            3 => 0.0,
            4 => 1e300,
            5 => -1e-300,
            6 => f64::from_bits(self.0.arbitrary().unwrap_or(0)),
            7..=31 => f64::from(raw) / 4096.0,
            _ => f64::from(raw) / 32.0,
        }
    }
    pub fn vec3(&mut self) -> Vector3<f64> {
        Vector3::new(self.num(), self.num(), self.num())
    }
    pub fn vecs(&mut self, max: usize) -> Vec<Vector3<f64>> {
        let n = self.count(max);
        (0..n).map(|_| self.vec3()).collect()
    }
    pub fn nums(&mut self, max: usize) -> Vec<f64> {
        let n = self.count(max);
        (0..n).map(|_| self.num()).collect()
    }
    /// A pose: a rotation from an axis-angle mostly, else any 3x3 matrix.
    pub fn pose(&mut self) -> Pose {
        let r = if self.byte() < 224 {
            exp_so3(&self.vec3())
        } else {
            Matrix3::from_fn(|_, _| self.num())
        };
        Pose::new(r, self.vec3() * 100.0)
    }
    /// Intrinsics near a real camera's, or any 3x3 matrix one time in eight.
    pub fn intrinsics(&mut self) -> Matrix3<f64> {
        if self.byte() < 32 {
            return Matrix3::from_fn(|_, _| self.num());
        }
        let f = 50.0 + f64::from(self.byte()) * 4.0;
        Matrix3::new(f, 0.0, 16.0, 0.0, f, 12.0, 0.0, 0.0, 1.0)
    }
}
