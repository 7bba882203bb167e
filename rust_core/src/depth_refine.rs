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
//! weakest (session 10: from the true pose on sensor depth, 0.52 mm / 1.23 deg -> 0.25 / 0.72).
//! With `crease_weight` > 0 the rendered creases (faces turned apart by more than
//! `search_crease_deg`, away from the outline) are pulled onto image edges the same way: a flat
//! part's outline can be held by its neighbours' edges while it slides along its long axis, and
//! the rim of its hole and its bends are what stop it (session 35).
//! Tried and left out (session 9, tuning scenes): occlusion by the scene's other estimates (no
//! better, and a wrong estimate overlapping a correct one blanked it out); dropping pixels within
//! 1-3 px of the rendered silhouette or depth steps (worse: the thin side faces, only a few pixels
//! wide, are what fixes the part sideways).

use crate::camera::Camera;
use crate::edges::Gradient;
use crate::error::{CoreError, Result};
use crate::geom::{axis_angle, check_pose, exp_so3, Pose};
use crate::raster::{self, Instance};
use nalgebra::{Matrix3, Matrix6, Vector3, Vector6};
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

/// A triangle mesh in the model frame with its face normals, and its surface's centroid and
/// principal axes (longest spread first), about which the turn search turns a start.
pub struct Mesh {
    vertices: Vec<[f64; 3]>,
    faces: Vec<[usize; 3]>,
    normals: Vec<Vector3<f64>>,
    centroid: Vector3<f64>,
    axes: [Vector3<f64>; 3],
}

impl Mesh {
    pub fn new(vertices: Vec<[f64; 3]>, faces: Vec<[usize; 3]>) -> Result<Self> {
        if faces.is_empty() {
            return Err(CoreError::input("faces", "empty mesh"));
        }
        raster::check_instance(&Instance {
            vertices: &vertices,
            faces: &faces,
        })?;
        let normals = faces
            .iter()
            .map(|f| {
                let [a, b, c] = f.map(|i| Vector3::from(vertices[i]));
                // Degenerate faces get a zero normal: their pixels then carry no weight.
                (b - a)
                    .cross(&(c - a))
                    .try_normalize(1e-12)
                    .unwrap_or_else(Vector3::zeros)
            })
            .collect();
        let (centroid, axes) = principal_axes(&vertices, &faces);
        Ok(Mesh {
            vertices,
            faces,
            normals,
            centroid,
            axes,
        })
    }
}

/// The area-weighted centroid and principal axes of a surface (a triangle's second moment is
/// (a a' + b b' + c c' + s s') / 12 with s = a + b + c). Axes sorted by spread, largest first.
fn principal_axes(
    vertices: &[[f64; 3]],
    faces: &[[usize; 3]],
) -> (Vector3<f64>, [Vector3<f64>; 3]) {
    let (mut area, mut first, mut second) = (0.0, Vector3::zeros(), Matrix3::zeros());
    for f in faces {
        let [a, b, c] = f.map(|i| Vector3::from(vertices[i]));
        let w = 0.5 * (b - a).cross(&(c - a)).norm();
        let s = a + b + c;
        area += w;
        first += w * s / 3.0;
        second += w
            * (a * a.transpose() + b * b.transpose() + c * c.transpose() + s * s.transpose())
            / 12.0;
    }
    if area <= 0.0 {
        return (Vector3::zeros(), [Vector3::x(), Vector3::y(), Vector3::z()]);
    }
    let mu = first / area;
    let cov = second / area - mu * mu.transpose();
    let eig = cov.symmetric_eigen();
    let mut order = [0, 1, 2];
    order.sort_by(|&i, &j| eig.eigenvalues[j].total_cmp(&eig.eigenvalues[i]));
    (mu, order.map(|i| eig.eigenvectors.column(i).into_owned()))
}

#[derive(Debug, Clone, PartialEq)]
pub struct DepthRefineParams {
    pub iterations: usize,
    /// Agreement band (mm) between measured and rendered depth: first and last iteration.
    pub tau_start: f64,
    pub tau_end: f64,
    /// Per-iteration factor from `tau_start` down to `tau_end`.
    pub shrink: f64,
    /// Tukey scale as a fraction of the current band.
    pub kernel_scale: f64,
    /// Fewer agreeing pixels than this over all views: the pose is left as it was.
    pub min_pixels: usize,
    /// Converged when the update is below these (rad, mm) once the band has reached `tau_end`.
    pub eps_rotation: f64,
    pub eps_translation: f64,
    /// The silhouette term's weight per contour pixel (a pixel of edge offset against a mm of
    /// depth residual); 0 = depth only.
    pub edge_weight: f64,
    /// How far (px) along the silhouette's normal the image edge is searched for.
    pub edge_reach_px: f64,
    /// Tukey scale of the edge offsets (px).
    pub edge_kernel_px: f64,
    /// The least |gradient| (grey levels per px, after the blur) that counts as an edge.
    pub edge_min_gradient: f64,
    /// A contour pixel with measured depth this much nearer within 2 px is hidden by another part.
    pub edge_occlusion_mm: f64,
    /// Gaussian blur of the grey image before its gradient (px).
    pub edge_sigma_px: f64,
    /// When a narrower band holds fewer than `min_pixels` after a wider one has already moved the
    /// pose, end at that last supported pose (success) instead of returning the start.
    pub keep_last_supported: bool,
    /// The turn search: the start turned about each principal axis through the centroid by
    /// k x `search_step_deg`, k = +-1..`search_steps`; the turn best supported within `tau_start`
    /// (`support`: agreeing pixels less see-through ones, and the outline's agreement), if better
    /// than the start's, is refined too, and the refined pose better supported within `tau_end`
    /// is kept. 0 steps = off.
    pub search_steps: usize,
    pub search_step_deg: f64,
    /// The search's shifts: the start also moved along each principal axis by +-d mm for each d
    /// here (none = turns only). A part on its edge slides along its long axis as easily as it
    /// turns about it: the stereo sees a thin strip, its ends' outline holds the slide.
    pub search_shift_mm: Vec<f64>,
    /// Refine every turn, not only the best-supported one, and keep the refined pose best
    /// supported within `tau_end` (the start's refinement among them): a turn's support before
    /// refinement says little when its outline is several px off.
    pub search_refine_each: bool,
    /// Search only where the start's refinement ends with fewer agreeing pixels than this (or
    /// fails): the parts the stereo barely sees, whose pose the outline alone must carry. 0 = always.
    pub search_below_pixels: usize,
    /// With `search_refine_each`: while a turn wins, search again about the winner, up to this
    /// many rounds (a part far off comes home in steps).
    pub search_rounds: usize,
    /// With `search_refine_each`: a turn wins only if its support beats the best so far by this
    /// much (support units: agreeing pixels), so noise in the score does not move a good pose.
    pub search_margin: f64,
    /// With `search_refine_each`: and by this fraction of the best support so far (the score's
    /// error grows with the pixels behind it: a shiny part's biased depth, not counting noise).
    pub search_margin_fraction: f64,
    /// With `search_refine_each`: iterations each turn is refined for before the scores are
    /// compared; the winner then runs the full `iterations` from there. 0 = `iterations`.
    pub search_iterations: usize,
    /// The outline's weight in the search's `support` score (the refinement keeps `edge_weight`);
    /// None = `edge_weight`; no effect without the silhouette term (`edge_weight` 0). A shiny
    /// part's biased depth can agree with a wrong pose over more pixels than with the true one,
    /// whose outline agrees better.
    pub search_outline_weight: Option<f64>,
    /// With it, the search's outline weight is per contour pixel at this focal length (px) and
    /// scales with each view's: the outline a contour pixel gives is sharper the longer the focal
    /// length, the depth a pixel gives is not. None = the same weight at every focal length.
    pub search_outline_focal_px: Option<f64>,
    /// With `search_refine_each` and a shortened schedule: this many turns best supported after it
    /// each run the full one, and the best supported of them at the end wins the round (1 = the best
    /// after the short schedule alone). What a turn scores after a few iterations need not be what
    /// it scores once refined to the end: a turn a few degrees off can lead after 10 iterations and
    /// crawl off as the band narrows, while the one behind it comes home.
    pub search_finalists: usize,
    /// The search's score also weighs the part's rendered creases (neighbouring pixels whose faces
    /// turn by more than `search_crease_deg`, not within `edge_reach_px` of the rendered outline,
    /// whose edge they could not be told from) by this fraction of the outline's weight: a crease
    /// pixel on an image edge counts +1, one on none -1, like a contour pixel. A part on its edge
    /// reflects the bin on its flank: its contact with the floor shows no edge, its bright top
    /// strip's creases do, and the outline alone prefers a pose turned onto the strip. 0 = off.
    pub search_crease_weight: f64,
    pub search_crease_deg: f64,
    /// The refinement pulls the rendered creases (as above, `search_crease_deg`) onto the nearest
    /// image edge too, at this fraction of `edge_weight`. 0 = the outline alone.
    pub crease_weight: f64,
    /// With it, `crease_weight` is per crease pixel at this focal length (px) and scales with each
    /// view's, like the search's outline weight (None: the same at every focal length).
    pub crease_focal_px: Option<f64>,
    /// Crease pixels within this many px (chessboard) of the rendered outline are left out, in the
    /// score and the pull: closer, the nearest edge the search finds may be the outline's. 0 = none.
    pub crease_clear_px: f64,
}

impl Default for DepthRefineParams {
    fn default() -> Self {
        DepthRefineParams {
            iterations: 4,
            tau_start: 5.0,
            tau_end: 2.0,
            shrink: 0.5,
            kernel_scale: 1.0,
            min_pixels: 50,
            eps_rotation: 1e-5,
            eps_translation: 1e-3,
            edge_weight: 0.0,
            edge_reach_px: 4.0,
            edge_kernel_px: 1.5,
            edge_min_gradient: 3.0,
            edge_occlusion_mm: 5.0,
            edge_sigma_px: 1.0,
            keep_last_supported: false,
            search_steps: 0,
            search_step_deg: 8.0,
            search_shift_mm: Vec::new(),
            search_refine_each: false,
            search_below_pixels: 0,
            search_rounds: 1,
            search_margin: 0.0,
            search_margin_fraction: 0.0,
            search_iterations: 0,
            search_outline_weight: None,
            search_outline_focal_px: None,
            search_finalists: 1,
            search_crease_weight: 0.0,
            search_crease_deg: 30.0,
            crease_weight: 0.0,
            crease_focal_px: None,
            crease_clear_px: 0.0,
        }
    }
}

impl DepthRefineParams {
    pub fn validate(&self) -> Result<()> {
        let pos = |v: f64, name: &str| {
            if v > 0.0 && v.is_finite() {
                Ok(())
            } else {
                Err(CoreError::input(name, "must be a finite number > 0"))
            }
        };
        pos(self.tau_start, "tau_start")?;
        pos(self.tau_end, "tau_end")?;
        pos(self.kernel_scale, "kernel_scale")?;
        pos(self.edge_reach_px, "edge_reach_px")?;
        pos(self.edge_kernel_px, "edge_kernel_px")?;
        pos(self.edge_occlusion_mm, "edge_occlusion_mm")?;
        if !(self.search_step_deg > 0.0 && self.search_step_deg * self.search_steps as f64 <= 180.0)
        {
            return Err(CoreError::input(
                "search_step_deg",
                "must be > 0 with search_steps x search_step_deg <= 180",
            ));
        }
        if !self
            .search_shift_mm
            .iter()
            .all(|&d| d > 0.0 && d.is_finite())
        {
            return Err(CoreError::input(
                "search_shift_mm",
                "every shift must be a finite number > 0",
            ));
        }
        for (v, name) in [
            (self.edge_weight, "edge_weight"),
            (
                self.search_outline_weight.unwrap_or(0.0),
                "search_outline_weight",
            ),
            (self.edge_min_gradient, "edge_min_gradient"),
            (self.edge_sigma_px, "edge_sigma_px"),
            (self.search_margin, "search_margin"),
            (self.search_margin_fraction, "search_margin_fraction"),
            (self.search_crease_weight, "search_crease_weight"),
            (self.crease_weight, "crease_weight"),
            (self.crease_clear_px, "crease_clear_px"),
        ] {
            if !(v >= 0.0 && v.is_finite()) {
                return Err(CoreError::input(name, "must be a finite number >= 0"));
            }
        }
        for (v, name) in [
            (self.search_outline_focal_px, "search_outline_focal_px"),
            (self.crease_focal_px, "crease_focal_px"),
        ] {
            if let Some(f) = v {
                pos(f, name)?;
            }
        }
        if !(self.search_crease_deg > 0.0 && self.search_crease_deg < 180.0) {
            return Err(CoreError::input(
                "search_crease_deg",
                "must be in (0, 180) degrees",
            ));
        }
        if self.search_finalists == 0 {
            return Err(CoreError::input("search_finalists", "must be >= 1"));
        }
        if self.tau_end > self.tau_start {
            return Err(CoreError::input("tau_end", "must be <= tau_start"));
        }
        if !(self.shrink > 0.0 && self.shrink <= 1.0) {
            return Err(CoreError::input("shrink", "must be in (0, 1]"));
        }
        if !(self.eps_rotation >= 0.0 && self.eps_translation >= 0.0) {
            return Err(CoreError::input("eps_rotation", "must be >= 0"));
        }
        Ok(())
    }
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
    /// With the turn search on (turns or shifts): the kept pose's `support` within `tau_end`, also
    /// where the pixel gate skipped the search; None when the search is off or the pose failed.
    pub support: Option<f64>,
}

fn placed(mesh: &Mesh, pose_c: &Pose) -> Vec<[f64; 3]> {
    mesh.vertices
        .iter()
        .map(|v| pose_c.apply(&Vector3::from(*v)).into())
        .collect()
}

/// Gauss-Newton normal equations summed over views, with what the last iteration reports.
#[derive(Default)]
struct Normal {
    a: Matrix6<f64>,
    b: Vector6<f64>,
    sse: f64,
    pixels: usize,
    edges: usize,
    /// Pixels where the sensor sees past the rendered part by more than the band: it cannot be there.
    behind: usize,
    /// Contour pixels of the silhouette term no nearer surface hides (`edges` of them found an edge).
    contour: usize,
    /// Count the rendered creases too (the search's score only; the refinement does not pull them).
    want_creases: bool,
    /// Crease pixel pairs no nearer surface hides, and those of them on an image edge.
    creases: usize,
    crease_edges: usize,
}

impl Normal {
    fn add(&mut self, jac: Vector6<f64>, res: f64, w: f64) {
        self.a += w * jac * jac.transpose();
        self.b += w * res * jac;
    }
}

fn tukey(u: f64) -> Option<f64> {
    (u.abs() < 1.0).then(|| (1.0 - u * u).powi(2))
}

/// Adds one view's depth residuals at `pose` and, with a gradient, its silhouette residuals.
fn accumulate(
    mesh: &Mesh,
    view: &DepthView,
    grad: Option<&Gradient>,
    pose: &Pose,
    tau: f64,
    p: &DepthRefineParams,
    acc: &mut Normal,
) {
    let c = p.kernel_scale * tau;
    let pose_c = view.cam.w2c.compose(pose);
    let verts = placed(mesh, &pose_c);
    // Render only the part's bounding box: the principal point moves with the window.
    let (mut x0, mut y0, mut x1, mut y1) = (f64::MAX, f64::MAX, f64::MIN, f64::MIN);
    for v in &verts {
        match view.cam.project_cam(&Vector3::from(*v)) {
            Some(uv) => {
                x0 = x0.min(uv.x);
                y0 = y0.min(uv.y);
                x1 = x1.max(uv.x);
                y1 = y1.max(uv.y);
            }
            None => return, // behind the camera: this view does not see it
        }
    }
    let x0 = (x0.floor() - 1.0).max(0.0) as usize;
    let y0 = (y0.floor() - 1.0).max(0.0) as usize;
    let x1 = ((x1.ceil() + 1.0).max(-1.0) as usize).min(view.width - 1);
    let y1 = ((y1.ceil() + 1.0).max(-1.0) as usize).min(view.height - 1);
    if x0 > x1 || y0 > y1 {
        return;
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
    let Some(grad) = grad else { return };
    // The silhouette term: each rendered contour pixel against the nearest image edge along the
    // contour's normal. Depth fixes the part along the rays; the outline fixes it across them,
    // where the stereo depth, blurred over its 9 px blocks at the part's edges, is weakest.
    let inside = |x: i64, y: i64| {
        x >= 0
            && y >= 0
            && (x as usize) < bw
            && (y as usize) < bh
            && r.index[y as usize * bw + x as usize] >= 0
    };
    // Coarse to fine with the depth band: wide while the pose may still be a few px off.
    let edge_c = p.edge_kernel_px * tau / p.tau_end;
    let reach = p.edge_reach_px.max(edge_c);
    for yy in 0..bh as i64 {
        for xx in 0..bw as i64 {
            if !inside(xx, yy) {
                continue;
            }
            // Outward normal from the background among the 8 neighbours.
            let (mut nx, mut ny, mut edge) = (0.0, 0.0, false);
            for (dx, dy) in [
                (-1, -1),
                (0, -1),
                (1, -1),
                (-1, 0),
                (1, 0),
                (-1, 1),
                (0, 1),
                (1, 1),
            ] {
                if !inside(xx + dx, yy + dy) {
                    nx += dx as f64;
                    ny += dy as f64;
                    edge |= dx == 0 || dy == 0;
                }
            }
            let len = (nx * nx + ny * ny).sqrt();
            if !edge || len < 1e-9 {
                continue;
            }
            let (nx, ny) = (nx / len, ny / len);
            let (gx, gy) = (xx as usize + x0, yy as usize + y0);
            let z = r.depth[yy as usize * bw + xx as usize] as f64;
            // Hidden by a nearer part: its measured depth covers the contour.
            let mut hidden = false;
            for oy in gy.saturating_sub(2)..(gy + 3).min(view.height) {
                for ox in gx.saturating_sub(2)..(gx + 3).min(view.width) {
                    let d = view.depth[oy * view.width + ox] as f64;
                    // Against the part's own rendered depth there, the contour's elsewhere.
                    let (lx, ly) = (ox as i64 - x0 as i64, oy as i64 - y0 as i64);
                    let own = if inside(lx, ly) {
                        r.depth[ly as usize * bw + lx as usize] as f64
                    } else {
                        z
                    };
                    hidden |= d > 0.0 && d < own - p.edge_occlusion_mm;
                }
            }
            if hidden {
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
    if !acc.want_creases && p.crease_weight == 0.0 {
        return;
    }
    // Creases: a pixel and its right or lower neighbour on faces turned apart by more than the
    // crease angle; the image edge is searched for from between them along the step. Not within
    // crease_clear_px of the outline, whose edge it could not be told from there.
    let cos_crease = p.search_crease_deg.to_radians().cos();
    // (the distance only where it is asked for: this runs in every iteration)
    let near_outline = (p.crease_clear_px > 0.0).then(|| distance_outside(&r.index, bw, bh));
    let cleared = |i: usize| {
        near_outline
            .as_ref()
            .is_none_or(|d| d[i] as f64 > p.crease_clear_px)
    };
    let crease_w = p.edge_weight
        * p.crease_weight
        * p.crease_focal_px
            .map_or(1.0, |f| 0.5 * (view.cam.k[(0, 0)] + view.cam.k[(1, 1)]) / f);
    for yy in 0..bh {
        for xx in 0..bw {
            let f = r.index[yy * bw + xx];
            if f < 0 || !cleared(yy * bw + xx) {
                continue;
            }
            let (gx, gy) = (xx + x0, yy + y0);
            let z = r.depth[yy * bw + xx] as f64;
            let d = view.depth[gy * view.width + gx] as f64;
            if d > 0.0 && d < z - p.edge_occlusion_mm {
                continue; // hidden by a nearer part
            }
            for (dx, dy) in [(1usize, 0usize), (0, 1)] {
                let (nx, ny) = (xx + dx, yy + dy);
                if nx >= bw || ny >= bh {
                    continue;
                }
                let g = r.index[ny * bw + nx];
                if g < 0 || g == f || !cleared(ny * bw + nx) {
                    continue;
                }
                let (n1, n2) = (&mesh.normals[f as usize], &mesh.normals[g as usize]);
                if n1.dot(n2) > cos_crease {
                    continue;
                }
                acc.creases += 1;
                let q = (gx as f64 + 0.5 * dx as f64, gy as f64 + 0.5 * dy as f64);
                let Some(res) =
                    grad.nearest_edge(q, (dx as f64, dy as f64), reach, p.edge_min_gradient)
                else {
                    continue;
                };
                let Some(w) = tukey(res / edge_c) else {
                    continue;
                };
                acc.crease_edges += 1;
                if p.crease_weight > 0.0 {
                    let n = (dx as f64, dy as f64);
                    let jac = outline_jacobian(view.cam, pose, (gx as f64, gy as f64), z, n);
                    acc.add(jac, res, w * crease_w);
                }
            }
        }
    }
}

/// Per pixel of a rendered window, the chessboard distance (px) to the nearest pixel the part
/// does not cover (`index` < 0); the window's border counts as uncovered beyond it.
fn distance_outside(index: &[i32], w: usize, h: usize) -> Vec<u32> {
    let mut d: Vec<u32> = index.iter().map(|&f| u32::from(f >= 0)).collect();
    // Two passes of the 8-neighbour chamfer: from the top left, then from the bottom right.
    let at = |d: &[u32], x: i64, y: i64| {
        if x < 0 || y < 0 || x >= w as i64 || y >= h as i64 {
            0
        } else {
            d[y as usize * w + x as usize]
        }
    };
    for y in 0..h as i64 {
        for x in 0..w as i64 {
            let i = y as usize * w + x as usize;
            if d[i] > 0 {
                let m = [(-1, -1), (0, -1), (1, -1), (-1, 0)]
                    .iter()
                    .map(|&(dx, dy)| at(&d, x + dx, y + dy))
                    .min()
                    .unwrap_or(0);
                d[i] = m + 1;
            }
        }
    }
    for y in (0..h as i64).rev() {
        for x in (0..w as i64).rev() {
            let i = y as usize * w + x as usize;
            if d[i] > 0 {
                let m = [(1, 1), (0, 1), (-1, 1), (1, 0)]
                    .iter()
                    .map(|&(dx, dy)| at(&d, x + dx, y + dy))
                    .min()
                    .unwrap_or(0);
                d[i] = d[i].min(m + 1);
            }
        }
    }
    d
}

/// The Jacobian (rotation, translation; world frame) of an image line's offset along the unit
/// normal `n` at pixel `px`, where the part's surface lies at camera depth `z`.
fn outline_jacobian(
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

fn refine_one(
    mesh: &Mesh,
    views: &[DepthView],
    grads: &[Option<Gradient>],
    start: &Pose,
    p: &DepthRefineParams,
) -> Refined {
    let mut pose = *start;
    let mut tau = p.tau_start;
    let (mut pixels, mut edges, mut rmse, mut it) = (0, 0, 0.0, 0);
    let failed = |it| Refined {
        pose: *start,
        success: false,
        pixels: 0,
        rmse: 0.0,
        edges: 0,
        iterations: it,
        support: None,
    };
    while it < p.iterations {
        let mut acc = Normal::default();
        for (view, grad) in views.iter().zip(grads) {
            accumulate(mesh, view, grad.as_ref(), &pose, tau, p, &mut acc);
        }
        it += 1;
        if acc.pixels < p.min_pixels.max(6) {
            // (a shiny part's depth often agrees within the wide band but not the narrow one)
            if p.keep_last_supported && pixels > 0 {
                break;
            }
            return failed(it);
        }
        let a = acc.a;
        let Some(chol) = (a + Matrix6::identity() * 1e-9 * a.trace().max(1e-12)).cholesky() else {
            return failed(it);
        };
        let xi = chol.solve(&acc.b);
        if !xi.iter().all(|v| v.is_finite()) {
            return failed(it);
        }
        let w = Vector3::new(xi[0], xi[1], xi[2]);
        let dt = Vector3::new(xi[3], xi[4], xi[5]);
        let r: Matrix3<f64> = exp_so3(&w) * pose.r;
        pose = Pose::new(r, pose.t + dt);
        pixels = acc.pixels;
        edges = acc.edges;
        rmse = (acc.sse / acc.pixels as f64).sqrt();
        let settled = tau <= p.tau_end;
        if settled && w.norm() < p.eps_rotation && dt.norm() < p.eps_translation {
            break;
        }
        tau = (tau * p.shrink).max(p.tau_end);
    }
    Refined {
        pose,
        success: true,
        pixels,
        rmse,
        edges,
        iterations: it,
        support: None,
    }
}

/// How well the views support the model rendered at `pose` (the turn search's score): depth pixels
/// within `tau` less pixels where the sensor sees past the part and, with the silhouette term,
/// `search_outline_weight` (or `edge_weight`) x (visible contour pixels on an image edge less those
/// on none), that weight scaled by each view's focal length over `search_outline_focal_px` where
/// set. Pixels a nearer surface hides say nothing. (Depth alone cannot tell a barely-seen part's
/// pose from a turn that covers its neighbours: the neighbours' depth agrees, their outline does
/// not.)
fn support(
    mesh: &Mesh,
    views: &[DepthView],
    grads: &[Option<Gradient>],
    pose: &Pose,
    tau: f64,
    p: &DepthRefineParams,
) -> f64 {
    let w = p.search_outline_weight.unwrap_or(p.edge_weight);
    views
        .iter()
        .zip(grads)
        .map(|(view, grad)| {
            let mut acc = Normal {
                want_creases: p.search_crease_weight > 0.0,
                ..Normal::default()
            };
            accumulate(mesh, view, grad.as_ref(), pose, tau, p, &mut acc);
            let outline = 2.0 * acc.edges as f64 - acc.contour as f64
                + p.search_crease_weight * (2.0 * acc.crease_edges as f64 - acc.creases as f64);
            // A contour pixel places the outline to ~1/fx of the distance, a depth pixel does not
            // sharpen with the focal length.
            let scale = p
                .search_outline_focal_px
                .map_or(1.0, |f| 0.5 * (view.cam.k[(0, 0)] + view.cam.k[(1, 1)]) / f);
            acc.pixels as f64 - acc.behind as f64 + w * scale * outline
        })
        .sum()
}

/// `pose` turned by `angle` (rad) about the model's `axis` through its centroid.
fn turned(pose: &Pose, centroid: &Vector3<f64>, axis: &Vector3<f64>, angle: f64) -> Pose {
    let ra = axis_angle(axis, angle);
    Pose::new(pose.r * ra, pose.t + pose.r * (centroid - ra * centroid))
}

/// `pose` moved by `d` mm along the model's `axis`.
fn shifted(pose: &Pose, axis: &Vector3<f64>, d: f64) -> Pose {
    Pose::new(pose.r, pose.t + pose.r * (axis * d))
}

/// A search round's winner among the turns that beat its bar after the short schedule (`leaders`:
/// support and refined pose, in candidate order): the `k` best supported each `finish` (support
/// and pose after the full schedule), and the best supported after it wins; among equals the
/// earlier. None when there are no leaders.
fn best_finalist(
    mut leaders: Vec<(f64, Refined)>,
    k: usize,
    finish: impl Fn(Refined, f64) -> (Refined, f64),
) -> Option<(Refined, f64)> {
    // Stable: among equal supports the earlier candidate stays ahead.
    leaders.sort_by(|a, b| b.0.total_cmp(&a.0));
    let mut top: Option<(Refined, f64)> = None;
    for (s, w) in leaders.into_iter().take(k.max(1)) {
        let f = finish(w, s);
        if top.as_ref().is_none_or(|t| f.1 > t.1) {
            top = Some(f);
        }
    }
    top
}

/// `refine_one` from the start and, with the turn search on, from its best-supported turn (or
/// shift).
// (a thin part's keypoints lie near its long axis, so a fused pose can be turned tens of degrees
// about it and still count as correct; from there few pixels agree and the refinement gives up)
fn refine_searched(
    mesh: &Mesh,
    views: &[DepthView],
    grads: &[Option<Gradient>],
    start: &Pose,
    p: &DepthRefineParams,
) -> Refined {
    let base = refine_one(mesh, views, grads, start, p);
    if p.search_steps == 0 && p.search_shift_mm.is_empty() {
        return base;
    }
    let well_seen =
        p.search_below_pixels > 0 && base.success && base.pixels >= p.search_below_pixels;
    if well_seen {
        // Not searched, but scored like the searched ones, so that poses can be compared.
        let s = support(mesh, views, grads, &base.pose, p.tau_end, p);
        return Refined {
            support: Some(s),
            ..base
        };
    }
    let step = p.search_step_deg.to_radians();
    // Each round's candidates: the pose turned about, and shifted along, each principal axis.
    let neighbours = |from: Pose| {
        mesh.axes.iter().flat_map(move |axis| {
            let turns = (1..=p.search_steps).flat_map(move |k| {
                [-1.0, 1.0].map(|sign| turned(&from, &mesh.centroid, axis, sign * k as f64 * step))
            });
            let shifts = p
                .search_shift_mm
                .iter()
                .flat_map(move |&d| [-1.0, 1.0].map(|sign| shifted(&from, axis, sign * d)));
            turns.chain(shifts)
        })
    };
    let end = |r: &Refined| support(mesh, views, grads, &r.pose, p.tau_end, p);
    if p.search_refine_each {
        let short = DepthRefineParams {
            iterations: if p.search_iterations == 0 {
                p.iterations
            } else {
                p.search_iterations.min(p.iterations)
            },
            ..p.clone()
        };
        let mut best_support = if base.success { end(&base) } else { f64::MIN };
        let mut best = base;
        let mut from = *start;
        for _ in 0..p.search_rounds.max(1) {
            let bar = if best_support == f64::MIN {
                f64::MIN // the start's own refinement failed: any supported turn wins
            } else {
                best_support + p.search_margin + p.search_margin_fraction * best_support.abs()
            };
            let leaders: Vec<(f64, Refined)> = neighbours(from)
                .filter_map(|h| {
                    let r = refine_one(mesh, views, grads, &h, &short);
                    r.success.then(|| (end(&r), r)).filter(|(s, _)| *s > bar)
                })
                .collect();
            if leaders.is_empty() {
                break;
            }
            // The leaders of a shortened schedule run the full one; otherwise the leader's score stands.
            let picked = if short.iterations < p.iterations {
                best_finalist(leaders, p.search_finalists, |w, _| {
                    let d = refine_one(mesh, views, grads, &w.pose, p);
                    let s = if d.success { end(&d) } else { f64::MIN };
                    (d, s)
                })
            } else {
                best_finalist(leaders, 1, |w, s| (w, s))
            };
            let Some((done, done_support)) = picked else {
                break;
            };
            if done_support <= best_support {
                break;
            }
            best_support = done_support;
            from = done.pose;
            best = done;
        }
        let support = best.success.then_some(best_support);
        return Refined { support, ..best };
    }
    let (mut best, mut best_support) = (None, support(mesh, views, grads, start, p.tau_start, p));
    for h in neighbours(*start) {
        let s = support(mesh, views, grads, &h, p.tau_start, p);
        if s > best_support {
            (best, best_support) = (Some(h), s);
        }
    }
    let scored = |r: Refined| Refined {
        support: r.success.then(|| end(&r)),
        ..r
    };
    let Some(h) = best else { return scored(base) };
    let (alt, base) = (scored(refine_one(mesh, views, grads, &h, p)), scored(base));
    match (alt.support, base.support) {
        (Some(a), b) if b.is_none_or(|b| a > b) => alt,
        _ => base,
    }
}

/// Refines every pose of `poses` (model-to-world) against the views' depth (and, with
/// `edge_weight` > 0, their grey images' edges), each on its own.
pub fn refine_depth(
    mesh: &Mesh,
    views: &[DepthView],
    poses: &[Pose],
    p: &DepthRefineParams,
) -> Result<Vec<Refined>> {
    p.validate()?;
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
    for (i, q) in poses.iter().enumerate() {
        check_pose(q, &format!("poses[{i}]"))?;
    }
    let grads: Vec<Option<Gradient>> = views
        .par_iter()
        .map(|v| {
            v.gray
                .filter(|_| p.edge_weight > 0.0)
                .map(|g| Gradient::new(g, v.width, v.height, p.edge_sigma_px))
        })
        .collect();
    Ok(poses
        .par_iter()
        .map(|start| refine_searched(mesh, views, &grads, start, p))
        .collect())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geom::rotation_distance;
    use crate::synth;

    /// Axis-aligned boxes (min, max corners, mm) as one mesh.
    fn boxes(parts: &[([f64; 3], [f64; 3])]) -> Mesh {
        let mut v: Vec<[f64; 3]> = Vec::new();
        let mut f: Vec<[usize; 3]> = Vec::new();
        for (lo, hi) in parts {
            let o = v.len();
            for i in 0..8 {
                v.push([
                    if i & 1 == 0 { lo[0] } else { hi[0] },
                    if i & 2 == 0 { lo[1] } else { hi[1] },
                    if i & 4 == 0 { lo[2] } else { hi[2] },
                ]);
            }
            for q in [
                [0, 1, 3, 2],
                [4, 6, 7, 5],
                [0, 4, 5, 1],
                [2, 3, 7, 6],
                [0, 2, 6, 4],
                [1, 5, 7, 3],
            ] {
                f.push([o + q[0], o + q[1], o + q[2]]);
                f.push([o + q[0], o + q[2], o + q[3]]);
            }
        }
        Mesh::new(v, f).unwrap()
    }

    /// An L of two boxes (mm): no symmetry, so depth fixes all six degrees of freedom.
    fn l_part() -> Mesh {
        boxes(&[
            ([-40.0, -10.0, -3.0], [40.0, 10.0, 3.0]),
            ([-40.0, -10.0, 3.0], [-34.0, 10.0, 30.0]),
        ])
    }

    fn assert_near(r: &Refined, truth: &Pose, mm: f64, deg: f64) {
        assert!((r.pose.t - truth.t).norm() < mm, "{r:?}");
        assert!(
            rotation_distance(&r.pose.r, &truth.r).to_degrees() < deg,
            "{r:?}"
        );
    }

    fn depth_of(mesh: &Mesh, cam: &Camera, poses: &[Pose]) -> Vec<f32> {
        let placed: Vec<Vec<[f64; 3]>> = poses
            .iter()
            .map(|p| placed(mesh, &cam.w2c.compose(p)))
            .collect();
        let inst: Vec<Instance> = placed
            .iter()
            .map(|v| Instance {
                vertices: v,
                faces: &mesh.faces,
            })
            .collect();
        raster::rasterize(&cam.k, &inst, 640, 480, false)
            .unwrap()
            .0
            .depth
    }

    fn views<'a>(cams: &'a [Camera], depths: &'a [Vec<f32>]) -> Vec<DepthView<'a>> {
        cams.iter()
            .zip(depths)
            .map(|(cam, d)| DepthView {
                cam,
                width: 640,
                height: 480,
                depth: d,
                gray: None,
            })
            .collect()
    }

    /// Enough iterations to converge on exact depth (the default 4 are tuned for sensor depth).
    fn to_convergence() -> DepthRefineParams {
        DepthRefineParams {
            iterations: 30,
            ..Default::default()
        }
    }

    fn off(p: &Pose) -> Pose {
        let d = axis_angle(&Vector3::new(0.3, -0.5, 0.8).normalize(), 2f64.to_radians());
        Pose::new(d * p.r, p.t + Vector3::new(1.5, -1.0, 0.8))
    }

    #[test]
    fn an_offset_pose_is_pulled_back_onto_exact_depth() {
        let mesh = l_part();
        let truth = synth::pose(0.7, Vector3::new(0.0, 0.0, 0.0));
        let cams = synth::cameras(4, Vector3::zeros());
        let depths: Vec<Vec<f32>> = cams.iter().map(|c| depth_of(&mesh, c, &[truth])).collect();
        let p = to_convergence();
        let r = &refine_depth(&mesh, &views(&cams, &depths), &[off(&truth)], &p).unwrap()[0];
        assert!(r.success, "{r:?}");
        assert_near(r, &truth, 0.02, 0.02);
        assert!(r.pixels > 1000 && r.rmse < 0.05, "{r:?}");
    }

    #[test]
    fn depth_outside_the_band_does_not_pull() {
        // A slab 8 mm behind the part (beyond tau_start) and noise-free part depth: the slab's
        // pixels never enter, so the pose still lands on the truth.
        let mesh = l_part();
        let truth = synth::pose(0.2, Vector3::zeros());
        let cams = synth::cameras(3, Vector3::zeros());
        let depths: Vec<Vec<f32>> = cams
            .iter()
            .map(|c| {
                let mut d = depth_of(&mesh, c, &[truth]);
                let mut k = 0;
                for z in d.iter_mut() {
                    k += 1;
                    if *z > 0.0 && k % 3 == 0 {
                        *z += 8.0;
                    }
                }
                d
            })
            .collect();
        let p = to_convergence();
        let r = &refine_depth(&mesh, &views(&cams, &depths), &[off(&truth)], &p).unwrap()[0];
        assert!(r.success);
        assert_near(r, &truth, 0.05, 0.05);
    }

    #[test]
    fn a_part_lying_on_another_is_refined_on_its_own_pixels() {
        // Two parts, one 12 mm above the other and shifted: where the upper one is seen the
        // measured depth is outside the lower one's band, so neither pulls the other.
        let mesh = l_part();
        let lower = synth::pose(0.4, Vector3::zeros());
        let upper = synth::pose(1.2, Vector3::new(15.0, 5.0, 12.0));
        let cams = synth::cameras(4, Vector3::zeros());
        let depths: Vec<Vec<f32>> = cams
            .iter()
            .map(|c| depth_of(&mesh, c, &[lower, upper]))
            .collect();
        let p = to_convergence();
        let r = refine_depth(&mesh, &views(&cams, &depths), &[off(&lower), upper], &p).unwrap();
        assert!((r[0].pose.t - lower.t).norm() < 0.05, "{:?}", r[0]);
        assert!((r[1].pose.t - upper.t).norm() < 0.02, "{:?}", r[1]);
    }

    #[test]
    fn without_enough_depth_the_pose_is_left_as_it_was() {
        let mesh = l_part();
        let start = synth::pose(0.3, Vector3::zeros());
        let cams = synth::cameras(2, Vector3::zeros());
        let depths = vec![vec![0f32; 640 * 480]; 2];
        let r = &refine_depth(
            &mesh,
            &views(&cams, &depths),
            &[start],
            &DepthRefineParams::default(),
        )
        .unwrap()[0];
        assert!(!r.success);
        assert_eq!(r.pose, start);
    }

    #[test]
    fn a_pose_supported_only_by_the_wide_band_is_kept_when_asked() {
        // Depth noise uniform in +-4 mm: the 5 mm band holds nearly every part pixel, the 2.5 mm
        // band after it only ~60%. With min_pixels at 80% of the first count the second iteration
        // lacks support: by default the start comes back (failed), with keep_last_supported the
        // pose the first iteration reached (already closer to the truth).
        let mesh = l_part();
        let truth = synth::pose(0.7, Vector3::zeros());
        let cams = synth::cameras(4, Vector3::zeros());
        let depths: Vec<Vec<f32>> = cams
            .iter()
            .map(|c| {
                let mut d = depth_of(&mesh, c, &[truth]);
                for (k, z) in d.iter_mut().enumerate() {
                    if *z > 0.0 {
                        let u = ((k as u64).wrapping_mul(2_654_435_761) % 8001) as f32 / 1000.0;
                        *z += u - 4.0;
                    }
                }
                d
            })
            .collect();
        let start = off(&truth);
        let v = views(&cams, &depths);
        let one = DepthRefineParams {
            iterations: 1,
            min_pixels: 6,
            ..to_convergence()
        };
        let first = &refine_depth(&mesh, &v, &[start], &one).unwrap()[0];
        assert!(first.success, "{first:?}");
        let strict = DepthRefineParams {
            min_pixels: first.pixels * 4 / 5,
            ..to_convergence()
        };
        let gave_up = &refine_depth(&mesh, &v, &[start], &strict).unwrap()[0];
        assert!(!gave_up.success && gave_up.pose == start, "{gave_up:?}");
        let keep = DepthRefineParams {
            keep_last_supported: true,
            ..strict
        };
        let kept = &refine_depth(&mesh, &v, &[start], &keep).unwrap()[0];
        assert!(kept.success && kept.iterations == 2, "{kept:?}");
        assert!(
            kept.pose == first.pose && kept.pixels == first.pixels,
            "{kept:?}"
        );
        let err = |p: &Pose| (p.t - truth.t).norm();
        assert!(err(&kept.pose) < 0.8 * err(&start), "{kept:?}");
    }

    /// The L part seen by 4 cameras (exact depth) and a start turned 40 deg about its long axis.
    fn l_part_turned_40_deg_about_its_long_axis() -> (Mesh, Pose, Vec<Camera>, Vec<Vec<f32>>, Pose)
    {
        let mesh = l_part();
        assert!(mesh.axes[0].x.abs() > 0.95, "{:?}", mesh.axes);
        let truth = synth::pose(0.7, Vector3::zeros());
        let cams = synth::cameras(4, Vector3::zeros());
        let depths: Vec<Vec<f32>> = cams.iter().map(|c| depth_of(&mesh, c, &[truth])).collect();
        let start = turned(&truth, &mesh.centroid, &mesh.axes[0], 40f64.to_radians());
        (mesh, truth, cams, depths, start)
    }

    #[test]
    fn a_start_turned_about_the_long_axis_is_found_by_the_turn_search() {
        // 40 deg about the L's long axis: too few pixels agree for the refinement (it gives the
        // start back); one of the search's turns lies within 8 deg of the truth and converges.
        let (mesh, truth, cams, depths, start) = l_part_turned_40_deg_about_its_long_axis();
        let v = views(&cams, &depths);
        let p = DepthRefineParams {
            min_pixels: 3000,
            ..to_convergence()
        };
        let plain = &refine_depth(&mesh, &v, &[start], &p).unwrap()[0];
        assert!(!plain.success && plain.pose == start, "{plain:?}");
        let searched = DepthRefineParams {
            search_steps: 3,
            ..p
        };
        let r = &refine_depth(&mesh, &v, &[start, off(&truth)], &searched).unwrap();
        assert!(r[0].success, "{:?}", r[0]);
        assert_near(&r[0], &truth, 0.02, 0.02);
        // A start the refinement already brings home stays home.
        assert_near(&r[1], &truth, 0.02, 0.02);
        let bad = DepthRefineParams {
            search_step_deg: 0.0,
            ..searched
        };
        let e = refine_depth(&mesh, &v, &[start], &bad).unwrap_err();
        assert!(e.to_string().contains("search_step_deg"), "{e}");
    }

    #[test]
    fn a_start_slid_along_the_long_axis_is_brought_home_by_the_searchs_shifts() {
        // Slid 14 mm along the L's long axis: its own refinement stalls ~4 mm short (the slab's
        // depth agrees all along it), and no turn about the centroid undoes a slide; a shift of
        // 8 mm lands within the refinement's reach. Turns and shifts together still find the
        // turned start.
        let (mesh, truth, cams, depths, turned_start) = l_part_turned_40_deg_about_its_long_axis();
        let v = views(&cams, &depths);
        let start = shifted(&truth, &mesh.axes[0], 14.0);
        let plain = DepthRefineParams {
            min_pixels: 3000,
            ..to_convergence()
        };
        let own = &refine_depth(&mesh, &v, &[start], &plain).unwrap()[0];
        assert!(
            own.success && (own.pose.t - truth.t).norm() > 1.0,
            "{own:?}"
        );
        let turns = DepthRefineParams {
            search_steps: 3,
            search_refine_each: true,
            search_iterations: 10,
            search_rounds: 3,
            ..plain
        };
        let t = &refine_depth(&mesh, &v, &[start], &turns).unwrap()[0];
        assert!((t.pose.t - truth.t).norm() > 1.0, "{t:?}");
        let both = DepthRefineParams {
            search_shift_mm: vec![4.0, 8.0],
            ..turns.clone()
        };
        let r = &refine_depth(&mesh, &v, &[start, turned_start, off(&truth)], &both).unwrap();
        assert_near(&r[0], &truth, 0.02, 0.02);
        assert_near(&r[1], &truth, 0.02, 0.02);
        assert_near(&r[2], &truth, 0.02, 0.02);
        // Shifts alone (no turns) search too.
        let only = DepthRefineParams {
            search_steps: 0,
            ..both.clone()
        };
        assert_near(
            &refine_depth(&mesh, &v, &[start], &only).unwrap()[0],
            &truth,
            0.02,
            0.02,
        );
        for bad in [0.0, -2.0, f64::NAN] {
            let q = DepthRefineParams {
                search_shift_mm: vec![4.0, bad],
                ..both.clone()
            };
            let e = refine_depth(&mesh, &v, &[start], &q).unwrap_err();
            assert!(e.to_string().contains("search_shift_mm"), "{e}");
        }
    }

    #[test]
    fn more_finalists_never_end_a_round_less_supported_and_the_best_finished_one_wins() {
        // One round, a 1-iteration short schedule (a poor forecast of where a turn ends): the
        // leader alone (1 finalist) against the 6 best after it each refined to the end. The
        // finalists include the leader, so they never end less supported (on this exact depth
        // every start ends as well supported either way: the rule itself is checked below).
        let mesh = l_part();
        let truth = synth::pose(0.7, Vector3::zeros());
        let cams = synth::cameras(2, Vector3::zeros());
        let depths: Vec<Vec<f32>> = cams.iter().map(|c| depth_of(&mesh, c, &[truth])).collect();
        let v = views(&cams, &depths);
        let starts: Vec<Pose> = (0..3)
            .flat_map(|a| [-70.0, -50.0, -35.0, 35.0, 50.0, 70.0].map(|d: f64| (a, d)))
            .map(|(a, deg)| {
                turned(
                    &off(&truth),
                    &mesh.centroid,
                    &mesh.axes[a],
                    deg.to_radians(),
                )
            })
            .collect();
        let one = DepthRefineParams {
            min_pixels: 3000,
            search_steps: 4,
            search_step_deg: 6.0,
            search_refine_each: true,
            search_iterations: 1,
            ..to_convergence()
        };
        let six = DepthRefineParams {
            search_finalists: 6,
            ..one.clone()
        };
        let (r1, r6) = (
            refine_depth(&mesh, &v, &starts, &one).unwrap(),
            refine_depth(&mesh, &v, &starts, &six).unwrap(),
        );
        for (a, b) in r1.iter().zip(&r6) {
            let (sa, sb) = (a.support.unwrap_or(f64::MIN), b.support.unwrap_or(f64::MIN));
            assert!(sb >= sa, "{a:?} {b:?}");
        }
        // The rule itself: the short schedule's leader (support 9) falls to 4 when refined to the
        // end, the runner-up (8) rises to 7: one finalist keeps the leader, two the runner-up; the
        // third (5) is not refined on with two.
        let leader = |mm: f64| Refined {
            pose: Pose::new(Matrix3::identity(), Vector3::new(mm, 0.0, 0.0)),
            success: true,
            pixels: 0,
            rmse: 0.0,
            edges: 0,
            iterations: 0,
            support: None,
        };
        let leaders = || vec![(5.0, leader(3.0)), (9.0, leader(1.0)), (8.0, leader(2.0))];
        let finish = |w: Refined, _| {
            let s = [0.0, 4.0, 7.0, 6.0][w.pose.t.x as usize];
            (w, s)
        };
        let x = |k| best_finalist(leaders(), k, finish).map(|(w, s)| (w.pose.t.x, s));
        assert_eq!(x(1), Some((1.0, 4.0)));
        assert_eq!(x(2), Some((2.0, 7.0)));
        assert_eq!(x(3), Some((2.0, 7.0)));
        assert_eq!(best_finalist(Vec::new(), 3, finish).map(|(_, s)| s), None);
        // 1 finalist is the default; 0 names the field.
        assert_eq!(DepthRefineParams::default().search_finalists, 1);
        let e = refine_depth(
            &mesh,
            &v,
            &starts[..1],
            &DepthRefineParams {
                search_finalists: 0,
                ..one
            },
        )
        .unwrap_err();
        assert!(e.to_string().contains("search_finalists"), "{e}");
    }

    #[test]
    fn refining_every_turn_brings_home_a_start_its_own_refinement_cannot_hold() {
        // 40 deg about the long axis with a high pixel floor: the refinement gives the start back;
        // every turn of it is refined for 10 iterations, the best supported runs on and wins.
        let (mesh, truth, cams, depths, start) = l_part_turned_40_deg_about_its_long_axis();
        let v = views(&cams, &depths);
        let plain = DepthRefineParams {
            min_pixels: 3000,
            ..to_convergence()
        };
        assert!(!refine_depth(&mesh, &v, &[start], &plain).unwrap()[0].success);
        let p = DepthRefineParams {
            search_steps: 3,
            search_refine_each: true,
            search_iterations: 10,
            ..plain.clone()
        };
        let near = off(&truth);
        let r = &refine_depth(&mesh, &v, &[start, near], &p).unwrap();
        assert_near(&r[0], &truth, 0.02, 0.02);
        assert!(r[0].support.is_some_and(|s| s > 0.0), "{:?}", r[0]);
        // A start the refinement brings home stays home.
        assert_near(&r[1], &truth, 0.02, 0.02);
        // More rounds only ever keep a better-supported pose.
        let three = DepthRefineParams {
            search_rounds: 3,
            ..p.clone()
        };
        let r3 = &refine_depth(&mesh, &v, &[start], &three).unwrap()[0];
        assert!(r3.support >= r[0].support, "{r3:?}");
        // A margin no turn can beat leaves the start's own refinement; so does the pixel gate
        // (a start whose refinement keeps that many pixels is not searched), which still scores
        // the pose like the search does, so that poses can be compared.
        let own = &refine_depth(&mesh, &v, &[near], &plain).unwrap()[0];
        let mut supports = Vec::new();
        for q in [
            DepthRefineParams {
                search_margin: 1e9,
                ..p.clone()
            },
            DepthRefineParams {
                search_margin_fraction: 1e6,
                ..p.clone()
            },
            DepthRefineParams {
                search_below_pixels: own.pixels,
                ..p.clone()
            },
        ] {
            let kept = &refine_depth(&mesh, &v, &[near], &q).unwrap()[0];
            assert_eq!(kept.pose, own.pose);
            supports.push(kept.support);
        }
        assert!(
            supports[0].is_some() && supports.iter().all(|s| *s == supports[0]),
            "{supports:?}"
        );
        // The search off: no support.
        assert!(own.support.is_none(), "{own:?}");
        // A margin in proportion to the support never blocks a start whose own refinement failed.
        let proportional = DepthRefineParams {
            search_margin_fraction: 1e6,
            ..p.clone()
        };
        let home = &refine_depth(&mesh, &v, &[start], &proportional).unwrap()[0];
        assert_near(home, &truth, 0.02, 0.02);
        for (bad, field) in [
            (
                DepthRefineParams {
                    search_margin: -1.0,
                    ..p.clone()
                },
                "search_margin",
            ),
            (
                DepthRefineParams {
                    search_margin_fraction: f64::NAN,
                    ..p
                },
                "search_margin_fraction",
            ),
        ] {
            let e = refine_depth(&mesh, &v, &[start], &bad).unwrap_err();
            assert!(e.to_string().contains(field), "{e}");
        }
    }

    #[test]
    fn bad_parameters_and_inputs_are_errors_naming_the_field() {
        let mesh = l_part();
        let cams = synth::cameras(1, Vector3::zeros());
        let good = vec![vec![0f32; 640 * 480]];
        let start = [synth::pose(0.3, Vector3::zeros())];
        let bad = DepthRefineParams {
            tau_end: 6.0,
            ..Default::default()
        };
        let e = refine_depth(&mesh, &views(&cams, &good), &start, &bad).unwrap_err();
        assert!(e.to_string().contains("tau_end"), "{e}");
        let short = vec![vec![0f32; 10]];
        let e = refine_depth(
            &mesh,
            &views(&cams, &short),
            &start,
            &DepthRefineParams::default(),
        )
        .unwrap_err();
        assert!(e.to_string().contains("views[0].depth"), "{e}");
        let nan = [Pose::new(
            Matrix3::identity(),
            Vector3::new(f64::NAN, 0.0, 0.0),
        )];
        let e = refine_depth(
            &mesh,
            &views(&cams, &good),
            &nan,
            &DepthRefineParams::default(),
        )
        .unwrap_err();
        assert!(e.to_string().contains("poses[0]"), "{e}");
        assert!(Mesh::new(vec![[0.0; 3]; 3], vec![[0, 1, 5]]).is_err());
    }

    fn grey_view<'a>(cam: &'a Camera, depth: &'a [f32], gray: &'a [f32]) -> DepthView<'a> {
        DepthView {
            cam,
            width: 640,
            height: 480,
            depth,
            gray: Some(gray),
        }
    }

    /// A 60 x 40 x 4 mm plate 600 mm under a camera looking straight down.
    fn plate_under_a_camera() -> (Mesh, Camera) {
        let k = Matrix3::new(600.0, 0.0, 320.0, 0.0, 600.0, 240.0, 0.0, 0.0, 1.0);
        let r_c2w = Matrix3::from_columns(&[Vector3::x(), -Vector3::y(), -Vector3::z()]);
        let c2w = Pose::new(r_c2w, Vector3::new(0.0, 0.0, 600.0));
        let plate = boxes(&[([-30.0, -20.0, -2.0], [30.0, 20.0, 2.0])]);
        (
            plate,
            Camera::new(k, c2w.inverse(), Some((640, 480))).unwrap(),
        )
    }

    #[test]
    fn the_outline_fixes_a_sideways_offset_that_depth_cannot_see() {
        // Seen from straight above, the plate's depth is the same wherever it lies sideways: only
        // the silhouette term can bring it back.
        let (mesh, cam) = plate_under_a_camera();
        let truth = Pose::new(axis_angle(&Vector3::z(), 0.3), Vector3::new(0.0, 0.0, 0.0));
        let depth = depth_of(&mesh, &cam, &[truth]);
        let gray: Vec<f32> = depth
            .iter()
            .map(|&d| if d > 0.0 { 200.0 } else { 50.0 })
            .collect();
        let view = [grey_view(&cam, &depth, &gray)];
        let start = Pose::new(truth.r, Vector3::new(1.2, -0.9, 0.0));
        let depth_only = &refine_depth(&mesh, &view, &[start], &to_convergence()).unwrap()[0];
        assert!((depth_only.pose.t - truth.t).norm() > 1.0, "{depth_only:?}");
        let p = DepthRefineParams {
            edge_weight: 4.0,
            ..to_convergence()
        };
        let r = &refine_depth(&mesh, &view, &[start], &p).unwrap()[0];
        assert!(r.success && r.edges > 150, "{r:?}");
        // (the grey image is the pixel-sampled mask: its stairs along the 17 deg edges cost ~0.1 deg)
        assert_near(r, &truth, 0.1, 0.2);
    }

    /// A shiny plate on a floor: stereo finds one pixel in 30 of it and all of the floor; the grey
    /// image shows the plate. Returns the plate, its view, the truth and the truth turned 20 deg.
    fn a_barely_seen_plate_on_a_floor() -> (Mesh, Camera, Vec<f32>, Vec<f32>, Pose, Pose) {
        let (plate, cam) = plate_under_a_camera();
        let floor = boxes(&[([-200.0, -200.0, -12.0], [200.0, 200.0, -2.0])]);
        let truth = Pose::new(axis_angle(&Vector3::z(), 0.3), Vector3::zeros());
        let on_plate = depth_of(&plate, &cam, &[truth]);
        let under = depth_of(&floor, &cam, &[truth]);
        let depth: Vec<f32> = (0..on_plate.len())
            .map(|i| match on_plate[i] > 0.0 {
                true if i % 30 == 0 => on_plate[i],
                true => 0.0,
                false => under[i],
            })
            .collect();
        let gray: Vec<f32> = on_plate
            .iter()
            .map(|&d| if d > 0.0 { 200.0 } else { 50.0 })
            .collect();
        let turn = Pose::new(axis_angle(&Vector3::z(), 0.3 + 20f64.to_radians()), truth.t);
        (plate, cam, depth, gray, truth, turn)
    }

    #[test]
    fn the_outline_tells_a_barely_seen_plate_from_a_turn_onto_the_floor() {
        // Turned 20 deg, the plate covers floor that agrees within the wide band, so depth alone
        // prefers the turn; the outline (the plate's edges in the grey image) prefers the truth.
        let (plate, cam, depth, gray, truth, turn) = a_barely_seen_plate_on_a_floor();
        let p = DepthRefineParams {
            edge_weight: 4.0,
            ..Default::default()
        };
        let view = [grey_view(&cam, &depth, &gray)];
        let grads = [Some(Gradient::new(&gray, 640, 480, p.edge_sigma_px))];
        let score = |pose: &Pose, g: &[Option<Gradient>]| support(&plate, &view, g, pose, 5.0, &p);
        assert!(score(&turn, &[None]) > score(&truth, &[None]) + 100.0);
        assert!(score(&truth, &grads) > score(&turn, &grads) + 100.0);
    }

    /// A 40 x 40 x 20 mm block 600 mm from a camera tilted 40 deg about x, so that its top and
    /// one side show, and a grey image shaded per face (`top`, `side`; the floor 50).
    fn an_oblique_block(top: f32, side: f32) -> (Mesh, Camera, Vec<f32>, Vec<f32>) {
        let k = Matrix3::new(600.0, 0.0, 320.0, 0.0, 600.0, 240.0, 0.0, 0.0, 1.0);
        let down = Matrix3::from_columns(&[Vector3::x(), -Vector3::y(), -Vector3::z()]);
        let r_c2w = axis_angle(&Vector3::x(), 40f64.to_radians()) * down;
        let c2w = Pose::new(r_c2w, r_c2w * Vector3::new(0.0, 0.0, -600.0));
        let cam = Camera::new(k, c2w.inverse(), Some((640, 480))).unwrap();
        let block = boxes(&[([-20.0, -20.0, -10.0], [20.0, 20.0, 10.0])]);
        let pose = Pose::new(Matrix3::identity(), Vector3::zeros());
        let v = placed(&block, &cam.w2c.compose(&pose));
        let inst = Instance {
            vertices: &v,
            faces: &block.faces,
        };
        let r = raster::rasterize_faces(&cam.k, &inst, 640, 480);
        let depth = r
            .depth
            .iter()
            .map(|&d| if d > 0.0 { d } else { 0.0 })
            .collect();
        let gray = r
            .index
            .iter()
            .map(|&f| match f {
                f if f < 0 => 50.0,
                // (the helper's boxes wind inwards: the top's normal points down)
                f if block.normals[f as usize].z.abs() > 0.5 => top,
                _ => side,
            })
            .collect();
        (block, cam, depth, gray)
    }

    #[test]
    fn creases_count_in_the_searchs_score_plus_on_an_image_edge_and_minus_on_none() {
        let base = DepthRefineParams {
            edge_weight: 4.0,
            ..Default::default()
        };
        let with = |w: f64| DepthRefineParams {
            search_crease_weight: w,
            ..base.clone()
        };
        let truth = Pose::new(Matrix3::identity(), Vector3::zeros());
        let score = |top: f32, side: f32, w: f64| {
            let (block, cam, depth, gray) = an_oblique_block(top, side);
            let view = [grey_view(&cam, &depth, &gray)];
            let grads = [Some(Gradient::new(&gray, 640, 480, base.edge_sigma_px))];
            support(&block, &view, &grads, &truth, 2.0, &with(w))
        };
        // The top-to-side crease is ~40 px long: shaded apart, it adds; shaded alike, it costs;
        // twice the weight, twice as much either way.
        let gain = score(200.0, 100.0, 1.0) - score(200.0, 100.0, 0.0);
        assert!(gain > 4.0 * 30.0, "{gain}");
        assert!((score(200.0, 100.0, 2.0) - score(200.0, 100.0, 0.0) - 2.0 * gain).abs() < 1e-6);
        let cost = score(200.0, 200.0, 0.0) - score(200.0, 200.0, 1.0);
        assert!(cost > 4.0 * 30.0, "{cost}");
        // Cleared by more than the block's half-width from the outline, no crease is left.
        let (block, cam, depth, gray) = an_oblique_block(200.0, 100.0);
        let view = [grey_view(&cam, &depth, &gray)];
        let grads = [Some(Gradient::new(&gray, 640, 480, base.edge_sigma_px))];
        let cleared = DepthRefineParams {
            crease_clear_px: 40.0,
            ..with(1.0)
        };
        assert_eq!(
            support(&block, &view, &grads, &truth, 2.0, &cleared),
            support(&block, &view, &grads, &truth, 2.0, &with(0.0))
        );
        // The refinement does not read it; bad values are errors naming the field.
        let (block, cam, depth, gray) = an_oblique_block(200.0, 100.0);
        let view = [grey_view(&cam, &depth, &gray)];
        let start = Pose::new(
            axis_angle(&Vector3::z(), 0.02),
            Vector3::new(0.8, -0.6, 0.5),
        );
        let a = &refine_depth(&block, &view, &[start], &with(0.0)).unwrap()[0];
        let b = &refine_depth(&block, &view, &[start], &with(3.0)).unwrap()[0];
        assert_eq!((a.pose.r, a.pose.t), (b.pose.r, b.pose.t));
        for bad in [-1.0, f64::NAN] {
            let e = refine_depth(&block, &view, &[start], &with(bad)).unwrap_err();
            assert!(e.to_string().contains("search_crease_weight"), "{e}");
        }
        for bad in [0.0, 180.0, f64::NAN] {
            let q = DepthRefineParams {
                search_crease_deg: bad,
                ..base.clone()
            };
            let e = refine_depth(&block, &view, &[start], &q).unwrap_err();
            assert!(e.to_string().contains("search_crease_deg"), "{e}");
        }
    }

    #[test]
    fn distance_outside_counts_chessboard_steps_to_the_nearest_uncovered_pixel() {
        // A 7 x 5 window covered but for its left column: the border beyond counts as uncovered.
        let (w, h) = (7, 5);
        let index: Vec<i32> = (0..w * h)
            .map(|i| if i % w == 0 { -1 } else { 0 })
            .collect();
        let d = distance_outside(&index, w, h);
        assert_eq!(&d[0..w], &[0, 1, 1, 1, 1, 1, 1]);
        assert_eq!(&d[2 * w..3 * w], &[0, 1, 2, 3, 3, 2, 1]);
    }

    #[test]
    fn the_refinements_crease_pull_brings_an_offset_block_home() {
        // Depth only on the top face (the sides shiny), its outline and crease edges in the image:
        // with the creases pulled as well the offset start ends nearer the truth.
        let (block, cam, full, gray) = an_oblique_block(200.0, 100.0);
        let depth: Vec<f32> = full
            .iter()
            .zip(&gray)
            .map(|(&d, &g)| if g == 200.0 { d } else { 0.0 })
            .collect();
        let view = [grey_view(&cam, &depth, &gray)];
        let truth = Pose::new(Matrix3::identity(), Vector3::zeros());
        let start = Pose::new(
            axis_angle(&Vector3::z(), 0.02),
            Vector3::new(0.8, -0.6, 0.5),
        );
        let off = |crease_weight: f64| {
            let p = DepthRefineParams {
                edge_weight: 4.0,
                crease_weight,
                ..to_convergence()
            };
            let r = refine_depth(&block, &view, &[start], &p).unwrap().remove(0);
            assert!(r.success, "{crease_weight}: {r:?}");
            // (the grey image is the pixel-sampled mask: its stairs cost a few tenths of a degree)
            assert_near(&r, &truth, 0.3, 0.4);
            (r.pose.t - truth.t).norm()
        };
        // The outline alone leaves the block ~0.25 mm off along the crease's normal.
        let (alone, pulled) = (off(0.0), off(4.0));
        assert!(pulled < 0.08 && pulled < alone / 3.0, "{alone} {pulled}");
        // Per crease pixel at a reference focal length: a view at half the reference pulls half.
        let refined = |crease_weight: f64, crease_focal_px: Option<f64>| {
            let p = DepthRefineParams {
                edge_weight: 4.0,
                crease_weight,
                crease_focal_px,
                ..to_convergence()
            };
            let r = refine_depth(&block, &view, &[start], &p).unwrap().remove(0);
            (r.pose.r, r.pose.t)
        };
        let fx = cam.k[(0, 0)];
        assert_eq!(refined(4.0, Some(2.0 * fx)), refined(2.0, None));
        assert_eq!(refined(4.0, Some(fx)), refined(4.0, None));
        for bad in [0.0, f64::NAN] {
            let q = DepthRefineParams {
                crease_focal_px: Some(bad),
                ..to_convergence()
            };
            let e = refine_depth(&block, &view, &[start], &q).unwrap_err();
            assert!(e.to_string().contains("crease_focal_px"), "{e}");
        }
        let bad = DepthRefineParams {
            crease_weight: -1.0,
            ..to_convergence()
        };
        let e = refine_depth(&block, &view, &[start], &bad).unwrap_err();
        assert!(e.to_string().contains("crease_weight"), "{e}");
    }

    #[test]
    fn the_searchs_outline_weight_sets_what_the_outline_counts_in_its_score_alone() {
        let (plate, cam, depth, gray, truth, turn) = a_barely_seen_plate_on_a_floor();
        let view = [grey_view(&cam, &depth, &gray)];
        let base = DepthRefineParams {
            edge_weight: 4.0,
            ..Default::default()
        };
        let grads = [Some(Gradient::new(&gray, 640, 480, base.edge_sigma_px))];
        let with = |w: Option<f64>| DepthRefineParams {
            search_outline_weight: w,
            ..base.clone()
        };
        let score = |pose: &Pose, w| support(&plate, &view, &grads, pose, 5.0, &with(w));
        // None: the refinement's own edge_weight.
        assert_eq!(score(&truth, None), score(&truth, Some(4.0)));
        // 0: depth alone, which prefers the turn, though the refinement still pulls the outline.
        assert!(score(&turn, Some(0.0)) > score(&truth, Some(0.0)) + 100.0);
        // Heavier: the truth's lead grows with the weight.
        let lead = |w| score(&truth, Some(w)) - score(&turn, Some(w));
        assert!(
            lead(16.0) > lead(4.0) + 100.0,
            "{} {}",
            lead(16.0),
            lead(4.0)
        );
        // The refinement itself does not read the search's weight.
        let start = Pose::new(truth.r, Vector3::new(1.2, -0.9, 0.0));
        let a = &refine_depth(&plate, &view, &[start], &with(None)).unwrap()[0];
        let b = &refine_depth(&plate, &view, &[start], &with(Some(16.0))).unwrap()[0];
        assert_eq!((a.pose.r, a.pose.t), (b.pose.r, b.pose.t));
        for bad in [-1.0, f64::NAN, f64::INFINITY] {
            let e = refine_depth(&plate, &view, &[start], &with(Some(bad))).unwrap_err();
            assert!(e.to_string().contains("search_outline_weight"), "{e}");
        }
        // Per contour pixel at a reference focal length: a view at twice the reference counts
        // the outline twice, one at the reference as the plain weight.
        let fx = cam.k[(0, 0)];
        let at = |f: f64, w| {
            let q = DepthRefineParams {
                search_outline_focal_px: Some(f),
                ..with(Some(w))
            };
            support(&plate, &view, &grads, &truth, 5.0, &q)
        };
        assert_eq!(at(fx, 4.0), score(&truth, Some(4.0)));
        assert!((at(fx / 2.0, 4.0) - score(&truth, Some(8.0))).abs() < 1e-9);
        for bad in [0.0, -500.0, f64::NAN] {
            let q = DepthRefineParams {
                search_outline_focal_px: Some(bad),
                ..base.clone()
            };
            let e = refine_depth(&plate, &view, &[start], &q).unwrap_err();
            assert!(e.to_string().contains("search_outline_focal_px"), "{e}");
        }
    }

    #[test]
    fn a_grey_image_of_the_wrong_size_is_an_error_naming_it() {
        let (mesh, cam) = plate_under_a_camera();
        let depth = vec![0f32; 640 * 480];
        let gray = vec![0f32; 100];
        let view = [grey_view(&cam, &depth, &gray)];
        let start = [Pose::new(Matrix3::identity(), Vector3::zeros())];
        let e = refine_depth(&mesh, &view, &start, &DepthRefineParams::default()).unwrap_err();
        assert!(e.to_string().contains("views[0].gray"), "{e}");
        let bad = DepthRefineParams {
            edge_weight: -1.0,
            ..Default::default()
        };
        let e = refine_depth(&mesh, &view[..0], &start, &bad).unwrap_err();
        assert!(e.to_string().contains("edge_weight"), "{e}");
    }
}
