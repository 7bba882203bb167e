//! Image edges for pose refinement: the gradient of a grey image after a Gaussian blur, and a
//! sub-pixel search along a line for the edge nearest to a predicted one (as in RAPiD-style edge
//! tracking).

/// The longest edge search along a normal, in px.
pub const MAX_REACH_PX: f64 = 512.0;

/// The blurred image's gradient (grey levels per pixel), row-major, (gx, gy) side by side: the
/// edge search reads both at each sample, so one cache line serves both.
pub struct Gradient {
    pub width: usize,
    pub height: usize,
    g: Vec<[f32; 2]>,
}

fn gaussian_kernel(sigma: f64) -> Vec<f32> {
    let r = (3.0 * sigma).ceil().max(1.0) as i64;
    let k: Vec<f64> = (-r..=r)
        .map(|i| (-(i * i) as f64 / (2.0 * sigma * sigma)).exp())
        .collect();
    let s: f64 = k.iter().sum();
    k.iter().map(|v| (v / s) as f32).collect()
}

/// Separable convolution with replicated borders; `horizontal` picks the axis.
fn convolve(img: &[f32], w: usize, h: usize, k: &[f32], horizontal: bool) -> Vec<f32> {
    let r = (k.len() / 2) as i64;
    let mut out = vec![0f32; w * h];
    for y in 0..h {
        for x in 0..w {
            let mut acc = 0f32;
            for (j, kv) in k.iter().enumerate() {
                let o = j as i64 - r;
                let (xx, yy) = if horizontal {
                    ((x as i64 + o).clamp(0, w as i64 - 1) as usize, y)
                } else {
                    (x, (y as i64 + o).clamp(0, h as i64 - 1) as usize)
                };
                acc += kv * img[yy * w + xx];
            }
            out[y * w + x] = acc;
        }
    }
    out
}

impl Gradient {
    /// `gray` is (height, width) row-major; `sigma` <= 0 skips the blur.
    pub fn new(gray: &[f32], width: usize, height: usize, sigma: f64) -> Gradient {
        let blurred = if sigma > 0.0 {
            let k = gaussian_kernel(sigma);
            let t = convolve(gray, width, height, &k, true);
            convolve(&t, width, height, &k, false)
        } else {
            gray.to_vec()
        };
        let at = |x: usize, y: usize| blurred[y * width + x];
        let mut g = vec![[0f32; 2]; width * height];
        for y in 0..height {
            for x in 0..width {
                let (xl, xr) = (x.saturating_sub(1), (x + 1).min(width - 1));
                let (yu, yd) = (y.saturating_sub(1), (y + 1).min(height - 1));
                g[y * width + x] = [
                    (at(xr, y) - at(xl, y)) / (xr - xl).max(1) as f32,
                    (at(x, yd) - at(x, yu)) / (yd - yu).max(1) as f32,
                ];
            }
        }
        Gradient { width, height, g }
    }

    fn inside(&self, u: f64, v: f64) -> bool {
        u >= 0.0 && v >= 0.0 && u <= (self.width - 1) as f64 && v <= (self.height - 1) as f64
    }

    /// Bilinear gradient at (u, v) (pixel centres at integers), a point inside the image.
    fn sample_inside(&self, u: f64, v: f64) -> (f64, f64) {
        // u, v >= 0 here, so truncation is the floor (and no libm call).
        let (x0, y0) = (u as usize, v as usize);
        let (x1, y1) = ((x0 + 1).min(self.width - 1), (y0 + 1).min(self.height - 1));
        let (fx, fy) = (u - x0 as f64, v - y0 as f64);
        let (a0, a1) = (self.g[y0 * self.width + x0], self.g[y0 * self.width + x1]);
        let (b0, b1) = (self.g[y1 * self.width + x0], self.g[y1 * self.width + x1]);
        let lerp = |c: usize| {
            let a = a0[c] as f64 * (1.0 - fx) + a1[c] as f64 * fx;
            let b = b0[c] as f64 * (1.0 - fx) + b1[c] as f64 * fx;
            a * (1.0 - fy) + b * fy
        };
        (lerp(0), lerp(1))
    }

    /// The signed offset (px, along the unit normal `n`) from `p` of the edge nearest to it within
    /// `reach`: the local maximum of |grad . n| closest to `p` that reaches `min_gradient`, placed
    /// at the centroid of the gradient over a pixel either side (a parabola through bilinear
    /// samples would lock onto pixel centres). Nearest rather than strongest: the search starts
    /// within a pixel or two of the true edge, and a stronger one beside it is usually another edge
    /// (a crease, a neighbour's outline).
    pub fn nearest_edge(
        &self,
        p: (f64, f64),
        n: (f64, f64),
        reach: f64,
        min_gradient: f64,
    ) -> Option<f64> {
        const STEP: f64 = 0.25;
        const HALF: i64 = 4; // samples in a pixel
        const ON_STACK: usize = 129; // a reach up to 14 px needs no allocation (called per contour pixel)
        if reach.is_nan() {
            return None;
        }
        // Bounded, as the band it follows can be any ratio wide: past MAX_REACH_PX it has left any crop.
        let m = (reach.clamp(0.0, MAX_REACH_PX) / STEP).round() as i64 + HALF;
        let len = 2 * m as usize + 1;
        let at = |i: i64| (p.0 + i as f64 * STEP * n.0, p.1 + i as f64 * STEP * n.1);
        // The samples lie on a segment and the image is convex: both ends inside, all inside.
        let ((ua, va), (ub, vb)) = (at(-m), at(m));
        if !(self.inside(ua, va) && self.inside(ub, vb)) {
            return None;
        }
        let mut stack = [f64::NAN; ON_STACK];
        let mut heap = Vec::new();
        let g: &mut [f64] = if len <= ON_STACK {
            &mut stack[..len]
        } else {
            heap.resize(len, f64::NAN);
            &mut heap
        };
        // Sampled on demand (NaN: not yet): the nearest edge is usually found a pixel or two out.
        let value = |g: &mut [f64], slot: usize| {
            if g[slot].is_nan() {
                let (u, v) = at(slot as i64 - m);
                let (gx, gy) = self.sample_inside(u, v);
                g[slot] = (gx * n.0 + gy * n.1).abs();
            }
            g[slot]
        };
        // Outward from p, the lower side first on ties: the local maximum nearest to p.
        let mut best: Option<usize> = None;
        'out: for k in 0..=(m - HALF) as usize {
            for i in [m as usize - k, m as usize + k] {
                let gi = value(g, i);
                if gi >= min_gradient && gi >= value(g, i - 1) && gi > value(g, i + 1) {
                    best = Some(i);
                    break 'out;
                }
                if k == 0 {
                    break;
                }
            }
        }
        // The centroid, re-centred until it settles (a window off the peak's middle pulls it).
        let mut c = best? as f64;
        for _ in 0..4 {
            let i = (c.round() as usize).clamp(HALF as usize, g.len() - 1 - HALF as usize);
            for j in i - HALF as usize..=i + HALF as usize {
                value(g, j);
            }
            let win = &g[i - HALF as usize..=i + HALF as usize];
            let base = win.iter().cloned().fold(f64::MAX, f64::min);
            let (mut sw, mut sx) = (0.0, 0.0);
            for (j, v) in win.iter().enumerate() {
                sw += v - base;
                sx += (v - base) * (i + j) as f64;
            }
            if sw <= 0.0 {
                break;
            }
            c = sx / sw - HALF as f64;
        }
        Some((c - m as f64) * STEP)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A vertical step edge at column `edge` (sub-pixel: the boundary pixel is mixed by area).
    fn step_image(w: usize, h: usize, edge: f64) -> Vec<f32> {
        let mut img = vec![0f32; w * h];
        for y in 0..h {
            for x in 0..w {
                let cover = (x as f64 + 0.5 - edge).clamp(0.0, 1.0); // share of the pixel right of the edge
                img[y * w + x] = (40.0 + 120.0 * cover) as f32;
            }
        }
        img
    }

    #[test]
    fn a_step_edge_is_found_to_a_tenth_of_a_pixel_from_either_side() {
        for edge in [20.3, 20.5, 20.8] {
            let g = Gradient::new(&step_image(48, 16, edge), 48, 16, 1.0);
            for start in [18.6, 21.9] {
                let s = g.nearest_edge((start, 8.0), (1.0, 0.0), 4.0, 3.0).unwrap();
                assert!(
                    (start + s - edge).abs() < 0.1,
                    "edge {edge} from {start}: {}",
                    start + s
                );
            }
        }
    }

    #[test]
    fn an_unbounded_or_nan_reach_searches_within_the_bound_instead_of_overflowing() {
        // Found by the `refine` fuzz target: a band ratio of 1e300 made the reach overflow.
        let g = Gradient::new(&step_image(48, 16, 20.5), 48, 16, 1.0);
        for reach in [f64::INFINITY, 1e300, -5.0] {
            let _ = g.nearest_edge((18.6, 8.0), (1.0, 0.0), reach, 3.0);
        }
        assert_eq!(g.nearest_edge((18.6, 8.0), (1.0, 0.0), f64::NAN, 3.0), None);
    }

    #[test]
    fn a_flat_image_has_no_edge() {
        let g = Gradient::new(&vec![100f32; 32 * 32], 32, 32, 1.0);
        assert_eq!(g.nearest_edge((16.0, 16.0), (0.6, 0.8), 4.0, 3.0), None);
    }

    #[test]
    fn the_nearest_of_two_edges_wins_over_the_stronger() {
        let (w, h) = (64, 8);
        let mut img = vec![0f32; w * h];
        for y in 0..h {
            for x in 0..w {
                img[y * w + x] = if x < 30 {
                    0.0
                } else if x < 34 {
                    40.0
                } else {
                    200.0
                };
            }
        }
        let g = Gradient::new(&img, w, h, 0.7);
        // Edges at 29.5 (40 levels) and 33.5 (160 levels); from 30.5 the weaker one is nearer.
        let s = g.nearest_edge((30.5, 4.0), (1.0, 0.0), 4.0, 3.0);
        assert!(s.is_some_and(|s| (30.5 + s - 29.5).abs() < 0.2), "{s:?}");
    }
}
