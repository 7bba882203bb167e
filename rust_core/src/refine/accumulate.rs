//! One view's contribution to a Gauss-Newton step: the model rendered in the window its bounding
//! box covers, its depth residuals along the rays and, with a grey image, its outline's and
//! creases' offsets from the image edges.

use super::creases::add_crease_residuals;
use super::mesh::{placed, Mesh};
use super::outline::add_outline_residuals;
use super::{DepthRefineParams, DepthView};
use crate::geom::edges::Gradient;
use crate::geom::raster::{self, Instance, Raster};
use crate::geom::transform::Pose;
use nalgebra::{Matrix6, Vector3, Vector6};

/// Gauss-Newton normal equations summed over views, with what the last iteration reports.
#[derive(Default)]
pub(super) struct Normal {
    pub(super) a: Matrix6<f64>,
    pub(super) b: Vector6<f64>,
    pub(super) sse: f64,
    pub(super) pixels: usize,
    pub(super) edges: usize,
    /// Pixels where the sensor sees past the rendered part by more than the band: it cannot be there.
    pub(super) behind: usize,
    /// Contour pixels of the silhouette term no nearer surface hides (`edges` of them found an edge).
    pub(super) contour: usize,
    /// Count the rendered creases too (the search's score only; the refinement does not pull them).
    pub(super) want_creases: bool,
    /// Crease pixel pairs no nearer surface hides, and those of them on an image edge.
    pub(super) creases: usize,
    pub(super) crease_edges: usize,
}

impl Normal {
    pub(super) fn add(&mut self, jac: Vector6<f64>, res: f64, w: f64) {
        self.a += w * jac * jac.transpose();
        self.b += w * res * jac;
    }
}

pub(super) fn tukey(u: f64) -> Option<f64> {
    (u.abs() < 1.0).then(|| (1.0 - u * u).powi(2))
}

/// The part rendered in a window of a view: `r`'s pixel (0, 0) is the view's (x0, y0).
pub(super) struct Window {
    pub(super) x0: usize,
    pub(super) y0: usize,
    pub(super) r: Raster,
}

impl Window {
    /// Whether window pixel (x, y) shows the part (nothing outside the window does).
    pub(super) fn covers(&self, x: i64, y: i64) -> bool {
        let (bw, bh) = (self.r.width, self.r.height);
        x >= 0
            && y >= 0
            && (x as usize) < bw
            && (y as usize) < bh
            && self.r.index[y as usize * bw + x as usize] >= 0
    }
}

/// What the outline and crease terms of one view read: the view, its gradient, the pose, the
/// rendered window and the edge search's scale at the current band.
pub(super) struct EdgeTerm<'a> {
    pub(super) view: &'a DepthView<'a>,
    pub(super) grad: &'a Gradient,
    pub(super) pose: &'a Pose,
    pub(super) p: &'a DepthRefineParams,
    pub(super) win: &'a Window,
    pub(super) scale: EdgeScale,
}

/// The edge search's Tukey scale and reach (px) at band `tau`.
pub(super) struct EdgeScale {
    pub(super) c: f64,
    pub(super) reach: f64,
}

impl EdgeScale {
    /// Coarse to fine with the depth band: wide while the pose may still be a few px off.
    fn at(tau: f64, p: &DepthRefineParams) -> Self {
        let c = p.edge_kernel_px * tau / p.tau_end;
        EdgeScale {
            c,
            reach: p.edge_reach_px.max(c),
        }
    }
}

/// Adds one view's depth residuals at `pose` and, with a gradient, its silhouette residuals
/// (and its creases' where asked for).
pub(super) fn accumulate(
    mesh: &Mesh,
    view: &DepthView,
    grad: Option<&Gradient>,
    pose: &Pose,
    tau: f64,
    p: &DepthRefineParams,
    acc: &mut Normal,
) {
    let c = p.kernel_scale * tau;
    let Some(win) = render_window(mesh, view, pose) else {
        return;
    };
    add_depth_residuals(mesh, view, pose, tau, c, &win, acc);
    let Some(grad) = grad else { return };
    let term = EdgeTerm {
        view,
        grad,
        pose,
        p,
        win: &win,
        scale: EdgeScale::at(tau, p),
    };
    add_outline_residuals(&term, acc);
    if !acc.want_creases && p.crease_weight == 0.0 {
        return;
    }
    add_crease_residuals(mesh, &term, acc);
}

/// Renders only the part's bounding box (the principal point moves with the window); None when
/// the part is behind the camera or outside the image.
fn render_window(mesh: &Mesh, view: &DepthView, pose: &Pose) -> Option<Window> {
    let pose_c = view.cam.w2c.compose(pose);
    let verts = placed(mesh, &pose_c);
    let (mut x0, mut y0, mut x1, mut y1) = (f64::MAX, f64::MAX, f64::MIN, f64::MIN);
    for v in &verts {
        // behind the camera: this view does not see it
        let uv = view.cam.project_cam(&Vector3::from(*v))?;
        x0 = x0.min(uv.x);
        y0 = y0.min(uv.y);
        x1 = x1.max(uv.x);
        y1 = y1.max(uv.y);
    }
    let x0 = (x0.floor() - 1.0).max(0.0) as usize;
    let y0 = (y0.floor() - 1.0).max(0.0) as usize;
    let x1 = ((x1.ceil() + 1.0).max(-1.0) as usize).min(view.width - 1);
    let y1 = ((y1.ceil() + 1.0).max(-1.0) as usize).min(view.height - 1);
    if x0 > x1 || y0 > y1 {
        return None;
    }
    let (bw, bh) = (x1 - x0 + 1, y1 - y0 + 1);
    let mut k = view.cam.k;
    k[(0, 2)] -= x0 as f64;
    k[(1, 2)] -= y0 as f64;
    let r = raster::rasterize_faces(
        &k,
        &Instance {
            vertices: &verts,
            faces: &mesh.faces,
        },
        bw,
        bh,
    );
    Some(Window { x0, y0, r })
}

/// Each rendered pixel whose measured depth agrees within `tau` pulls along its face's normal
/// (Tukey scale `c`); one seen past the part by more than the band counts as `behind`.
fn add_depth_residuals(
    mesh: &Mesh,
    view: &DepthView,
    pose: &Pose,
    tau: f64,
    c: f64,
    win: &Window,
    acc: &mut Normal,
) {
    let (x0, y0, r) = (win.x0, win.y0, &win.r);
    let (bw, bh) = (r.width, r.height);
    let c2w = view.cam.c2w();
    for yy in 0..bh {
        for xx in 0..bw {
            let f = r.index[yy * bw + xx];
            if f < 0 {
                continue;
            }
            let (gx, gy) = (xx + x0, yy + y0);
            let gi = gy * view.width + gx;
            let z = r.depth[yy * bw + xx] as f64;
            let d = view.depth[gi] as f64;
            if d.is_nan() || d <= 0.0 {
                continue;
            }
            if (d - z).abs() >= tau {
                acc.behind += usize::from(d > z);
                continue;
            }
            let s = c2w.apply(&view.cam.backproject_cam(gx as f64, gy as f64, d));
            let m = c2w.apply(&view.cam.backproject_cam(gx as f64, gy as f64, z));
            let nrm = pose.r * mesh.normals[f as usize];
            let res = nrm.dot(&(s - m));
            let Some(w) = tukey(res / c) else { continue };
            let jr = (m - pose.t).cross(&nrm);
            acc.add(Vector6::new(jr.x, jr.y, jr.z, nrm.x, nrm.y, nrm.z), res, w);
            acc.sse += w * res * res;
            acc.pixels += 1;
        }
    }
}
