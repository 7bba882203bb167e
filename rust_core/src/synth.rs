//! Synthetic multi-view scenes for the tests: cameras on a cone above the objects, Gaussian
//! heatmaps at the projected keypoints and keypoint votes with a given outlier ratio.

// Test code: a scene or scenario reads best whole, so the length limit does not apply here.
#![allow(clippy::too_many_lines)]

use crate::geom::camera::Camera;
use crate::geom::transform::{Pose, Rng};
use crate::pose::fusion::{Candidate, CropBox, Detection, Heatmaps};
use crate::pose::icp::tests::bracket;
use nalgebra::{Matrix3, Vector3};

pub struct Model {
    pub points: Vec<Vector3<f64>>,
    pub normals: Vec<Vector3<f64>>,
    /// 10 farthest-point keypoints and the centre last.
    pub keypoints: Vec<Vector3<f64>>,
}

pub fn model(rng: &mut Rng) -> Model {
    let (points, normals) = bracket(rng, 1.5);
    let mut kps = vec![points[0]];
    let mut dmin: Vec<f64> = points.iter().map(|p| (p - kps[0]).norm()).collect();
    while kps.len() < 10 {
        let (i, _) = dmin
            .iter()
            .enumerate()
            .fold((0, -1.0), |a, (i, &d)| if d > a.1 { (i, d) } else { a });
        kps.push(points[i]);
        for (j, p) in points.iter().enumerate() {
            dmin[j] = dmin[j].min((p - points[i]).norm());
        }
    }
    let centre = points.iter().sum::<Vector3<f64>>() / points.len() as f64;
    kps.push(centre);
    Model {
        points,
        normals,
        keypoints: kps,
    }
}

/// `n` cameras 600 mm from `target`, 50° above the horizon, evenly spread in azimuth.
pub fn cameras(n: usize, target: Vector3<f64>) -> Vec<Camera> {
    let k = Matrix3::new(600.0, 0.0, 320.0, 0.0, 600.0, 240.0, 0.0, 0.0, 1.0);
    (0..n)
        .map(|i| {
            let az = i as f64 / n as f64 * std::f64::consts::TAU + 0.3;
            let el = 50f64.to_radians();
            let eye =
                target + Vector3::new(el.cos() * az.cos(), el.cos() * az.sin(), el.sin()) * 600.0;
            let z = (target - eye).normalize();
            let x = z.cross(&Vector3::z()).normalize();
            let y = z.cross(&x);
            let r_c2w = Matrix3::from_columns(&[x, y, z]);
            let c2w = Pose::new(r_c2w, eye);
            Camera::new(k, c2w.inverse(), Some((640, 480))).unwrap()
        })
        .collect()
}

pub struct SceneSpec {
    pub sigma_px: f64,
    pub vote_noise: f64,
    pub outlier_ratio: f64,
    pub pixels_per_view: usize,
}

impl Default for SceneSpec {
    fn default() -> Self {
        SceneSpec {
            sigma_px: 3.0,
            vote_noise: 1.0,
            outlier_ratio: 0.3,
            pixels_per_view: 120,
        }
    }
}

/// One detection per camera and object.
pub fn detections(
    rng: &mut Rng,
    cams: &[Camera],
    m: &Model,
    poses: &[Pose],
    spec: &SceneSpec,
) -> Vec<Detection<'static>> {
    let mut out = Vec::new();
    for (vi, cam) in cams.iter().enumerate() {
        for gt in poses {
            let kc: Vec<Vector3<f64>> = m
                .keypoints
                .iter()
                .map(|o| cam.w2c.apply(&gt.apply(o)))
                .collect();
            let uv: Vec<_> = kc.iter().map(|p| cam.project_cam(p).unwrap()).collect();
            let (mut u0, mut v0, mut u1, mut v1) = (f64::MAX, f64::MAX, f64::MIN, f64::MIN);
            for q in &uv {
                u0 = u0.min(q.x);
                v0 = v0.min(q.y);
                u1 = u1.max(q.x);
                v1 = v1.max(q.y);
            }
            let s = 2.0;
            let (x0, y0) = ((u0 - 25.0).floor(), (v0 - 25.0).floor());
            let w = ((u1 + 25.0 - x0) / s).ceil() as usize;
            let h = ((v1 + 25.0 - y0) / s).ceil() as usize;
            let crop = CropBox {
                x0,
                y0,
                sx: s,
                sy: s,
            };
            let mut data = vec![0f32; m.keypoints.len() * h * w];
            for (k, q) in uv.iter().enumerate() {
                for b in 0..h {
                    for a in 0..w {
                        let u = x0 + (a as f64 + 0.5) * s - 0.5;
                        let v = y0 + (b as f64 + 0.5) * s - 0.5;
                        let d2 = (u - q.x).powi(2) + (v - q.y).powi(2);
                        data[k * h * w + b * w + a] =
                            (-d2 / (2.0 * spec.sigma_px.powi(2))).exp() as f32;
                    }
                }
            }
            let heatmaps = Heatmaps::new(m.keypoints.len(), h, w, data, crop).unwrap();
            // Visible surface points → pixels (one per pixel), subsampled.
            let eye = cam.c2w().t;
            let mut seen = std::collections::HashSet::new();
            let mut pix = Vec::new();
            for (p, n) in m.points.iter().zip(&m.normals) {
                let pw = gt.apply(p);
                if (gt.r * n).dot(&(eye - pw)) <= 0.0 {
                    continue;
                }
                let Some(q) = cam.project(&pw) else { continue };
                let (u, v) = (q.x.round(), q.y.round());
                if !(0.0..640.0).contains(&u) || !(0.0..480.0).contains(&v) {
                    continue;
                }
                let idx = v as u32 * 640 + u as u32;
                if seen.insert(idx) {
                    pix.push((idx, cam.w2c.apply(&pw)));
                }
            }
            let step = (pix.len() / spec.pixels_per_view).max(1);
            let mut candidates = Vec::new();
            let centre_c = kc[kc.len() - 1];
            for &(idx, src) in pix.iter().step_by(step) {
                for (k, p) in kc.iter().enumerate() {
                    let vote = if rng.uniform() < spec.outlier_ratio {
                        centre_c
                            + Vector3::new(
                                rng.uniform() - 0.5,
                                rng.uniform() - 0.5,
                                rng.uniform() - 0.5,
                            ) * 120.0
                    } else {
                        p + Vector3::new(rng.normal(), rng.normal(), rng.normal()) * spec.vote_noise
                    };
                    candidates.push(Candidate {
                        kp: k,
                        p: vote,
                        pixel: idx,
                        src,
                    });
                }
            }
            out.push(Detection {
                view: vi,
                heatmaps,
                candidates,
            });
        }
    }
    out
}

/// A pose of the bracket lying in the bin at `t`, rotated by `yaw` about world z.
pub fn pose(yaw: f64, t: Vector3<f64>) -> Pose {
    let r = crate::geom::transform::axis_angle(&Vector3::z(), yaw)
        * crate::geom::transform::axis_angle(&Vector3::x(), 0.4);
    Pose::new(r, t)
}
