//! The model mesh: its faces' normals and its surface's centroid and principal axes.

use crate::error::{CoreError, Result};
use crate::geom::raster::{self, Instance};
use crate::geom::transform::Pose;
use nalgebra::{Matrix3, Vector3};

/// A triangle mesh in the model frame with its face normals, and its surface's centroid and
/// principal axes (longest spread first), about which the turn search turns a start.
pub struct Mesh {
    pub(super) vertices: Vec<[f64; 3]>,
    pub(super) faces: Vec<[usize; 3]>,
    pub(super) normals: Vec<Vector3<f64>>,
    pub(super) centroid: Vector3<f64>,
    pub(super) axes: [Vector3<f64>; 3],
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

/// The mesh's vertices moved by `pose_c` (model to camera).
pub(super) fn placed(mesh: &Mesh, pose_c: &Pose) -> Vec<[f64; 3]> {
    mesh.vertices
        .iter()
        .map(|v| pose_c.apply(&Vector3::from(*v)).into())
        .collect()
}
