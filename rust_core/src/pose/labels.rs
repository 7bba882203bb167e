//! Keypoint labels made to agree across an object's detections, up to the part's symmetries.
//!
//! A symmetric part's keypoints are chosen so that its symmetries permute them, and training labels
//! each crop by the canonical one of its equivalent poses (binsight/cad/canonical.py). Two views of
//! one part may then label the same physical keypoint differently, by a group element. Before the
//! views are fused, each detection's labels are permuted by the group element that brings its
//! keypoints onto those of the object's strongest detection.

use crate::geom::camera::Camera;
use crate::geom::transform::Pose;
use crate::pose::fusion::{Detection, Heatmaps};
use nalgebra::Vector3;

/// The permutations of the keypoints that the symmetries induce, identity first and each once:
/// `perm[k] = m` where S·o_k = o_m within `tol` (mm). Symmetries that do not permute the
/// keypoints (keypoints not chosen for them) give none.
pub fn keypoint_permutations(kps: &[Vector3<f64>], syms: &[Pose], tol: f64) -> Vec<Vec<usize>> {
    let mut out = vec![(0..kps.len()).collect::<Vec<usize>>()];
    for s in syms {
        let perm: Option<Vec<usize>> = kps
            .iter()
            .map(|o| {
                let q = s.apply(o);
                kps.iter().position(|m| (m - q).norm() <= tol)
            })
            .collect();
        let Some(perm) = perm else { continue };
        let mut seen = vec![false; kps.len()];
        let bijective = perm.iter().all(|&m| !std::mem::replace(&mut seen[m], true));
        if bijective && !out.contains(&perm) {
            out.push(perm);
        }
    }
    out
}

/// Per keypoint, the coordinate-wise median of a detection's votes in the world frame.
fn keypoint_medians(cam: &Camera, det: &Detection<'_>) -> Vec<Option<Vector3<f64>>> {
    let mut per_kp: Vec<Vec<Vector3<f64>>> = vec![Vec::new(); det.heatmaps.k];
    for c in &det.candidates {
        per_kp[c.kp].push(cam.to_world(&c.p));
    }
    per_kp
        .into_iter()
        .map(|v| {
            (!v.is_empty())
                .then(|| Vector3::from_fn(|i, _| median(v.iter().map(|p| p[i]).collect())))
        })
        .collect()
}

fn median(mut v: Vec<f64>) -> f64 {
    let mid = v.len() / 2;
    *v.select_nth_unstable_by(mid, f64::total_cmp).1
}

/// The median distance between a detection's keypoints, relabelled by `perm`, and the reference's.
fn disagreement(
    det: &[Option<Vector3<f64>>],
    reference: &[Option<Vector3<f64>>],
    perm: &[usize],
) -> f64 {
    let d: Vec<f64> = det
        .iter()
        .enumerate()
        .filter_map(|(k, p)| Some((p.as_ref()? - reference[perm[k]].as_ref()?).norm()))
        .collect();
    if d.is_empty() {
        f64::INFINITY
    } else {
        median(d)
    }
}

/// For each of the group's detections, the index into `perms` that aligns its labels with the
/// group's detection with the most votes (which keeps its own: 0).
pub fn align(
    cams: &[Camera],
    dets: &[Detection<'_>],
    group: &[usize],
    perms: &[Vec<usize>],
) -> Vec<usize> {
    let Some(&reference) = group.iter().max_by_key(|&&d| dets[d].candidates.len()) else {
        return Vec::new();
    };
    let medians = |d: usize| keypoint_medians(&cams[dets[d].view], &dets[d]);
    let ref_kps = medians(reference);
    group
        .iter()
        .map(|&d| {
            if d == reference || perms.len() < 2 {
                return 0;
            }
            let kps = medians(d);
            let costs = perms.iter().map(|p| disagreement(&kps, &ref_kps, p));
            // Ties (no votes in common) keep the detection's own labels.
            costs
                .enumerate()
                .fold(
                    (0, f64::INFINITY),
                    |b, (i, c)| if c < b.1 { (i, c) } else { b },
                )
                .0
        })
        .collect()
}

/// The detection with label k renamed perm[k]: its votes and its heatmap channels.
pub fn relabel<'a>(det: &Detection<'a>, perm: &[usize]) -> Detection<'a> {
    let h = &det.heatmaps;
    let cell = h.h * h.w;
    let mut data = vec![0.0f32; h.data.len()];
    for (k, &m) in perm.iter().enumerate() {
        data[m * cell..(m + 1) * cell].copy_from_slice(&h.data[k * cell..(k + 1) * cell]);
    }
    let mut candidates = det.candidates.clone();
    for c in &mut candidates {
        c.kp = perm[c.kp];
    }
    Detection {
        view: det.view,
        heatmaps: Heatmaps {
            data: data.into(),
            ..h.clone()
        },
        candidates,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geom::transform::axis_angle;

    fn square() -> Vec<Vector3<f64>> {
        // Four keypoints a quarter turn apart about z, and the centre.
        let mut k: Vec<_> = (0..4)
            .map(|i| {
                let a = i as f64 * std::f64::consts::FRAC_PI_2;
                Vector3::new(20.0 * a.cos(), 20.0 * a.sin(), 3.0)
            })
            .collect();
        k.push(Vector3::zeros());
        k
    }

    fn quarter(n: usize) -> Pose {
        let a = n as f64 * std::f64::consts::FRAC_PI_2;
        Pose::new(axis_angle(&Vector3::z(), a), Vector3::zeros())
    }

    #[test]
    fn a_c4_group_permutes_four_keypoints_cyclically_and_keeps_the_centre() {
        let syms: Vec<Pose> = (0..4).map(quarter).collect();
        let perms = keypoint_permutations(&square(), &syms, 1e-6);
        assert_eq!(perms.len(), 4);
        assert_eq!(perms[0], vec![0, 1, 2, 3, 4]);
        assert!(perms.contains(&vec![1, 2, 3, 0, 4]));
        assert!(perms.iter().all(|p| p[4] == 4));
    }

    #[test]
    fn symmetries_that_do_not_permute_the_keypoints_give_no_permutation() {
        let mut k = square();
        k[0].x += 1.0;
        assert_eq!(keypoint_permutations(&k, &[quarter(1)], 1e-6).len(), 1);
    }

    #[test]
    fn disagreement_is_zero_for_the_permutation_that_relabels_a_turned_view() {
        let reference: Vec<_> = square().into_iter().map(Some).collect();
        // This view's label k sits where the reference has label k + 1.
        let turned: Vec<_> = (0..5)
            .map(|k| reference[if k == 4 { 4 } else { (k + 1) % 4 }])
            .collect();
        let perms =
            keypoint_permutations(&square(), &(0..4).map(quarter).collect::<Vec<_>>(), 1e-6);
        let best = perms
            .iter()
            .min_by(|a, b| {
                disagreement(&turned, &reference, a)
                    .total_cmp(&disagreement(&turned, &reference, b))
            })
            .unwrap();
        assert_eq!(best, &vec![1, 2, 3, 0, 4]);
        assert!(disagreement(&turned, &reference, best) < 1e-12);
    }
}
