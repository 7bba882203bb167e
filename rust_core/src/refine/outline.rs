//! The silhouette term: each rendered contour pixel against the nearest image edge along the
//! contour's normal. Depth fixes the part along the rays; the outline fixes it across them, where
//! the stereo depth, blurred over its 9 px blocks at the part's edges, is weakest.

use super::accumulate::{tukey, EdgeTerm, Normal, Window};
use super::DepthView;
use crate::geom::camera::Camera;
use crate::geom::transform::Pose;
use nalgebra::{Vector3, Vector6};

/// The 8 neighbours of a pixel, row by row.
const NEIGHBOURS: [(i64, i64); 8] = [
    (-1, -1),
    (0, -1),
    (1, -1),
    (-1, 0),
    (1, 0),
    (-1, 1),
    (0, 1),
    (1, 1),
];

/// Adds the offsets of the window's visible contour pixels from the image edges.
pub(super) fn add_outline_residuals(term: &EdgeTerm, acc: &mut Normal) {
    let EdgeTerm {
        view,
        grad,
        pose,
        p,
        win,
        ..
    } = *term;
    let (x0, y0, r) = (win.x0, win.y0, &win.r);
    let (bw, bh) = (r.width, r.height);
    let (edge_c, reach) = (term.scale.c, term.scale.reach);
    for yy in 0..bh as i64 {
        for xx in 0..bw as i64 {
            if !win.covers(xx, yy) {
                continue;
            }
            let Some((nx, ny)) = outward_normal(win, xx, yy) else {
                continue;
            };
            let (gx, gy) = (xx as usize + x0, yy as usize + y0);
            let z = r.depth[yy as usize * bw + xx as usize] as f64;
            if contour_hidden(view, win, (gx, gy), z, p.edge_occlusion_mm) {
                continue;
            }
            acc.contour += 1;
            // The outline lies between this pixel's centre and its outside neighbour's: half a
            // step out on average (a step is 1 px along an axis, up to sqrt 2 across).
            let half = 0.5 * nx.abs().max(ny.abs());
            let q = (gx as f64 + half * nx, gy as f64 + half * ny);
            let Some(res) = grad.nearest_edge(q, (nx, ny), reach, p.edge_min_gradient) else {
                continue;
            };
            let Some(w) = tukey(res / edge_c) else {
                continue;
            };
            let jac = outline_jacobian(view.cam, pose, (gx as f64, gy as f64), z, (nx, ny));
            acc.add(jac, res, w * p.edge_weight);
            acc.edges += 1;
        }
    }
}

/// The unit outward normal of a contour pixel, from the background among its 8 neighbours; None
/// where no side neighbour is background (not on the contour) or the normal cancels out.
fn outward_normal(win: &Window, xx: i64, yy: i64) -> Option<(f64, f64)> {
    let (mut nx, mut ny, mut edge) = (0.0, 0.0, false);
    for (dx, dy) in NEIGHBOURS {
        if !win.covers(xx + dx, yy + dy) {
            nx += dx as f64;
            ny += dy as f64;
            edge |= dx == 0 || dy == 0;
        }
    }
    let len = (nx * nx + ny * ny).sqrt();
    if !edge || len < 1e-9 {
        return None;
    }
    Some((nx / len, ny / len))
}

/// Whether a nearer part hides the contour pixel (gx, gy): its measured depth within 2 px covers
/// the contour, compared with the part's own rendered depth there (the contour's `z` elsewhere).
fn contour_hidden(
    view: &DepthView,
    win: &Window,
    (gx, gy): (usize, usize),
    z: f64,
    occlusion_mm: f64,
) -> bool {
    let (x0, y0, r) = (win.x0, win.y0, &win.r);
    let bw = r.width;
    let mut hidden = false;
    for oy in gy.saturating_sub(2)..(gy + 3).min(view.height) {
        for ox in gx.saturating_sub(2)..(gx + 3).min(view.width) {
            let d = view.depth[oy * view.width + ox] as f64;
            let (lx, ly) = (ox as i64 - x0 as i64, oy as i64 - y0 as i64);
            let own = if win.covers(lx, ly) {
                r.depth[ly as usize * bw + lx as usize] as f64
            } else {
                z
            };
            hidden |= d > 0.0 && d < own - occlusion_mm;
        }
    }
    hidden
}

/// The Jacobian (rotation, translation; world frame) of an image line's offset along the unit
/// normal `n` at pixel `px`, where the part's surface lies at camera depth `z`.
pub(super) fn outline_jacobian(
    cam: &Camera,
    pose: &Pose,
    px: (f64, f64),
    z: f64,
    n: (f64, f64),
) -> Vector6<f64> {
    let (fx, fy) = (cam.k[(0, 0)], cam.k[(1, 1)]);
    let c2w = cam.c2w();
    let xc = cam.backproject_cam(px.0, px.1, z);
    // d(n . pixel)/d(camera point), then to the world frame.
    let ac = Vector3::new(
        n.0 * fx / xc.z,
        n.1 * fy / xc.z,
        -(n.0 * fx * xc.x + n.1 * fy * xc.y) / (xc.z * xc.z),
    );
    let aw = c2w.r * ac;
    let m = c2w.apply(&xc);
    let jr = (m - pose.t).cross(&aw);
    Vector6::new(jr.x, jr.y, jr.z, aw.x, aw.y, aw.z)
}
