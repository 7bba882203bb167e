//! The refinement of one start: Gauss-Newton steps summed over the views while the agreement
//! band shrinks from `tau_start` to `tau_end`.

use super::accumulate::{accumulate, Normal};
use super::mesh::Mesh;
use super::{DepthRefineParams, DepthView, Refined};
use crate::geom::edges::Gradient;
use crate::geom::transform::{exp_so3, Pose};
use nalgebra::{Matrix3, Matrix6, Vector3};

pub(super) fn refine_one(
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
        let acc = normal_equations(mesh, views, grads, &pose, tau, p);
        it += 1;
        if acc.pixels < p.min_pixels.max(6) {
            // (a shiny part's depth often agrees within the wide band but not the narrow one)
            if p.keep_last_supported && pixels > 0 {
                break;
            }
            return failed(it);
        }
        let Some((w, dt)) = solve_step(&acc) else {
            return failed(it);
        };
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

/// Every view's residuals at `pose` within band `tau`, views in order.
fn normal_equations(
    mesh: &Mesh,
    views: &[DepthView],
    grads: &[Option<Gradient>],
    pose: &Pose,
    tau: f64,
    p: &DepthRefineParams,
) -> Normal {
    let mut acc = Normal::default();
    for (view, grad) in views.iter().zip(grads) {
        accumulate(mesh, view, grad.as_ref(), pose, tau, p, &mut acc);
    }
    acc
}

/// The step (rotation vector, translation) solving the damped normal equations; None where they
/// are singular or the step is not finite.
fn solve_step(acc: &Normal) -> Option<(Vector3<f64>, Vector3<f64>)> {
    let a = acc.a;
    let chol = (a + Matrix6::identity() * 1e-9 * a.trace().max(1e-12)).cholesky()?;
    let xi = chol.solve(&acc.b);
    if !xi.iter().all(|v| v.is_finite()) {
        return None;
    }
    let w = Vector3::new(xi[0], xi[1], xi[2]);
    let dt = Vector3::new(xi[3], xi[4], xi[5]);
    Some((w, dt))
}
