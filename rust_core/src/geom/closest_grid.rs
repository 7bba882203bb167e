//! A closest-point grid: for each voxel of a band around a point set, every point that can be the
//! nearest one to some query inside the voxel, sorted by distance to the voxel's centre.
//!
//! ICP asks for the nearest model point of each scene point at every iteration, and once aligned
//! almost every query lies within a sample spacing or two of the surface. One voxel lookup and a
//! short scan of its list answer that, exactly, where a kd-tree descends a dozen levels first (the
//! precomputed closest-point maps of Fitzgibbon's and KinectFusion-style registration, kept exact
//! here). Queries the band does not hold go back to the caller's kd-tree.
//!
//! Every other voxel keeps a lower bound on the distance from it to the points, and so does the box
//! around the grid, so that a query far from the surface with a bound that cannot reach it (an
//! outlier of the scene cloud, most of ICP's misses) is answered without a search too.
//!
//! Exactness: let c be a voxel's centre, r its half-diagonal and d0 the distance from c to the
//! nearest point. A query q in the voxel has its nearest p* within d0 + r of q, so within d0 + 2r
//! of c; the voxel lists every point that close. Scanning by distance to c, a point farther from
//! c than |q − c| + best cannot beat best, so the scan stops there.

use kiddo::{ImmutableKdTree, SquaredEuclidean};
use rayon::prelude::*;
use std::num::NonZero;

/// Most voxels of a grid; a larger point set gets coarser voxels.
const MAX_CELLS: usize = 1 << 21;
/// ... and at most this many per point (but 4096), so a small set's grid is quick to build (the
/// seven parts' 20,000-point models stay far below either cap).
const CELLS_PER_POINT: usize = 64;
/// The grid reaches this many voxels beyond the points' bounding box (the band and some more, for
/// the lower bounds).
const PAD_CELLS: f64 = 6.0;
/// Voxel edge in median nearest-neighbour spacings of the points.
const CELL_SPACINGS: f64 = 2.0;
/// The band reaches this many voxels beyond the points.
const MARGIN_CELLS: f64 = 2.0;
/// Most list entries per point; a set whose lists grow past it (points piled far denser in some
/// places than the median spacing says) gets no grid.
const MAX_ENTRIES_PER_POINT: usize = 256;

#[derive(Debug, Clone)]
pub struct ClosestGrid {
    origin: [f64; 3],
    cell: f64,
    inv_cell: f64,
    dims: [usize; 3],
    /// The points' bounding box.
    lo: [f64; 3],
    hi: [f64; 3],
    /// Per voxel without a list, a lower bound on the distance from any of its queries to the points.
    lower: Vec<f32>,
    /// Voxel v's entries are `start[v]..start[v + 1]`.
    start: Vec<u32>,
    ids: Vec<u32>,
    /// Each entry's distance to its voxel's centre (ascending within a voxel).
    reach: Vec<f32>,
    pts: Vec<[f64; 3]>,
}

/// What the grid knows about a query.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Lookup {
    /// The exact answer: the nearest point within the bound, if any.
    Found(Option<(usize, f64)>),
    /// Off the band with a bound that may reach a point: ask the kd-tree.
    Unknown,
}

impl ClosestGrid {
    /// The grid of `points` (finite, non-empty, fewer than 2³²); `None` for fewer than two points.
    pub fn new(points: &[[f64; 3]]) -> Option<Self> {
        if points.len() < 2 {
            return None;
        }
        let tree: ImmutableKdTree<f64, 3> = ImmutableKdTree::new_from_slice(points).ok()?;
        let (lo, hi) = bounds(points);
        let diag = dist(&lo, &hi);
        if !diag.is_finite() {
            return None;
        }
        let max_cells = (CELLS_PER_POINT * points.len()).clamp(4096, MAX_CELLS) as f64;
        let mut cell = (CELL_SPACINGS * spacing(&tree, points)).max(1e-9 * (1.0 + diag));
        let pad = |cell: f64| PAD_CELLS * cell;
        let cells = |cell: f64| -> f64 {
            (0..3)
                .map(|d| (hi[d] - lo[d]) / cell + 2.0 * PAD_CELLS + 2.0)
                .product()
        };
        if cells(cell) > max_cells {
            cell *= (cells(cell) / max_cells).cbrt() * 1.01;
        }
        // The pad's voxels do not shrink with the scale above.
        while cells(cell) > max_cells {
            cell *= 1.25;
        }
        if !(cell.is_finite() && cell > 0.0) {
            return None;
        }
        let dims = grid_dims(&lo, &hi, cell, pad(cell));
        let origin = [0, 1, 2].map(|d| lo[d] - pad(cell));
        let mut g = ClosestGrid {
            origin,
            cell,
            inv_cell: 1.0 / cell,
            dims,
            lo,
            hi,
            lower: Vec::new(),
            start: Vec::new(),
            ids: Vec::new(),
            reach: Vec::new(),
            pts: points.to_vec(),
        };
        g.fill(&tree).then_some(g)
    }

    /// The nearest point with squared distance ≤ `bound2`, as the kd-tree would give it.
    #[inline]
    pub fn nearest_within(&self, q: &[f64; 3], bound2: f64) -> Lookup {
        let Some(v) = self.voxel_of(q) else {
            let outside: [f64; 3] =
                [0, 1, 2].map(|d| (self.lo[d] - q[d]).max(q[d] - self.hi[d]).max(0.0));
            let lb2 = outside.iter().map(|x| x * x).sum::<f64>() * (1.0 - 1e-9);
            return beyond(lb2, bound2);
        };
        let (a, b) = (self.start[v] as usize, self.start[v + 1] as usize);
        if a == b {
            let lb = f64::from(self.lower[v]);
            return beyond(lb * lb, bound2);
        }
        let c = self.centre(v);
        let dc = dist(q, &c);
        let slack = 1e-6 * self.cell;
        let mut best = (usize::MAX, bound2);
        let mut best_d = bound2.sqrt();
        for k in a..b {
            if f64::from(self.reach[k]) - dc > best_d + slack {
                break;
            }
            let i = self.ids[k] as usize;
            let p = &self.pts[i];
            let d = (p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2) + (p[2] - q[2]).powi(2);
            if d <= best.1 {
                best = (i, d);
                best_d = d.sqrt();
            }
        }
        Lookup::Found((best.0 != usize::MAX).then_some(best))
    }

    fn voxel_of(&self, q: &[f64; 3]) -> Option<usize> {
        let mut v = 0;
        for d in (0..3).rev() {
            let f = (q[d] - self.origin[d]) * self.inv_cell;
            if !(f >= 0.0 && f < self.dims[d] as f64) {
                return None;
            }
            // Truncation is floor here (f ≥ 0), and skips libm's floor call.
            v = v * self.dims[d] + f as usize;
        }
        Some(v)
    }

    /// Chessboard distance, in voxels, from each voxel to the nearest voxel holding a point: two
    /// raster passes over the 26-neighbourhood, exact for this metric (Rosenfeld and Pfaltz).
    fn chessboard(&self) -> Vec<u32> {
        let [nx, ny, nz] = self.dims;
        let mut k = vec![u32::MAX; nx * ny * nz];
        for p in &self.pts {
            if let Some(v) = self.voxel_of(p) {
                k[v] = 0;
            }
        }
        // The 13 neighbours before a voxel in raster order (z, then y, then x).
        let before: Vec<[isize; 3]> = (-1..=1)
            .flat_map(|z| (-1..=1).flat_map(move |y| (-1..=1).map(move |x| [x, y, z])))
            .take_while(|o| *o != [0, 0, 0])
            .collect();
        let at = |x: usize, y: usize, z: usize| (z * ny + y) * nx + x;
        let mut pass = |order: &mut dyn Iterator<Item = usize>, sign: isize| {
            for v in order {
                let (x, y, z) = (v % nx, (v / nx) % ny, v / (nx * ny));
                let mut m = k[v];
                for o in &before {
                    let (xx, yy, zz) = (
                        x as isize + sign * o[0],
                        y as isize + sign * o[1],
                        z as isize + sign * o[2],
                    );
                    if xx >= 0
                        && yy >= 0
                        && zz >= 0
                        && (xx as usize) < nx
                        && (yy as usize) < ny
                        && (zz as usize) < nz
                    {
                        m = m.min(k[at(xx as usize, yy as usize, zz as usize)].saturating_add(1));
                    }
                }
                k[v] = m;
            }
        };
        pass(&mut (0..nx * ny * nz), 1);
        pass(&mut (0..nx * ny * nz).rev(), -1);
        k
    }

    fn centre(&self, v: usize) -> [f64; 3] {
        let (x, y, z) = (
            v % self.dims[0],
            (v / self.dims[0]) % self.dims[1],
            v / (self.dims[0] * self.dims[1]),
        );
        let at = |i: usize, d: usize| self.origin[d] + (i as f64 + 0.5) * self.cell;
        [at(x, 0), at(y, 1), at(z, 2)]
    }

    /// Each voxel's list (within the band) or lower bound (beyond it); false if the lists grow too
    /// long.
    fn fill(&mut self, tree: &ImmutableKdTree<f64, 3>) -> bool {
        let half_diag = 0.5 * 3f64.sqrt() * self.cell;
        let margin = MARGIN_CELLS * self.cell;
        let cells: usize = self.dims.iter().product();
        let board = self.chessboard();
        // Exact distances where the band may be (a voxel k voxels off lies ≥ (k − ½) voxels from
        // every point, so past `near` it cannot be in the band); beyond, the chessboard bound.
        let near = (MARGIN_CELLS + 0.5 * 3f64.sqrt() + 0.5).ceil() as u32;
        let d0: Vec<f64> = (0..cells)
            .into_par_iter()
            .map(|v| {
                if board[v] > near {
                    return f64::INFINITY;
                }
                tree.query(&self.centre(v))
                    .nearest_one::<SquaredEuclidean<f64>>()
                    .execute()
                    .distance
                    .sqrt()
            })
            .collect();
        // Rounded down, so that f32 never overstates it.
        let down = |d: f64| ((d * (1.0 - 1e-6) - 1e-6 * self.cell).max(0.0)) as f32;
        self.lower = (0..cells)
            .map(|v| match board[v] {
                k if k > near => down((f64::from(k) - 1.0) * self.cell),
                _ => down(d0[v] - half_diag),
            })
            .collect();
        let lists: Vec<(usize, Vec<(u32, f32)>)> = (0..cells)
            .into_par_iter()
            .filter(|&v| d0[v] - half_diag <= margin)
            .map(|v| {
                let c = self.centre(v);
                let reach = d0[v] + 2.0 * half_diag;
                let mut l: Vec<(u32, f32)> = tree
                    .query(&c)
                    .within::<SquaredEuclidean<f64>>(reach * reach * (1.0 + 1e-9) + 1e-12)
                    .unsorted()
                    .execute()
                    .into_iter()
                    .map(|nb| (nb.item, nb.distance.sqrt() as f32))
                    .collect();
                l.sort_by(|x, y| x.1.total_cmp(&y.1).then(x.0.cmp(&y.0)));
                (v, l)
            })
            .collect();
        let total: usize = lists.iter().map(|(_, l)| l.len()).sum();
        if total > MAX_ENTRIES_PER_POINT * self.pts.len() || total > u32::MAX as usize {
            return false;
        }
        self.start = vec![0; cells + 1];
        for (v, l) in &lists {
            self.start[v + 1] = l.len() as u32;
        }
        for v in 0..cells {
            self.start[v + 1] += self.start[v];
        }
        for (_, l) in lists {
            for (i, r) in l {
                self.ids.push(i);
                self.reach.push(r);
            }
        }
        true
    }
}

fn bounds(points: &[[f64; 3]]) -> ([f64; 3], [f64; 3]) {
    let mut lo = [f64::INFINITY; 3];
    let mut hi = [f64::NEG_INFINITY; 3];
    for p in points {
        for d in 0..3 {
            lo[d] = lo[d].min(p[d]);
            hi[d] = hi[d].max(p[d]);
        }
    }
    (lo, hi)
}

/// Voxels per axis; the caller has kept their product within its cap (MAX_CELLS, CELLS_PER_POINT).
fn grid_dims(lo: &[f64; 3], hi: &[f64; 3], cell: f64, pad: f64) -> [usize; 3] {
    [0, 1, 2].map(|d| ((hi[d] - lo[d] + 2.0 * pad) / cell).ceil() as usize + 1)
}

/// The answer off the band: none if the bound stops short of the lower bound `lb2`.
fn beyond(lb2: f64, bound2: f64) -> Lookup {
    if bound2 < lb2 {
        Lookup::Found(None)
    } else {
        Lookup::Unknown
    }
}

/// Median distance from a point to its nearest other point, over a stride sample.
fn spacing(tree: &ImmutableKdTree<f64, 3>, points: &[[f64; 3]]) -> f64 {
    let step = (points.len() / 2000).max(1);
    let two = NonZero::new(2).unwrap_or(NonZero::<usize>::MIN);
    let mut d: Vec<f64> = points
        .iter()
        .step_by(step)
        .filter_map(|p| {
            tree.query(p)
                .nearest_n::<SquaredEuclidean<f64>>(two)
                .execute()
                .get(1)
                .map(|n| n.distance.sqrt())
        })
        .collect();
    if d.is_empty() {
        return 0.0;
    }
    let mid = d.len() / 2;
    d.select_nth_unstable_by(mid, f64::total_cmp);
    d[mid]
}

fn dist(a: &[f64; 3], b: &[f64; 3]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geom::kdtree::KdTree3;
    use crate::geom::transform::Rng;

    /// Points on the faces of a box, as a model sampling lies on its surface.
    fn box_surface(rng: &mut Rng, n: usize) -> Vec<[f64; 3]> {
        let size = [40.0, 20.0, 8.0];
        (0..n)
            .map(|_| {
                let mut p = [0.0; 3].map(|_| rng.uniform());
                let axis = (rng.uniform() * 3.0) as usize % 3;
                p[axis] = if rng.uniform() < 0.5 { 0.0 } else { 1.0 };
                [p[0] * size[0], p[1] * size[1], p[2] * size[2]]
            })
            .collect()
    }

    #[test]
    fn answers_exactly_what_the_kd_tree_answers_near_and_far_from_the_surface() {
        let mut rng = Rng::new(7);
        let pts = box_surface(&mut rng, 5000);
        let grid = ClosestGrid::new(&pts).unwrap();
        let tree = KdTree3::new(&pts);
        let (mut found, mut unknown) = (0, 0);
        for k in 0..20000 {
            let p = pts[k % pts.len()];
            let s = [0.05, 0.5, 3.0, 30.0][k % 4];
            let q = [0, 1, 2].map(|d| p[d] + rng.normal() * s);
            for bound2 in [f64::INFINITY, 4.0, 0.25, 0.01] {
                let want = tree.nearest_within(&q, bound2);
                match grid.nearest_within(&q, bound2) {
                    Lookup::Found(got) => {
                        found += 1;
                        assert_eq!(got.map(|g| g.1), want.map(|w| w.1), "{q:?} {bound2}");
                    }
                    Lookup::Unknown => unknown += 1,
                }
            }
        }
        // Most queries near the surface are answered by the grid alone.
        assert!(found > 3 * unknown, "{found} {unknown}");
    }

    #[test]
    fn a_query_far_outside_with_a_small_bound_finds_nothing_and_with_a_large_one_defers() {
        let mut rng = Rng::new(8);
        let grid = ClosestGrid::new(&box_surface(&mut rng, 2000)).unwrap();
        let q = [500.0, -300.0, 2.0];
        assert_eq!(grid.nearest_within(&q, 1e-2), Lookup::Found(None));
        assert_eq!(grid.nearest_within(&q, f64::INFINITY), Lookup::Unknown);
    }

    #[test]
    fn a_small_set_gets_a_grid_of_few_voxels_that_answers_as_the_tree_does() {
        let mut rng = Rng::new(4);
        let pts: Vec<[f64; 3]> = (0..40)
            .map(|_| [0, 1, 2].map(|_| rng.uniform() * 100.0))
            .collect();
        let (tree, g) = (KdTree3::new(&pts), ClosestGrid::new(&pts).unwrap());
        assert!(g.start.len() <= 4097, "{} voxels", g.start.len() - 1);
        let mut answered = 0;
        for _ in 0..2000 {
            let q = [0, 1, 2].map(|_| rng.uniform() * 140.0 - 20.0);
            for bound2 in [1.0, 100.0, f64::INFINITY] {
                if let Lookup::Found(got) = g.nearest_within(&q, bound2) {
                    assert_eq!(got, tree.nearest_within(&q, bound2));
                    answered += 1;
                }
            }
        }
        assert!(answered > 1000, "{answered} of 6000 answered by the grid");
    }

    #[test]
    fn a_set_spread_far_wider_than_its_spacing_gets_a_small_grid_or_none() {
        let mut rng = Rng::new(9);
        let mut pts: Vec<[f64; 3]> = (0..1000)
            .map(|_| [0, 1, 2].map(|_| rng.uniform() * 1e-3))
            .collect();
        pts.push([1e6, -1e6, 1e6]);
        pts.push([1e300, 0.0, 0.0]);
        assert!(ClosestGrid::new(&pts).is_none());
        pts.pop();
        let tree = KdTree3::new(&pts);
        let g = ClosestGrid::new(&pts).unwrap();
        assert!(g.start.len() <= MAX_CELLS + 1);
        for q in [[0.0; 3], [5e5, -5e5, 5e5], [1e6, -1e6, 1e6 + 1.0]] {
            if let Lookup::Found(got) = g.nearest_within(&q, f64::INFINITY) {
                assert_eq!(got.map(|x| x.1), tree.nearest(&q).map(|x| x.1));
            }
        }
    }

    #[test]
    fn degenerate_sets_give_no_grid_or_a_working_one() {
        assert!(ClosestGrid::new(&[]).is_none());
        assert!(ClosestGrid::new(&[[1.0, 2.0, 3.0]]).is_none());
        let same = vec![[1.0, 2.0, 3.0]; 100];
        let g = ClosestGrid::new(&same).unwrap();
        assert!(matches!(
            g.nearest_within(&[1.0, 2.0, 3.0], 1.0),
            Lookup::Found(Some((_, d))) if d == 0.0
        ));
    }
}
