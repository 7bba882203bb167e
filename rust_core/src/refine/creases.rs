//! The crease term: a pixel and its right or lower neighbour on faces turned apart by more than
//! the crease angle; the image edge is searched for from between them along the step. Not within
//! `crease_clear_px` of the outline, whose edge it could not be told from there.

use super::accumulate::{tukey, EdgeTerm, Normal};
use super::mesh::Mesh;
use super::outline::outline_jacobian;
use super::DepthRefineParams;
use super::DepthView;

/// Counts the window's visible crease pixel pairs (and those on an image edge) and, with
/// `crease_weight` > 0, pulls them onto the edges.
pub(super) fn add_crease_residuals(mesh: &Mesh, term: &EdgeTerm, acc: &mut Normal) {
    let EdgeTerm { view, p, win, .. } = *term;
    let (x0, y0, r) = (win.x0, win.y0, &win.r);
    let (bw, bh) = (r.width, r.height);
    let cos_crease = p.search_crease_deg.to_radians().cos();
    // (the distance only where it is asked for: this runs in every iteration)
    let near_outline = (p.crease_clear_px > 0.0).then(|| distance_outside(&r.index, bw, bh));
    let cleared = |i: usize| {
        near_outline
            .as_ref()
            .is_none_or(|d| d[i] as f64 > p.crease_clear_px)
    };
    let crease_w = crease_weight(view, p);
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
                pull_crease(term, (gx, gy), z, (dx, dy), crease_w, acc);
            }
        }
    }
}

/// The crease pull's weight per pixel in this view (`crease_focal_px` scales it with the focal
/// length like the search's outline weight).
fn crease_weight(view: &DepthView, p: &DepthRefineParams) -> f64 {
    p.edge_weight
        * p.crease_weight
        * p.crease_focal_px
            .map_or(1.0, |f| 0.5 * (view.cam.k[(0, 0)] + view.cam.k[(1, 1)]) / f)
}

/// One crease pair between pixel (gx, gy) and its neighbour a step (dx, dy) on: counted when an
/// image edge lies near, and pulled onto it with `crease_weight` > 0.
fn pull_crease(
    term: &EdgeTerm,
    (gx, gy): (usize, usize),
    z: f64,
    (dx, dy): (usize, usize),
    crease_w: f64,
    acc: &mut Normal,
) {
    let EdgeTerm {
        view,
        grad,
        pose,
        p,
        ..
    } = *term;
    let (edge_c, reach) = (term.scale.c, term.scale.reach);
    let q = (gx as f64 + 0.5 * dx as f64, gy as f64 + 0.5 * dy as f64);
    let Some(res) = grad.nearest_edge(q, (dx as f64, dy as f64), reach, p.edge_min_gradient) else {
        return;
    };
    let Some(w) = tukey(res / edge_c) else {
        return;
    };
    acc.crease_edges += 1;
    if p.crease_weight > 0.0 {
        let n = (dx as f64, dy as f64);
        let jac = outline_jacobian(view.cam, pose, (gx as f64, gy as f64), z, n);
        acc.add(jac, res, w * crease_w);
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

#[cfg(test)]
mod tests {
    use super::*;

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
}
