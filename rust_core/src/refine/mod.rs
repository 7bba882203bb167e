//! Depth refinement: each estimated pose polished against the sensor depth of every view along
//! the camera rays (projective point-to-plane ICP, as in KinectFusion).
//!
//! Why besides the fused-cloud ICP: a stereo sensor errs along its rays, and the cloud ICP pairs
//! each measured point with its *nearest* model point, which on a thin part is often another face
//! than the one the ray hit, so the part slides. Here the model is rendered at the current pose in
//! each view; a pixel pairs its measured point with the rendered surface point on the same ray, is
//! used only while the two depths agree within `tau`, and pulls along the rendered face's normal
//! (Tukey-weighted). `tau` shrinks from `tau_start` to `tau_end`. A part lying on or under another
//! needs no occlusion model: where the other is seen, the measured depth is outside the band.
//!
//! With a grey image per view and `edge_weight` > 0, the rendered outline is pulled too: each
//! contour pixel of the rendered part (not hidden by a nearer measured surface) against the
//! nearest image edge along the contour's normal (`edges::Gradient::nearest_edge`), a Tukey-
//! weighted offset in pixels, one Gauss-Newton system with the depth residuals. Depth fixes the
//! part along the rays; the outline fixes it across them, where stereo blurred over its blocks is
//! weakest (measured from the true pose on sensor depth: 0.52 mm / 1.23 deg -> 0.25 / 0.72).
//! With `crease_weight` > 0 the rendered creases (faces turned apart by more than
//! `search_crease_deg`, away from the outline) are pulled onto image edges the same way: a flat
//! part's outline can be held by its neighbours' edges while it slides along its long axis, and
//! the rim of its hole and its bends are what stop it.
//! Tried and left out (on the tuning scenes): occlusion by the scene's other estimates (no
//! better, and a wrong estimate overlapping a correct one blanked it out); dropping pixels within
//! 1-3 px of the rendered silhouette or depth steps (worse: the thin side faces, only a few pixels
//! wide, are what fixes the part sideways).

mod accumulate;
mod creases;
mod mesh;
mod outline;
mod params;
mod search;
mod solve;
#[cfg(test)]
mod tests;

pub use mesh::Mesh;
pub use params::DepthRefineParams;

use crate::error::{CoreError, Result};
use crate::geom::camera::Camera;
use crate::geom::edges::Gradient;
use crate::geom::transform::{check_pose, Pose};
use rayon::prelude::*;

/// One view: its camera, its sensor depth (planar z, mm, row-major, 0 = no measurement) and,
/// for the silhouette term, its grey image (same size, any scale of grey levels).
pub struct DepthView<'a> {
    pub cam: &'a Camera,
    pub width: usize,
    pub height: usize,
    pub depth: &'a [f32],
    pub gray: Option<&'a [f32]>,
}

#[derive(Debug, Clone, PartialEq)]
pub struct Refined {
    pub pose: Pose,
    /// Whether the pose was refined (enough agreeing pixels throughout); otherwise `pose` is the input.
    pub success: bool,
    /// Pixels with non-zero weight in the last iteration, and their weighted RMS residual (mm).
    pub pixels: usize,
    pub rmse: f64,
    /// Contour pixels of the silhouette term with non-zero weight in the last iteration.
    pub edges: usize,
    pub iterations: usize,
    /// With the turn search on (turns or shifts) or `turns` given: the kept pose's `support` within
    /// `tau_end`, also where the pixel gate skipped the search; None when neither or the pose failed.
    pub support: Option<f64>,
}

/// Refines every pose of `poses` (model-to-world) against the views' depth (and, with
/// `edge_weight` > 0, their grey images' edges), each on its own.
pub fn refine_depth(
    mesh: &Mesh,
    views: &[DepthView],
    poses: &[Pose],
    p: &DepthRefineParams,
) -> Result<Vec<Refined>> {
    refine_depth_turned(mesh, views, poses, p, &[])
}

/// `refine_depth`, each pose also refined from itself composed with each of `turns` (model-frame
/// transforms: a part nearly of revolution turned about its axis, which its keypoints cannot
/// fix); the refinement best supported within `tau_end` is kept, the pose's own on ties.
pub fn refine_depth_turned(
    mesh: &Mesh,
    views: &[DepthView],
    poses: &[Pose],
    p: &DepthRefineParams,
    turns: &[Pose],
) -> Result<Vec<Refined>> {
    p.validate()?;
    check_views(views)?;
    for (i, q) in poses.iter().enumerate() {
        check_pose(q, &format!("poses[{i}]"))?;
    }
    for (i, q) in turns.iter().enumerate() {
        check_pose(q, &format!("turns[{i}]"))?;
    }
    let grads = gradients(views, p);
    Ok(poses
        .par_iter()
        .map(|start| search::refine_turned(mesh, views, &grads, start, p, turns))
        .collect())
}

/// Error unless every view's depth (and grey image) has width x height values.
fn check_views(views: &[DepthView]) -> Result<()> {
    for (i, v) in views.iter().enumerate() {
        if v.width == 0 || v.height == 0 || v.depth.len() != v.width * v.height {
            return Err(CoreError::input(
                format!("views[{i}].depth"),
                format!(
                    "{} values for a {}x{} image",
                    v.depth.len(),
                    v.width,
                    v.height
                ),
            ));
        }
        if let Some(g) = v.gray {
            if g.len() != v.width * v.height {
                return Err(CoreError::input(
                    format!("views[{i}].gray"),
                    format!(
                        "{} values for a {}x{} depth image",
                        g.len(),
                        v.width,
                        v.height
                    ),
                ));
            }
        }
    }
    Ok(())
}

/// Each view's image gradient where the silhouette term needs it (a grey image, edge_weight > 0).
fn gradients(views: &[DepthView], p: &DepthRefineParams) -> Vec<Option<Gradient>> {
    views
        .par_iter()
        .map(|v| {
            v.gray
                .filter(|_| p.edge_weight > 0.0)
                .map(|g| Gradient::new(g, v.width, v.height, p.edge_sigma_px))
        })
        .collect()
}
