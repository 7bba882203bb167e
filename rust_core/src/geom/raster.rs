//! Z-buffer rasterisation of triangle meshes in a pinhole camera: exact planar depth, the instance
//! seen at each pixel, and per-instance amodal masks. Used for amodal masks (the renderer only gives
//! visible ones) and for synthetic test scenes.
//!
//! Pixel convention (OpenCV): pixel (row i, column j) is sampled at image point (u, v) = (j, i);
//! K maps camera-frame points to those coordinates.

use crate::error::{CoreError, Result};
use nalgebra::{Matrix3, Vector3};
use rayon::prelude::*;

/// One mesh placed in the camera frame (mm).
pub struct Instance<'a> {
    pub vertices: &'a [[f64; 3]],
    pub faces: &'a [[usize; 3]],
}

pub struct Raster {
    pub width: usize,
    pub height: usize,
    /// Planar camera z in mm; 0 where nothing is seen.
    pub depth: Vec<f32>,
    /// Index of the instance seen at each pixel; -1 for background.
    pub index: Vec<i32>,
}

const NEAR_MM: f64 = 1.0;

fn check(inst: &Instance, n: usize) -> Result<()> {
    for f in inst.faces {
        if f.iter().any(|&i| i >= inst.vertices.len()) {
            return Err(CoreError::input(
                format!("instances[{n}].faces"),
                "face index out of range",
            ));
        }
    }
    if inst.vertices.iter().flatten().any(|x| !x.is_finite()) {
        return Err(CoreError::input(
            format!("instances[{n}].vertices"),
            "NaN or infinite vertex",
        ));
    }
    Ok(())
}

/// Draws one instance into a z-buffer; `index` receives `id`, or the face's index when `id` is None.
fn draw(
    k: &Matrix3<f64>,
    inst: &Instance,
    id: Option<i32>,
    width: usize,
    height: usize,
    depth: &mut [f32],
    index: &mut [i32],
) {
    let proj = project(k, inst);
    for (fi, f) in inst.faces.iter().enumerate() {
        let id = id.unwrap_or(fi as i32);
        let (Some(a), Some(b), Some(c)) = (proj[f[0]], proj[f[1]], proj[f[2]]) else {
            continue; // behind the near plane: parts are always well in front of the camera
        };
        draw_triangle([a, b, c], id, width, height, depth, index);
    }
}

/// A vertex in the image: (u, v, camera z).
type Projected = (f64, f64, f64);

/// Each vertex's image point and depth; `None` behind the near plane.
fn project(k: &Matrix3<f64>, inst: &Instance) -> Vec<Option<Projected>> {
    inst.vertices
        .iter()
        .map(|v| {
            if v[2] <= NEAR_MM {
                return None;
            }
            let p = k * Vector3::new(v[0], v[1], v[2]);
            Some((p.x / p.z, p.y / p.z, v[2]))
        })
        .collect()
}

/// Z-buffers one projected triangle: each pixel inside it takes `id` where it is nearer.
fn draw_triangle(
    tri: [Projected; 3],
    id: i32,
    width: usize,
    height: usize,
    depth: &mut [f32],
    index: &mut [i32],
) {
    draw_triangle_in(tri, id, (width, height), depth, index, row_span);
}

/// The columns of one row (triangle, row, box columns) that may hold the triangle's pixels.
type Span = fn([Projected; 3], f64, i64, i64) -> (i64, i64);

/// [`draw_triangle`], testing each row's pixels within `span`.
fn draw_triangle_in(
    [a, b, c]: [Projected; 3],
    id: i32,
    (width, height): (usize, usize),
    depth: &mut [f32],
    index: &mut [i32],
    span: Span,
) {
    let area = (b.0 - a.0) * (c.1 - a.1) - (b.1 - a.1) * (c.0 - a.0);
    if area.abs() < 1e-12 {
        return;
    }
    let x0 = a.0.min(b.0).min(c.0).ceil().max(0.0) as i64;
    let x1 = a.0.max(b.0).max(c.0).floor().min(width as f64 - 1.0) as i64;
    let y0 = a.1.min(b.1).min(c.1).ceil().max(0.0) as i64;
    let y1 = a.1.max(b.1).max(c.1).floor().min(height as f64 - 1.0) as i64;
    if x0 > x1 || y0 > y1 {
        return;
    }
    let inv = 1.0 / area;
    let (iza, izb, izc) = (1.0 / a.2, 1.0 / b.2, 1.0 / c.2);
    for y in y0..=y1 {
        let py = y as f64;
        let (xa, xb) = span([a, b, c], py, x0, x1);
        for x in xa..=xb {
            let px = x as f64;
            // Barycentric weights; all of one sign inside. Ties on shared edges go to both
            // triangles, which is harmless for a z-buffer.
            let w0 = ((b.0 - px) * (c.1 - py) - (b.1 - py) * (c.0 - px)) * inv;
            let w1 = ((c.0 - px) * (a.1 - py) - (c.1 - py) * (a.0 - px)) * inv;
            let w2 = 1.0 - w0 - w1;
            if w0 < 0.0 || w1 < 0.0 || w2 < 0.0 {
                continue;
            }
            // 1/z is affine in screen space under perspective projection.
            let z = 1.0 / (w0 * iza + w1 * izb + w2 * izc);
            let i = y as usize * width + x as usize;
            let zf = z as f32;
            if index[i] < 0 || zf < depth[i] {
                depth[i] = zf;
                index[i] = id;
            }
        }
    }
}

/// The columns of row `py` within `x0..=x1` that can lie inside the triangle, a pixel wider each
/// side than the edges' crossings (the exact test decides; thin triangles span few of their box's
/// pixels). An edge nearly parallel to the row narrows nothing: its crossing is ill-conditioned.
fn row_span([a, b, c]: [Projected; 3], py: f64, x0: i64, x1: i64) -> (i64, i64) {
    let (mut lo, mut hi) = (x0 as f64, x1 as f64);
    let inside_sign = ((b.0 - a.0) * (c.1 - a.1) - (b.1 - a.1) * (c.0 - a.0)).signum();
    for (p, q) in [(b, c), (c, a), (a, b)] {
        // The edge function (p.0 - x)(q.1 - py) - (p.1 - py)(q.0 - x) is linear in x: s - t + beta x.
        let beta = p.1 - q.1;
        let (s, t) = (p.0 * (q.1 - py), (p.1 - py) * q.0);
        // Rounding moves the crossing by ~1e-16 (|s| + |t|) / |beta| px: keep that well under the margin.
        let well_posed = beta.abs() > 1e-13 * (s.abs() + t.abs());
        if !well_posed {
            continue;
        }
        let cross = -(s - t) / beta;
        if beta * inside_sign > 0.0 {
            lo = lo.max(cross);
        } else {
            hi = hi.min(cross);
        }
    }
    // (f64::max and min skip a NaN crossing, so lo and hi stay numbers)
    if lo > hi {
        return (1, 0);
    }
    (
        (lo.floor() as i64 - 1).max(x0),
        (hi.ceil() as i64 + 1).min(x1),
    )
}

/// All instances together (visible surfaces) and, when asked, each alone (amodal masks).
pub fn rasterize(
    k: &Matrix3<f64>,
    instances: &[Instance],
    width: usize,
    height: usize,
    amodal: bool,
) -> Result<(Raster, Vec<Vec<bool>>)> {
    if width == 0 || height == 0 || width > 1 << 15 || height > 1 << 15 {
        return Err(CoreError::input(
            "size",
            format!("bad image size {width}x{height}"),
        ));
    }
    if !k.iter().all(|x| x.is_finite()) || k[(0, 0)] <= 0.0 || k[(1, 1)] <= 0.0 {
        return Err(CoreError::input(
            "K",
            "focal lengths must be positive and finite",
        ));
    }
    for (n, inst) in instances.iter().enumerate() {
        check(inst, n)?;
    }
    let mut depth = vec![0f32; width * height];
    let mut index = vec![-1i32; width * height];
    for (n, inst) in instances.iter().enumerate() {
        draw(
            k,
            inst,
            Some(n as i32),
            width,
            height,
            &mut depth,
            &mut index,
        );
    }
    let masks = if amodal {
        instances
            .par_iter()
            .map(|inst| {
                let mut d = vec![0f32; width * height];
                let mut ix = vec![-1i32; width * height];
                draw(k, inst, Some(0), width, height, &mut d, &mut ix);
                ix.iter().map(|&v| v >= 0).collect()
            })
            .collect()
    } else {
        Vec::new()
    };
    Ok((
        Raster {
            width,
            height,
            depth,
            index,
        },
        masks,
    ))
}

/// One instance alone, its `index` holding the face seen at each pixel (-1 = background): for
/// refinements that need the surface normal there. No checks: callers pass validated meshes.
pub fn rasterize_faces(k: &Matrix3<f64>, inst: &Instance, width: usize, height: usize) -> Raster {
    let mut depth = vec![0f32; width * height];
    let mut index = vec![-1i32; width * height];
    draw(k, inst, None, width, height, &mut depth, &mut index);
    Raster {
        width,
        height,
        depth,
        index,
    }
}

/// Checks a mesh once (face indices in range, finite vertices).
pub fn check_instance(inst: &Instance) -> Result<()> {
    check(inst, 0)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geom::transform::Rng;

    #[test]
    fn row_spans_skip_no_pixel_the_whole_box_would_draw() {
        // Every pixel of the triangle's box tested, as without spans: slivers, edges near the
        // row direction, and far-out vertices, each drawn both ways into the same buffers.
        let mut rng = Rng::new(11);
        let (w, h) = (64, 48);
        for n in 0..3000 {
            let spread = [5.0, 40.0, 1e5][n % 3];
            let mut v = || {
                (
                    rng.uniform() * spread - spread / 2.0 + 32.0,
                    rng.uniform() * 40.0,
                    100.0 + rng.uniform(),
                )
            };
            let tri = [
                v(),
                v(),
                if n % 7 == 0 {
                    let a = v();
                    (a.0, a.1 + 1e-9, a.2)
                } else {
                    v()
                },
            ];
            let (mut d0, mut i0) = (vec![0f32; w * h], vec![-1i32; w * h]);
            draw_triangle(tri, 1, w, h, &mut d0, &mut i0);
            let (mut d1, mut i1) = (vec![0f32; w * h], vec![-1i32; w * h]);
            draw_triangle_in(tri, 1, (w, h), &mut d1, &mut i1, |_, _, x0, x1| (x0, x1));
            assert_eq!((d0, i0), (d1, i1), "{tri:?}");
        }
    }

    fn square(z: f64, half: f64) -> (Vec<[f64; 3]>, Vec<[usize; 3]>) {
        (
            vec![
                [-half, -half, z],
                [half, -half, z],
                [half, half, z],
                [-half, half, z],
            ],
            vec![[0, 1, 2], [0, 2, 3]],
        )
    }

    #[test]
    fn a_fronto_parallel_square_has_exact_depth_and_projected_extent() {
        let k = Matrix3::new(100.0, 0.0, 31.5, 0.0, 100.0, 31.5, 0.0, 0.0, 1.0);
        let (v, f) = square(500.0, 50.0); // projects to +-10 px around the centre
        let inst = [Instance {
            vertices: &v,
            faces: &f,
        }];
        let (r, m) = rasterize(&k, &inst, 64, 64, true).unwrap();
        let n = r.index.iter().filter(|&&i| i == 0).count();
        assert_eq!(n, 20 * 20); // columns 21.5+0.5 .. 41.5-0.5: pixels 22..=41
        assert!(r
            .depth
            .iter()
            .zip(&r.index)
            .all(|(&d, &i)| i < 0 || (d - 500.0).abs() < 1e-3));
        assert_eq!(m[0].iter().filter(|&&b| b).count(), n);
    }

    #[test]
    fn the_nearer_instance_wins_and_amodal_keeps_the_hidden_one_whole() {
        let k = Matrix3::new(100.0, 0.0, 31.5, 0.0, 100.0, 31.5, 0.0, 0.0, 1.0);
        let (v0, f0) = square(600.0, 60.0);
        let (v1, f1) = square(400.0, 20.0);
        let inst = [
            Instance {
                vertices: &v0,
                faces: &f0,
            },
            Instance {
                vertices: &v1,
                faces: &f1,
            },
        ];
        let (r, m) = rasterize(&k, &inst, 64, 64, true).unwrap();
        let visible0 = r.index.iter().filter(|&&i| i == 0).count();
        let amodal0 = m[0].iter().filter(|&&b| b).count();
        assert!(visible0 < amodal0);
        assert_eq!(amodal0, 20 * 20);
    }

    #[test]
    fn bad_face_index_is_an_error_not_a_panic() {
        let k = Matrix3::new(100.0, 0.0, 31.5, 0.0, 100.0, 31.5, 0.0, 0.0, 1.0);
        let v = vec![[0.0, 0.0, 100.0]];
        let f = vec![[0, 1, 2]];
        let inst = [Instance {
            vertices: &v,
            faces: &f,
        }];
        assert!(rasterize(&k, &inst, 8, 8, false).is_err());
    }
}
