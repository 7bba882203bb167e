//! Point-to-plane ICP of a scene cloud against a dense model sampling with normals.
//!
//! The model's search structures are built once in [`ModelIndex`] and reused by every call (and
//! every hypothesis): a closest-point grid ([`ClosestGrid`]) answers the queries near the surface,
//! a kd-tree the rest. Each iteration's nearest-neighbour search starts from the previous
//! correspondence's distance as an upper bound, which prunes most of the tree once the alignment
//! settles, and stays exact either way. Scene points are moved into the model frame each
//! iteration, so neither structure ever changes. A Tukey biweight on the point-to-plane residual
//! and a correspondence distance that shrinks as the alignment improves make the estimate robust
//! to residual outliers. An [`IcpRun`] can stop and go on, so that many starts can be tried briefly.

use crate::error::{CoreError, Result};
use crate::geom::closest_grid::{ClosestGrid, Lookup};
use crate::geom::kdtree::KdTree3;
use crate::geom::transform::{check_finite, check_pose, exp_so3, Pose};
use nalgebra::{Matrix6, Vector3, Vector6};
use rayon::prelude::*;
use std::sync::OnceLock;

/// Model points with unit normals, their kd-tree and their closest-point grid.
pub struct ModelIndex {
    points: Vec<Vector3<f64>>,
    normals: Vec<Vector3<f64>>,
    tree: KdTree3,
    /// Built on the first search: most queries are answered by it, the rest by the tree.
    grid: OnceLock<Option<ClosestGrid>>,
    /// Diagonal of the axis-aligned bounding box: a cheap upper bound on the diameter.
    bbox_diagonal: f64,
}

impl std::fmt::Debug for ModelIndex {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ModelIndex")
            .field("points", &self.points.len())
            .field("bbox_diagonal", &self.bbox_diagonal)
            .finish()
    }
}

impl ModelIndex {
    /// Normals are normalised here; zero or non-finite normals are an error.
    pub fn new(points: Vec<Vector3<f64>>, normals: Vec<Vector3<f64>>) -> Result<Self> {
        if points.is_empty() {
            return Err(CoreError::input("points", "model has no points"));
        }
        if normals.len() != points.len() {
            return Err(CoreError::input(
                "normals",
                "one normal per model point required",
            ));
        }
        if points.len() > u32::MAX as usize {
            return Err(CoreError::input("points", "too many points"));
        }
        check_finite(&points, "points")?;
        check_finite(&normals, "normals")?;
        let mut unit = Vec::with_capacity(normals.len());
        for (i, n) in normals.iter().enumerate() {
            let l = n.norm();
            if l < 1e-12 {
                return Err(CoreError::input("normals", format!("normal {i} is zero")));
            }
            unit.push(n / l);
        }
        let arr: Vec<[f64; 3]> = points.iter().map(|p| [p.x, p.y, p.z]).collect();
        let tree = KdTree3::new(&arr);
        let mut lo = points[0];
        let mut hi = points[0];
        for p in &points {
            lo = lo.inf(p);
            hi = hi.sup(p);
        }
        Ok(ModelIndex {
            points,
            normals: unit,
            tree,
            grid: OnceLock::new(),
            bbox_diagonal: (hi - lo).norm(),
        })
    }

    pub fn len(&self) -> usize {
        self.points.len()
    }
    pub fn is_empty(&self) -> bool {
        self.points.is_empty()
    }
    pub fn points(&self) -> &[Vector3<f64>] {
        &self.points
    }
    pub fn bbox_diagonal(&self) -> f64 {
        self.bbox_diagonal
    }

    /// Index and squared distance of the nearest model point (model frame).
    #[inline]
    pub fn nearest(&self, q: &Vector3<f64>) -> (usize, f64) {
        // The tree is never empty (checked in `new`).
        self.tree
            .nearest(&[q.x, q.y, q.z])
            .unwrap_or((0, f64::INFINITY))
    }

    /// The nearest model point if its squared distance is at most `bound2`.
    #[inline]
    pub fn nearest_within(&self, q: &Vector3<f64>, bound2: f64) -> Option<(usize, f64)> {
        let q = [q.x, q.y, q.z];
        let grid = self.grid.get_or_init(|| {
            let pts: Vec<[f64; 3]> = self.points.iter().map(|p| [p.x, p.y, p.z]).collect();
            ClosestGrid::new(&pts)
        });
        match grid.as_ref().map(|g| g.nearest_within(&q, bound2)) {
            Some(Lookup::Found(hit)) => hit,
            _ => self.tree.nearest_within(&q, bound2),
        }
    }
}

/// Robust kernel on the point-to-plane residual r with scale c.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Kernel {
    /// Plain least squares.
    L2,
    /// w = 1 for |r| ≤ c, c/|r| beyond.
    Huber,
    /// w = (1 − (r/c)²)² for |r| < c, 0 beyond: outliers get exactly no weight.
    Tukey,
}

impl std::str::FromStr for Kernel {
    type Err = CoreError;
    fn from_str(s: &str) -> Result<Self> {
        match s.to_ascii_lowercase().as_str() {
            "l2" | "none" => Ok(Kernel::L2),
            "huber" => Ok(Kernel::Huber),
            "tukey" => Ok(Kernel::Tukey),
            _ => Err(CoreError::input("kernel", format!("unknown kernel '{s}'"))),
        }
    }
}

impl Kernel {
    #[inline]
    fn weight(self, r: f64, c: f64) -> f64 {
        match self {
            Kernel::L2 => 1.0,
            Kernel::Huber => {
                let a = r.abs();
                if a <= c {
                    1.0
                } else {
                    c / a
                }
            }
            Kernel::Tukey => {
                let u = r / c;
                if u.abs() >= 1.0 {
                    0.0
                } else {
                    let v = 1.0 - u * u;
                    v * v
                }
            }
        }
    }
}

#[derive(Debug, Clone, PartialEq)]
pub struct IcpParams {
    pub max_iterations: usize,
    /// Initial correspondence distance (mm); must cover the initial misalignment.
    pub max_corr_dist: f64,
    /// Smallest correspondence distance (mm) the schedule shrinks to.
    pub min_corr_dist: f64,
    /// Per-iteration factor bounding how fast the correspondence distance shrinks; the distance
    /// also never falls below 3× the RMS point-to-plane residual of the current matches, so a large
    /// misalignment is not cut off before it has been corrected.
    pub shrink: f64,
    pub kernel: Kernel,
    /// Kernel scale as a fraction of the current correspondence distance.
    pub kernel_scale: f64,
    /// Converged when the update is below these (rad, mm) once the distance has settled.
    pub eps_rotation: f64,
    pub eps_translation: f64,
    /// Final statistics count a scene point as inlier within this distance (mm) of the model.
    pub inlier_dist: f64,
    /// `success` requires at least this inlier fraction.
    pub min_inlier_fraction: f64,
    /// At most this many scene points are used (deterministic stride subsampling); 0 = all.
    pub max_points: usize,
    /// While the correspondence distance is still shrinking (coarse alignment), iterate on a
    /// stride subsample of this many of those points; the iterations after it has settled, and the
    /// convergence test, use them all. 0 = always all.
    pub coarse_points: usize,
}

impl Default for IcpParams {
    fn default() -> Self {
        IcpParams {
            max_iterations: 30,
            max_corr_dist: 20.0,
            min_corr_dist: 1.0,
            shrink: 0.7,
            kernel: Kernel::Tukey,
            kernel_scale: 1.0,
            eps_rotation: 1e-6,
            eps_translation: 1e-4,
            inlier_dist: 2.0,
            min_inlier_fraction: 0.8,
            max_points: 0,
            coarse_points: 0,
        }
    }
}

impl IcpParams {
    pub fn validate(&self) -> Result<()> {
        let pos = crate::error::positive;
        pos(self.max_corr_dist, "max_corr_dist")?;
        pos(self.min_corr_dist, "min_corr_dist")?;
        pos(self.kernel_scale, "kernel_scale")?;
        pos(self.inlier_dist, "inlier_dist")?;
        if !(self.shrink > 0.0 && self.shrink <= 1.0) {
            return Err(CoreError::input("shrink", "must be in (0, 1]"));
        }
        if !(self.eps_rotation >= 0.0 && self.eps_translation >= 0.0) {
            return Err(CoreError::input("eps", "must be >= 0"));
        }
        if !(0.0..=1.0).contains(&self.min_inlier_fraction) {
            return Err(CoreError::input("min_inlier_fraction", "must be in [0, 1]"));
        }
        if self.min_corr_dist > self.max_corr_dist {
            return Err(CoreError::input(
                "min_corr_dist",
                "must be <= max_corr_dist",
            ));
        }
        Ok(())
    }
}

#[derive(Debug, Clone, PartialEq)]
pub struct IcpResult {
    /// Refined model-to-world pose.
    pub pose: Pose,
    /// RMS point-to-plane residual (mm) of the inliers.
    pub rmse: f64,
    /// Fraction of the used scene points within `inlier_dist` of the model.
    pub inlier_fraction: f64,
    pub iterations: usize,
    /// The update fell below the epsilons after the correspondence distance had settled.
    pub converged: bool,
    /// `converged` and enough inliers: the only flag to trust the pose by.
    pub success: bool,
}

/// Sums of one chunk of correspondences: upper triangle of JᵀWJ, JᵀWr, and statistics.
#[derive(Clone, Copy, Default)]
struct Acc {
    h: [f64; 21],
    g: [f64; 6],
    n: usize,
    d2: f64,
}

impl Acc {
    fn merge(&mut self, o: &Acc) {
        for i in 0..21 {
            self.h[i] += o.h[i];
        }
        for i in 0..6 {
            self.g[i] += o.g[i];
        }
        self.n += o.n;
        self.d2 += o.d2;
    }

    /// Adds one correspondence's Jacobian row [q × n, n] with weight `w` and residual `r`.
    #[inline]
    fn add_row(&mut self, qxn: &Vector3<f64>, n: &Vector3<f64>, w: f64, r: f64) {
        let jv = [qxn.x, qxn.y, qxn.z, n.x, n.y, n.z];
        let mut k = 0;
        for r0 in 0..6 {
            for c0 in r0..6 {
                self.h[k] += w * jv[r0] * jv[c0];
                k += 1;
            }
            self.g[r0] += w * jv[r0] * r;
        }
    }
}

/// Chunk size for the parallel accumulation. Fixed chunks, summed in order, keep the result
/// bit-identical whatever the thread count.
const CHUNK: usize = 512;

fn subsample(scene: &[Vector3<f64>], max_points: usize) -> Vec<Vector3<f64>> {
    if max_points == 0 || scene.len() <= max_points {
        return scene.to_vec();
    }
    let step = scene.len() as f64 / max_points as f64;
    (0..max_points)
        .map(|i| scene[((i as f64 * step) as usize).min(scene.len() - 1)])
        .collect()
}

fn stats_world_to_model(
    model: &ModelIndex,
    pts: &[Vector3<f64>],
    a: &Pose,
    inlier_dist: f64,
) -> (f64, f64) {
    let il2 = inlier_dist * inlier_dist;
    let (n_in, r2): (usize, f64) = pts
        .par_chunks(CHUNK)
        .map(|chunk| {
            let mut n = 0usize;
            let mut r2 = 0.0;
            for s in chunk {
                let q = a.apply(s);
                // Only matches within the inlier distance count: bound the search by it.
                if let Some((j, _)) = model.nearest_within(&q, il2) {
                    let r = model.normals[j].dot(&(q - model.points[j]));
                    n += 1;
                    r2 += r * r;
                }
            }
            (n, r2)
        })
        .collect::<Vec<_>>()
        .into_iter()
        .fold((0, 0.0), |x, y| (x.0 + y.0, x.1 + y.1));
    let frac = if pts.is_empty() {
        0.0
    } else {
        n_in as f64 / pts.len() as f64
    };
    let rmse = if n_in > 0 {
        (r2 / n_in as f64).sqrt()
    } else {
        f64::INFINITY
    };
    (rmse, frac)
}

/// Inlier RMSE (point-to-plane, mm) and inlier fraction of `scene` (subsampled as ICP would) at
/// the model-to-world `pose`, with ICP's `inlier_dist` and `max_points`.
pub fn icp_stats(
    model: &ModelIndex,
    scene: &[Vector3<f64>],
    pose: &Pose,
    p: &IcpParams,
) -> (f64, f64) {
    let pts = subsample(scene, p.max_points);
    stats_world_to_model(model, &pts, &pose.inverse(), p.inlier_dist)
}

/// Aligns `model` to the world-frame `scene` starting from the model-to-world pose `init`.
pub fn icp(
    model: &ModelIndex,
    scene: &[Vector3<f64>],
    init: &Pose,
    p: &IcpParams,
) -> Result<IcpResult> {
    let mut run = IcpRun::new(model, scene, init, p)?;
    run.run_to(p.max_iterations);
    Ok(run.result())
}

/// An ICP alignment that can stop after some iterations and go on later exactly as if it had not
/// stopped (so that many starts can be tried briefly and the promising ones finished).
pub struct IcpRun<'a> {
    model: &'a ModelIndex,
    p: &'a IcpParams,
    pts: Vec<Vector3<f64>>,
    coarse: Vec<Vector3<f64>>,
    /// World → model; updated on the left: a ← δ ∘ a.
    a: Pose,
    dmax: f64,
    prev: Vec<u32>,
    prev_coarse: Vec<u32>,
    /// Coarse until the correspondence distance settles (never, without a subsample).
    fine: bool,
    iterations: usize,
    converged: bool,
    /// The last step failed (too few matches or a failed solve): no more iterations.
    stuck: bool,
}

impl<'a> IcpRun<'a> {
    pub fn new(
        model: &'a ModelIndex,
        scene: &[Vector3<f64>],
        init: &Pose,
        p: &'a IcpParams,
    ) -> Result<Self> {
        check_icp_inputs(scene, init, p)?;
        let pts = subsample(scene, p.max_points);
        let coarse = if p.coarse_points > 0 && p.coarse_points < pts.len() {
            subsample(&pts, p.coarse_points)
        } else {
            Vec::new()
        };
        Ok(IcpRun {
            model,
            p,
            prev: vec![u32::MAX; pts.len()],
            prev_coarse: vec![u32::MAX; coarse.len()],
            fine: coarse.is_empty(),
            pts,
            coarse,
            a: init.inverse(),
            dmax: p.max_corr_dist,
            iterations: 0,
            converged: false,
            stuck: false,
        })
    }

    /// Converged, stuck, or at the parameters' iteration limit.
    pub fn done(&self) -> bool {
        self.converged || self.stuck || self.iterations >= self.p.max_iterations
    }

    /// Iterates until done or `max_iterations` iterations in all.
    pub fn run_to(&mut self, max_iterations: usize) {
        let (model, p) = (self.model, self.p);
        while !self.done() && self.iterations < max_iterations {
            self.iterations += 1;
            let (set, last) = if self.fine {
                (&self.pts, &mut self.prev)
            } else {
                (&self.coarse, &mut self.prev_coarse)
            };
            let acc = accumulate(model, set, last, &self.a, self.dmax, p);
            let Some((w, v)) = gauss_newton_step(&acc) else {
                self.stuck = true;
                return;
            };
            self.a = Pose::new(exp_so3(&w), v).compose(&self.a);
            let next = next_corr_dist(self.dmax, &acc, p);
            let settled = next >= self.dmax * 0.999;
            self.dmax = next;
            if !self.fine {
                self.fine = settled;
                continue;
            }
            if settled && w.norm() < p.eps_rotation && v.norm() < p.eps_translation {
                self.converged = true;
            }
        }
    }

    /// The pose so far with its statistics at the fixed inlier distance, so that a wrong basin
    /// cannot hide behind a correspondence distance that stayed large.
    pub fn result(&self) -> IcpResult {
        let pose = self.a.inverse();
        let (rmse, inlier_fraction) =
            stats_world_to_model(self.model, &self.pts, &self.a, self.p.inlier_dist);
        let success =
            self.converged && inlier_fraction >= self.p.min_inlier_fraction && pose.is_finite();
        IcpResult {
            pose,
            rmse,
            inlier_fraction,
            iterations: self.iterations,
            converged: self.converged,
            success,
        }
    }
}

fn check_icp_inputs(scene: &[Vector3<f64>], init: &Pose, p: &IcpParams) -> Result<()> {
    p.validate()?;
    check_pose(init, "init")?;
    if scene.is_empty() {
        return Err(CoreError::input("scene", "scene cloud is empty"));
    }
    check_finite(scene, "scene")
}

/// One iteration's normal equations over `set` at the world-to-model `a`, within the
/// correspondence distance `dmax`; `last` holds each point's previous match and is updated.
fn accumulate(
    model: &ModelIndex,
    set: &[Vector3<f64>],
    last: &mut [u32],
    a: &Pose,
    dmax: f64,
    p: &IcpParams,
) -> Acc {
    let c = p.kernel_scale * dmax;
    let d2max = dmax * dmax;
    let parts: Vec<Acc> = set
        .par_chunks(CHUNK)
        .zip(last.par_chunks_mut(CHUNK))
        .map(|(chunk, prev)| accumulate_chunk(model, chunk, prev, a, d2max, p.kernel, c))
        .collect();
    let mut acc = Acc::default();
    for part in &parts {
        acc.merge(part);
    }
    acc
}

/// [`accumulate`] of one chunk: each point's match, bounded by its last one, and its weighted
/// point-to-plane row.
fn accumulate_chunk(
    model: &ModelIndex,
    chunk: &[Vector3<f64>],
    prev: &mut [u32],
    a: &Pose,
    d2max: f64,
    kernel: Kernel,
    c: f64,
) -> Acc {
    let mut acc = Acc::default();
    for (s, pj) in chunk.iter().zip(prev.iter_mut()) {
        let q = a.apply(s);
        // The last match, moved by the update, bounds the nearest distance.
        let bound = match *pj {
            u32::MAX => d2max,
            j => ((q - model.points[j as usize]).norm_squared() * (1.0 + 1e-9) + 1e-12).min(d2max),
        };
        let Some((j, _)) = model.nearest_within(&q, bound) else {
            *pj = u32::MAX;
            continue;
        };
        *pj = j as u32;
        let n = model.normals[j];
        let r = n.dot(&(q - model.points[j]));
        let w = kernel.weight(r, c);
        acc.n += 1;
        acc.d2 += r * r;
        if w == 0.0 {
            continue;
        }
        acc.add_row(&q.cross(&n), &n, w, r);
    }
    acc
}

/// The damped Gauss-Newton update (rotation, translation) from the normal equations; `None`
/// (stop iterating) on too few matches or a failed or non-finite solve.
fn gauss_newton_step(acc: &Acc) -> Option<(Vector3<f64>, Vector3<f64>)> {
    if acc.n < 6 {
        return None;
    }
    let mut h = Matrix6::zeros();
    let mut k = 0;
    for r0 in 0..6 {
        for c0 in r0..6 {
            h[(r0, c0)] = acc.h[k];
            h[(c0, r0)] = acc.h[k];
            k += 1;
        }
    }
    // Tiny damping so that degenerate geometry (a plane) gives a minimum-norm step, not NaN.
    let damp = 1e-9 * (h.trace() / 6.0).max(1e-12);
    for i in 0..6 {
        h[(i, i)] += damp;
    }
    let g = Vector6::from_row_slice(&acc.g);
    let x = -h.cholesky()?.solve(&g);
    if !x.iter().all(|v| v.is_finite()) {
        return None;
    }
    Some((
        Vector3::new(x[0], x[1], x[2]),
        Vector3::new(x[3], x[4], x[5]),
    ))
}

/// The next correspondence distance: shrunk by `shrink`, but not below 3× the RMS residual of
/// this iteration's matches nor `min_corr_dist`.
fn next_corr_dist(dmax: f64, acc: &Acc, p: &IcpParams) -> f64 {
    let rms = (acc.d2 / acc.n as f64).sqrt();
    (dmax * p.shrink)
        .max(3.0 * rms)
        .min(dmax)
        .max(p.min_corr_dist)
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::geom::transform::{axis_angle, Rng};
    use crate::metrics::add;

    /// An asymmetric "bracket": three boxes, surfaces sampled on a jittered grid, with exact
    /// normals. Points of one box inside another are dropped so only the outer surface remains.
    pub(crate) fn bracket(rng: &mut Rng, spacing: f64) -> (Vec<Vector3<f64>>, Vec<Vector3<f64>>) {
        let boxes = [
            ([-40.0, -20.0, -10.0], [40.0, 20.0, 10.0]),
            ([20.0, -20.0, 10.0], [40.0, 0.0, 50.0]),
            ([-40.0, 20.0, -10.0], [-10.0, 35.0, 0.0]),
        ];
        let inside = |p: &Vector3<f64>, skip: usize| {
            boxes.iter().enumerate().any(|(i, (lo, hi))| {
                i != skip && (0..3).all(|k| p[k] > lo[k] + 1e-9 && p[k] < hi[k] - 1e-9)
            })
        };
        let (mut pts, mut nrm) = (Vec::new(), Vec::new());
        for (bi, (lo, hi)) in boxes.iter().enumerate() {
            for axis in 0..3 {
                let (a1, a2) = ((axis + 1) % 3, (axis + 2) % 3);
                for side in [0, 1] {
                    let n1 = ((hi[a1] - lo[a1]) / spacing).ceil() as usize;
                    let n2 = ((hi[a2] - lo[a2]) / spacing).ceil() as usize;
                    for i in 0..n1 {
                        for j in 0..n2 {
                            let mut p = Vector3::zeros();
                            p[axis] = if side == 0 { lo[axis] } else { hi[axis] };
                            p[a1] =
                                lo[a1] + (i as f64 + rng.uniform()) * (hi[a1] - lo[a1]) / n1 as f64;
                            p[a2] =
                                lo[a2] + (j as f64 + rng.uniform()) * (hi[a2] - lo[a2]) / n2 as f64;
                            // Faces shared with another box (touching) are interior.
                            let mut probe = p;
                            probe[axis] += if side == 0 { -0.01 } else { 0.01 };
                            if inside(&p, bi) || inside(&probe, bi) {
                                continue;
                            }
                            let mut n = Vector3::zeros();
                            n[axis] = if side == 0 { -1.0 } else { 1.0 };
                            pts.push(p);
                            nrm.push(n);
                        }
                    }
                }
            }
        }
        (pts, nrm)
    }

    /// A partial scene: a fresh sampling of the surface, posed, keeping points whose normal faces
    /// a camera looking down −z (as a depth sensor above a bin would see them).
    pub(crate) fn scene_of(rng: &mut Rng, gt: &Pose, spacing: f64) -> Vec<Vector3<f64>> {
        let (p, n) = bracket(rng, spacing);
        p.iter()
            .zip(&n)
            .filter(|(_, n)| (gt.r * *n).z < -0.1)
            .map(|(p, _)| gt.apply(p))
            .collect()
    }

    fn perturb(rng: &mut Rng, gt: &Pose, deg: f64, mm: f64) -> Pose {
        let axis = Vector3::new(rng.normal(), rng.normal(), rng.normal());
        let dir = Vector3::new(rng.normal(), rng.normal(), rng.normal()).normalize();
        let centre = gt.t;
        let r = axis_angle(&axis, deg.to_radians());
        // Rotate about the object's origin, then shift.
        Pose::new(r * gt.r, r * (gt.t - centre) + centre + dir * mm)
    }

    fn model(rng: &mut Rng) -> ModelIndex {
        let (p, n) = bracket(rng, 1.5);
        ModelIndex::new(p, n).unwrap()
    }

    /// A pose under which the camera (at the origin, looking along +z) sees one face of every
    /// axis: otherwise a partial view leaves a translation unobservable for point-to-plane ICP
    /// (and for any depth-only method), which is a property of the data, not of the solver.
    pub(crate) fn gt_pose(rng: &mut Rng) -> Pose {
        let mut sign = || if rng.uniform() < 0.5 { -1.0 } else { 1.0 };
        let (sx, sy, sz) = (sign(), sign(), sign());
        let d = Vector3::new(
            sx * (0.5 + 0.5 * rng.uniform()),
            sy * (0.5 + 0.5 * rng.uniform()),
            sz * (0.5 + 0.5 * rng.uniform()),
        )
        .normalize();
        let r0 = nalgebra::Rotation3::rotation_between(&d, &-Vector3::z())
            .map(|r| *r.matrix())
            .unwrap_or_else(nalgebra::Matrix3::identity);
        let spin = axis_angle(&Vector3::z(), rng.uniform() * std::f64::consts::TAU);
        Pose::new(spin * r0, Vector3::new(10.0, -5.0, 600.0))
    }

    #[test]
    fn converges_from_10_degrees_and_a_tenth_diameter_to_under_005_mm() {
        let mut rng = Rng::new(100);
        let m = model(&mut rng);
        let d = 100.0; // the bracket's diameter is ≈ 102 mm
        for coarse_points in [0, 250] {
            // With a coarse subsample the last iterations still use every point.
            let params = IcpParams {
                max_corr_dist: 0.25 * d,
                max_iterations: 60,
                coarse_points,
                ..IcpParams::default()
            };
            for trial in 0..16 {
                let gt = gt_pose(&mut rng);
                let scene = scene_of(&mut rng, &gt, 2.0);
                let init = perturb(&mut rng, &gt, 10.0, 0.1 * d);
                assert!(add(&init, &gt, m.points()).unwrap() > 5.0);
                let res = icp(&m, &scene, &init, &params).unwrap();
                let err = add(&res.pose, &gt, m.points()).unwrap();
                let tag = format!("coarse {coarse_points}, trial {trial}");
                assert!(res.success && res.converged, "{tag}: {res:?}");
                assert!(err < 0.05, "{tag}: ADD {err}");
                assert!(
                    res.inlier_fraction > 0.95 && res.rmse < 0.1,
                    "{tag}: {res:?}"
                );
            }
        }
    }

    #[test]
    fn reports_failure_rather_than_a_wrong_pose_beyond_the_basin() {
        let mut rng = Rng::new(200);
        let m = model(&mut rng);
        let params = IcpParams {
            max_corr_dist: 25.0,
            max_iterations: 60,
            ..IcpParams::default()
        };
        let mut failures = 0;
        let mut wrong_successes = Vec::new();
        let trials = 16;
        for trial in 0..trials {
            let gt = gt_pose(&mut rng);
            let scene = scene_of(&mut rng, &gt, 2.0);
            let init = perturb(&mut rng, &gt, 120.0, 30.0);
            let res = icp(&m, &scene, &init, &params).unwrap();
            let err = add(&res.pose, &gt, m.points()).unwrap();
            if !res.success {
                failures += 1;
            } else if err > 0.05 {
                // A reported success must be a correct pose, never garbage.
                wrong_successes.push((trial, err, res));
            }
        }
        assert!(wrong_successes.is_empty(), "{wrong_successes:?}");
        assert!(
            failures >= trials / 2,
            "only {failures} of {trials} far starts failed"
        );
    }

    #[test]
    fn outliers_and_noise_are_tolerated_by_the_kernel() {
        let mut rng = Rng::new(300);
        let m = model(&mut rng);
        let gt = gt_pose(&mut rng);
        let mut scene: Vec<_> = scene_of(&mut rng, &gt, 2.0)
            .into_iter()
            .map(|p| p + Vector3::new(rng.normal(), rng.normal(), rng.normal()) * 0.1)
            .collect();
        let n = scene.len();
        for _ in 0..n / 10 {
            scene.push(gt.t + Vector3::new(rng.normal(), rng.normal(), rng.normal()) * 40.0);
        }
        let init = perturb(&mut rng, &gt, 5.0, 5.0);
        let res = icp(&m, &scene, &init, &IcpParams::default()).unwrap();
        let err = add(&res.pose, &gt, m.points()).unwrap();
        assert!(res.success, "{res:?}");
        assert!(err < 0.2, "ADD {err}");
    }

    #[test]
    fn a_run_stopped_and_resumed_ends_exactly_where_one_uninterrupted_run_ends() {
        let mut rng = Rng::new(401);
        let m = model(&mut rng);
        let gt = gt_pose(&mut rng);
        let scene = scene_of(&mut rng, &gt, 2.0);
        let init = perturb(&mut rng, &gt, 8.0, 5.0);
        let p = IcpParams {
            coarse_points: 100,
            ..IcpParams::default()
        };
        let whole = icp(&m, &scene, &init, &p).unwrap();
        let mut run = IcpRun::new(&m, &scene, &init, &p).unwrap();
        run.run_to(3);
        assert_eq!(run.result().iterations, 3);
        assert!(!run.done());
        run.run_to(p.max_iterations);
        assert_eq!(run.result(), whole);
    }

    #[test]
    fn results_are_identical_across_runs() {
        let mut rng = Rng::new(400);
        let m = model(&mut rng);
        let gt = gt_pose(&mut rng);
        let scene = scene_of(&mut rng, &gt, 2.0);
        let init = perturb(&mut rng, &gt, 8.0, 5.0);
        let a = icp(&m, &scene, &init, &IcpParams::default()).unwrap();
        let b = icp(&m, &scene, &init, &IcpParams::default()).unwrap();
        assert_eq!(a, b);
    }

    #[test]
    fn the_closest_point_grid_gives_the_kd_trees_poses_bit_for_bit() {
        let mut rng = Rng::new(600);
        let m = model(&mut rng);
        let tree_only = ModelIndex {
            grid: OnceLock::from(None),
            ..ModelIndex::new(m.points.clone(), m.normals.clone()).unwrap()
        };
        for _ in 0..5 {
            let gt = gt_pose(&mut rng);
            let mut scene: Vec<_> = scene_of(&mut rng, &gt, 2.0)
                .into_iter()
                .map(|p| p + Vector3::new(rng.normal(), rng.normal(), rng.normal()) * 0.1)
                .collect();
            for _ in 0..scene.len() / 10 {
                scene.push(gt.t + Vector3::new(rng.normal(), rng.normal(), rng.normal()) * 40.0);
            }
            let init = perturb(&mut rng, &gt, 8.0, 5.0);
            let a = icp(&m, &scene, &init, &IcpParams::default()).unwrap();
            let b = icp(&tree_only, &scene, &init, &IcpParams::default()).unwrap();
            assert_eq!(a, b);
        }
        assert!(m.grid.get().is_some_and(|g| g.is_some()));
    }

    #[test]
    fn bad_inputs_are_errors_not_panics() {
        let mut rng = Rng::new(500);
        let m = model(&mut rng);
        let id = Pose::identity();
        assert!(icp(&m, &[], &id, &IcpParams::default()).is_err());
        assert!(icp(
            &m,
            &[Vector3::new(f64::NAN, 0.0, 0.0)],
            &id,
            &IcpParams::default()
        )
        .is_err());
        let bad = IcpParams {
            min_corr_dist: -1.0,
            ..IcpParams::default()
        };
        assert!(icp(&m, &[Vector3::zeros()], &id, &bad).is_err());
        let mut not_rot = id;
        not_rot.r[(0, 0)] = 3.0;
        assert!(icp(&m, &[Vector3::zeros()], &not_rot, &IcpParams::default()).is_err());
        assert!(ModelIndex::new(vec![], vec![]).is_err());
        assert!(ModelIndex::new(vec![Vector3::zeros()], vec![Vector3::zeros()]).is_err());
        assert!(ModelIndex::new(vec![Vector3::zeros()], vec![]).is_err());
        // A scene far away from the model: no correspondences, no pose, no panic.
        let far = vec![Vector3::new(1e5, 0.0, 0.0); 10];
        let r = icp(&m, &far, &id, &IcpParams::default()).unwrap();
        assert!(!r.success && r.inlier_fraction == 0.0);
        // Too few points to constrain 6 DOF.
        let tiny = icp(&m, &m.points()[..3], &id, &IcpParams::default()).unwrap();
        assert!(!tiny.converged);
    }
}
