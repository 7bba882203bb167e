//! A static 3-D kd-tree for exact nearest-neighbour queries with an upper bound.
//!
//! ICP asks the same question thousands of times with a good guess at hand: the previous
//! iteration's correspondence, moved by the small pose update, bounds the new nearest distance,
//! and anything beyond the correspondence distance is rejected anyway. A query that starts from
//! such a bound prunes most of the tree; kiddo's `nearest_one` has no way to pass one in (its
//! `nearest_n(1).within(r)` allocates per query), hence this small tree. Exactness is kept: the
//! result is the true nearest point whenever it lies within the bound.

/// Points per leaf: small leaves prune well, the linear scan inside a leaf is cheap.
const LEAF: usize = 16;

#[derive(Debug, Clone, Copy)]
struct Node {
    /// Split axis, or 3 for a leaf.
    dim: u8,
    split: f64,
    /// Children (internal) or the point range `a..b` (leaf).
    a: u32,
    b: u32,
}

#[derive(Debug, Clone)]
pub struct KdTree3 {
    pts: Vec<[f64; 3]>,
    ids: Vec<u32>,
    nodes: Vec<Node>,
}

impl KdTree3 {
    /// Builds the tree; points must be finite and fewer than 2³² (checked by the caller).
    pub fn new(points: &[[f64; 3]]) -> Self {
        let mut ids: Vec<u32> = (0..points.len() as u32).collect();
        let mut nodes = Vec::with_capacity(2 * points.len() / LEAF + 1);
        if !points.is_empty() {
            build(points, &mut ids, 0, &mut nodes);
        }
        let pts = ids.iter().map(|&i| points[i as usize]).collect();
        KdTree3 { pts, ids, nodes }
    }

    pub fn len(&self) -> usize {
        self.pts.len()
    }

    pub fn is_empty(&self) -> bool {
        self.pts.is_empty()
    }

    /// Nearest point with squared distance ≤ `bound2` as (original index, squared distance).
    #[inline]
    pub fn nearest_within(&self, q: &[f64; 3], bound2: f64) -> Option<(usize, f64)> {
        if self.nodes.is_empty() {
            return None;
        }
        let mut best = (u32::MAX, bound2);
        let mut off = [0.0f64; 3];
        self.search(0, q, 0.0, &mut off, &mut best);
        (best.0 != u32::MAX).then(|| (self.ids[best.0 as usize] as usize, best.1))
    }

    /// Unbounded nearest point (the tree must not be empty).
    #[inline]
    pub fn nearest(&self, q: &[f64; 3]) -> Option<(usize, f64)> {
        self.nearest_within(q, f64::INFINITY)
    }

    fn search(
        &self,
        node: usize,
        q: &[f64; 3],
        rd: f64,
        off: &mut [f64; 3],
        best: &mut (u32, f64),
    ) {
        let n = self.nodes[node];
        if n.dim == 3 {
            for i in n.a as usize..n.b as usize {
                let p = &self.pts[i];
                let d = (p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2) + (p[2] - q[2]).powi(2);
                if d <= best.1 {
                    *best = (i as u32, d);
                }
            }
            return;
        }
        let dim = n.dim as usize;
        let diff = q[dim] - n.split;
        let (near, far) = if diff < 0.0 { (n.a, n.b) } else { (n.b, n.a) };
        self.search(near as usize, q, rd, off, best);
        // Incremental distance to the far cell (Arya & Mount): replace this axis' offset.
        let old = off[dim];
        let rd_far = rd - old * old + diff * diff;
        if rd_far <= best.1 {
            off[dim] = diff;
            self.search(far as usize, q, rd_far, off, best);
            off[dim] = old;
        }
    }
}

fn build(points: &[[f64; 3]], ids: &mut [u32], start: usize, nodes: &mut Vec<Node>) -> u32 {
    let me = nodes.len();
    nodes.push(Node {
        dim: 3,
        split: 0.0,
        a: start as u32,
        b: (start + ids.len()) as u32,
    });
    if ids.len() <= LEAF {
        return me as u32;
    }
    let mut lo = [f64::INFINITY; 3];
    let mut hi = [f64::NEG_INFINITY; 3];
    for &i in ids.iter() {
        for d in 0..3 {
            lo[d] = lo[d].min(points[i as usize][d]);
            hi[d] = hi[d].max(points[i as usize][d]);
        }
    }
    let dim = (0..3)
        .max_by(|&a, &b| (hi[a] - lo[a]).total_cmp(&(hi[b] - lo[b])))
        .unwrap_or(0);
    if hi[dim] - lo[dim] <= 0.0 {
        // All points coincide: one (large) leaf.
        return me as u32;
    }
    let mid = ids.len() / 2;
    ids.select_nth_unstable_by(mid, |&a, &b| {
        points[a as usize][dim].total_cmp(&points[b as usize][dim])
    });
    let split = points[ids[mid] as usize][dim];
    let (left, right) = ids.split_at_mut(mid);
    let l = build(points, left, start, nodes);
    let r = build(points, right, start + mid, nodes);
    nodes[me] = Node {
        dim: dim as u8,
        split,
        a: l,
        b: r,
    };
    me as u32
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geom::transform::Rng;

    #[test]
    fn matches_brute_force_with_and_without_bounds() {
        let mut rng = Rng::new(4);
        let pts: Vec<[f64; 3]> = (0..3000)
            .map(|_| {
                [
                    rng.normal() * 30.0,
                    rng.normal() * 10.0,
                    (rng.uniform() * 5.0).floor(),
                ]
            })
            .collect();
        let tree = KdTree3::new(&pts);
        for _ in 0..500 {
            let q = [rng.normal() * 40.0, rng.normal() * 15.0, rng.normal() * 4.0];
            let (bi, bd) = pts
                .iter()
                .enumerate()
                .map(|(i, p)| {
                    (
                        i,
                        (p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2) + (p[2] - q[2]).powi(2),
                    )
                })
                .fold((0, f64::INFINITY), |a, b| if b.1 < a.1 { b } else { a });
            let (i, d) = tree.nearest(&q).unwrap();
            assert_eq!(d, bd);
            assert_eq!(pts[i], pts[bi]);
            // A bound above the answer finds it; a bound below finds nothing.
            assert_eq!(tree.nearest_within(&q, bd * 1.5 + 1e-9).unwrap().1, bd);
            if bd > 0.0 {
                assert!(tree.nearest_within(&q, bd * 0.5).is_none());
            }
        }
    }

    #[test]
    fn empty_and_duplicate_points_do_not_panic() {
        assert!(KdTree3::new(&[]).nearest(&[0.0; 3]).is_none());
        let same = vec![[1.0, 2.0, 3.0]; 100];
        let t = KdTree3::new(&same);
        assert_eq!(t.nearest(&[1.0, 2.0, 4.0]).unwrap().1, 1.0);
    }
}
