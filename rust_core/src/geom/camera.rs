//! Pinhole cameras in the OpenCV convention: x right, y down, z forward; pixel (u, v) = (column,
//! row) with the centre of pixel (0, 0) at (0.0, 0.0) (as in BOP: `depth[v, u]` is the z of the
//! point that projects to (u, v)). `T_w2c` maps world to camera: `x_c = R_w2c·x_w + t_w2c`.

use crate::error::{CoreError, Result};
use crate::geom::transform::{check_pose, Pose};
use nalgebra::{Matrix3, Vector2, Vector3};

#[derive(Debug, Clone, PartialEq)]
pub struct Camera {
    pub k: Matrix3<f64>,
    k_inv: Matrix3<f64>,
    pub w2c: Pose,
    c2w: Pose,
    /// Image size (width, height) in pixels where known; used to decide which views "see" a point.
    pub size: Option<(usize, usize)>,
}

impl Camera {
    /// Checks K (finite, invertible, last row 0 0 1) and the pose (a rotation).
    pub fn new(k: Matrix3<f64>, w2c: Pose, size: Option<(usize, usize)>) -> Result<Self> {
        if !k.iter().all(|v| v.is_finite()) {
            return Err(CoreError::input("K", "non-finite intrinsics"));
        }
        if (k[(2, 0)]).abs() > 1e-9 || (k[(2, 1)]).abs() > 1e-9 || (k[(2, 2)] - 1.0).abs() > 1e-9 {
            return Err(CoreError::input("K", "last row must be [0, 0, 1]"));
        }
        if k[(0, 0)] <= 0.0 || k[(1, 1)] <= 0.0 {
            return Err(CoreError::input("K", "focal lengths must be positive"));
        }
        let k_inv = k
            .try_inverse()
            .ok_or_else(|| CoreError::input("K", "not invertible"))?;
        check_pose(&w2c, "T_w2c")?;
        Ok(Camera {
            k,
            k_inv,
            w2c,
            c2w: w2c.inverse(),
            size,
        })
    }

    pub fn c2w(&self) -> &Pose {
        &self.c2w
    }

    /// Pixel coordinates of a camera-frame point, `None` behind (or on) the image plane.
    #[inline]
    pub fn project_cam(&self, pc: &Vector3<f64>) -> Option<Vector2<f64>> {
        if pc.z <= 1e-9 || !pc.z.is_finite() {
            return None;
        }
        let h = self.k * pc;
        Some(Vector2::new(h.x / h.z, h.y / h.z))
    }

    /// Pixel coordinates of a world point.
    #[inline]
    pub fn project(&self, pw: &Vector3<f64>) -> Option<Vector2<f64>> {
        self.project_cam(&self.w2c.apply(pw))
    }

    /// Whether the world point is in front of the camera and inside the image (if its size is known).
    pub fn sees(&self, pw: &Vector3<f64>) -> bool {
        match (self.project(pw), self.size) {
            (None, _) => false,
            (Some(_), None) => true,
            (Some(uv), Some((w, h))) => {
                uv.x >= -0.5 && uv.y >= -0.5 && uv.x <= w as f64 - 0.5 && uv.y <= h as f64 - 0.5
            }
        }
    }

    /// Camera-frame point at pixel (u, v) with planar depth z.
    #[inline]
    pub fn backproject_cam(&self, u: f64, v: f64, z: f64) -> Vector3<f64> {
        self.k_inv * Vector3::new(u * z, v * z, z)
    }

    pub fn to_world(&self, pc: &Vector3<f64>) -> Vector3<f64> {
        self.c2w.apply(pc)
    }
}

/// A masked depth map back-projected into the world: points and the flat pixel index
/// (`v·width + u`) each came from.
#[derive(Debug, Clone, Default)]
pub struct DepthCloud {
    pub points: Vec<Vector3<f64>>,
    pub pixels: Vec<u32>,
}

/// Back-projects every pixel with a finite depth in `(min_depth, max_depth)` (mm, planar z) and,
/// if a mask is given, a non-zero mask value. Depth 0 is "no measurement" as in BOP.
pub fn depth_to_world(
    cam: &Camera,
    depth: &[f64],
    width: usize,
    height: usize,
    mask: Option<&[bool]>,
    depth_range: (f64, f64),
) -> Result<DepthCloud> {
    let n = width
        .checked_mul(height)
        .ok_or_else(|| CoreError::input("depth", "image too large"))?;
    if depth.len() != n || n == 0 {
        return Err(CoreError::input(
            "depth",
            format!("expected {width}×{height} values, got {}", depth.len()),
        ));
    }
    if n > u32::MAX as usize {
        return Err(CoreError::input("depth", "image too large"));
    }
    if let Some(m) = mask {
        if m.len() != n {
            return Err(CoreError::input("mask", "mask and depth shapes differ"));
        }
    }
    let mut out = DepthCloud::default();
    for (i, &z) in depth.iter().enumerate() {
        if !(z.is_finite() && z > depth_range.0 && z < depth_range.1) {
            continue;
        }
        if let Some(m) = mask {
            if !m[i] {
                continue;
            }
        }
        let (u, v) = ((i % width) as f64, (i / width) as f64);
        out.points.push(cam.to_world(&cam.backproject_cam(u, v, z)));
        out.pixels.push(i as u32);
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geom::transform::Rng;

    pub(crate) fn test_camera(rng: &mut Rng) -> Camera {
        let k = Matrix3::new(600.0, 0.0, 320.0, 0.0, 610.0, 240.0, 0.0, 0.0, 1.0);
        let r = rng.rotation();
        Camera::new(
            k,
            Pose::new(r, Vector3::new(5.0, -3.0, 700.0)),
            Some((640, 480)),
        )
        .unwrap()
    }

    #[test]
    fn projection_inverts_backprojection() {
        let mut rng = Rng::new(11);
        let cam = test_camera(&mut rng);
        let pc = cam.backproject_cam(100.25, 300.5, 650.0);
        let pw = cam.to_world(&pc);
        let uv = cam.project(&pw).unwrap();
        assert!((uv.x - 100.25).abs() < 1e-9 && (uv.y - 300.5).abs() < 1e-9);
    }

    #[test]
    fn points_behind_the_camera_do_not_project() {
        let mut rng = Rng::new(12);
        let cam = test_camera(&mut rng);
        let behind = cam.to_world(&Vector3::new(0.0, 0.0, -10.0));
        assert!(cam.project(&behind).is_none());
        assert!(!cam.sees(&behind));
        assert!(cam.sees(&cam.to_world(&Vector3::new(0.0, 0.0, 500.0))));
        assert!(!cam.sees(&cam.to_world(&Vector3::new(5000.0, 0.0, 500.0))));
    }

    #[test]
    fn depth_to_world_respects_mask_and_invalid_depth() {
        let mut rng = Rng::new(13);
        let cam = test_camera(&mut rng);
        let depth = vec![500.0, 0.0, f64::NAN, 700.0, 800.0, 900.0];
        let mask = vec![true, true, true, false, true, true];
        let c = depth_to_world(&cam, &depth, 3, 2, Some(&mask), (0.0, 1e9)).unwrap();
        assert_eq!(c.pixels, vec![0, 4, 5]);
        // The point of pixel 4 = (u 1, v 1) lies on that pixel's ray at depth 800.
        let pc = cam.w2c.apply(&c.points[1]);
        assert!((pc.z - 800.0).abs() < 1e-9);
        let uv = cam.project(&c.points[1]).unwrap();
        assert!((uv.x - 1.0).abs() < 1e-9 && (uv.y - 1.0).abs() < 1e-9);
        assert!(depth_to_world(&cam, &depth, 4, 2, None, (0.0, 1e9)).is_err());
        assert!(depth_to_world(&cam, &depth, 3, 2, Some(&mask[..2]), (0.0, 1e9)).is_err());
    }

    #[test]
    fn bad_intrinsics_are_rejected() {
        let k = Matrix3::new(0.0, 0.0, 1.0, 0.0, 1.0, 1.0, 0.0, 0.0, 1.0);
        assert!(Camera::new(k, Pose::identity(), None).is_err());
        let mut k2 = Matrix3::identity();
        k2[(0, 0)] = f64::NAN;
        assert!(Camera::new(k2, Pose::identity(), None).is_err());
        let bad = Pose::new(Matrix3::identity() * 2.0, Vector3::zeros());
        assert!(Camera::new(Matrix3::identity(), bad, None).is_err());
    }
}
