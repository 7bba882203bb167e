//! Association: detections of the same object grouped across views by their centre keypoint.

use crate::error::{CoreError, Result};
use crate::geom::camera::Camera;
use crate::pose::fusion::{Detection, WorldCandidate};
use nalgebra::Vector3;

/// World-frame robust centre of each detection's centre-keypoint (index K−1) votes and their
/// number, as [`associate`] uses them; detections must have passed [`check_detections`].
pub fn detection_centres(
    cams: &[Camera],
    dets: &[Detection<'_>],
    radius: f64,
) -> Vec<(Option<Vector3<f64>>, usize)> {
    dets.iter()
        .map(|d| {
            let kc = d.heatmaps.k - 1;
            let cam = &cams[d.view];
            let votes: Vec<Vector3<f64>> = d
                .candidates
                .iter()
                .filter(|c| c.kp == kc)
                .map(|c| cam.to_world(&c.p))
                .collect();
            (robust_centre(&votes, radius), votes.len())
        })
        .collect()
}

/// Robust centre of a set of votes: the coordinate-wise median, then a few mean-shift steps
/// (mean of the votes within `radius`), which keeps the mode rather than the mean when a third of
/// the votes are outliers.
pub fn robust_centre(votes: &[Vector3<f64>], radius: f64) -> Option<Vector3<f64>> {
    if votes.is_empty() {
        return None;
    }
    let median = |axis: usize| {
        let mut v: Vec<f64> = votes.iter().map(|p| p[axis]).collect();
        let mid = v.len() / 2;
        let (_, m, _) = v.select_nth_unstable_by(mid, f64::total_cmp);
        *m
    };
    let mut c = Vector3::new(median(0), median(1), median(2));
    let r2 = radius * radius;
    for _ in 0..5 {
        let (mut s, mut n) = (Vector3::zeros(), 0usize);
        for p in votes {
            if (p - c).norm_squared() <= r2 {
                s += p;
                n += 1;
            }
        }
        if n == 0 {
            break;
        }
        let next = s / n as f64;
        let moved = (next - c).norm();
        c = next;
        if moved < 1e-6 * radius {
            break;
        }
    }
    Some(c)
}

/// Detections grouped as one object.
#[derive(Debug, Clone, PartialEq)]
pub struct Group {
    /// Detection indices, at most one per view.
    pub detections: Vec<usize>,
    /// World position of the object's centre keypoint (vote-weighted over the detections);
    /// `None` when no detection had centre votes.
    pub centre: Option<Vector3<f64>>,
}

/// Groups detections of the same object across views by their centre keypoint (index K−1).
///
/// Each detection's centre is the robust centre of its centre-keypoint votes in the world frame.
/// Detections are taken in decreasing number of centre votes; each joins the nearest group whose
/// centre is within `radius` (mm) and which has no detection from the same view yet (one object
/// appears at most once per view), else it starts a group. The paper uses 2 mm; that assumes very
/// accurate single-view centres, so callers should pick ≈ 3× their single-view centre error and
/// below the smallest distance between two object centres (about the object's thinnest size).
pub fn associate(
    dets: &[Detection],
    world: &[Vec<WorldCandidate>],
    radius: f64,
) -> Result<Vec<Group>> {
    check_radius(radius)?;
    if world.len() != dets.len() {
        return Err(CoreError::input(
            "detections",
            "world candidates do not match detections",
        ));
    }
    let centres = world
        .iter()
        .enumerate()
        .map(|(i, wc)| {
            let kc = dets[i].heatmaps.k - 1;
            let votes: Vec<Vector3<f64>> = wc.iter().filter(|c| c.kp == kc).map(|c| c.p).collect();
            (robust_centre(&votes, radius), votes.len())
        })
        .collect();
    associate_centres(dets, centres, radius)
}

fn check_radius(radius: f64) -> Result<()> {
    if !(radius > 0.0 && radius.is_finite()) {
        return Err(CoreError::input(
            "assoc_radius",
            "must be a finite number > 0",
        ));
    }
    Ok(())
}

/// [`associate`] from each detection's (centre, number of centre votes), as
/// [`detection_centres`] gives them.
pub fn associate_centres(
    dets: &[Detection<'_>],
    centres: Vec<(Option<Vector3<f64>>, usize)>,
    radius: f64,
) -> Result<Vec<Group>> {
    check_radius(radius)?;
    if centres.len() != dets.len() {
        return Err(CoreError::input(
            "detections",
            "centres do not match detections",
        ));
    }
    let mut groups: Vec<Growing> = Vec::new();
    for (i, c, n) in most_votes_first(centres) {
        let view = dets[i].view;
        let Some(c) = c else {
            groups.push((
                Group {
                    detections: vec![i],
                    centre: None,
                },
                Vector3::zeros(),
                0.0,
            ));
            continue;
        };
        let w = n as f64;
        match nearest_open_group(&groups, dets, view, &c, radius) {
            Some(gi) => join(&mut groups[gi], i, &c, w),
            None => groups.push((
                Group {
                    detections: vec![i],
                    centre: Some(c),
                },
                c,
                w,
            )),
        }
    }
    Ok(groups
        .into_iter()
        .map(|(mut g, _, _)| {
            g.detections.sort_unstable();
            g
        })
        .collect())
}

/// A group being built: the group, its running vote-weighted centre and its total weight (0 for a
/// group without a centre, which no detection joins).
type Growing = (Group, Vector3<f64>, f64);

/// (detection index, centre, votes), more votes first: a well-seen detection anchors its group.
/// Ties keep input order.
fn most_votes_first(
    centres: Vec<(Option<Vector3<f64>>, usize)>,
) -> Vec<(usize, Option<Vector3<f64>>, usize)> {
    let mut centres: Vec<(usize, Option<Vector3<f64>>, usize)> = centres
        .into_iter()
        .enumerate()
        .map(|(i, (c, n))| (i, c, n))
        .collect();
    centres.sort_by(|a, b| b.2.cmp(&a.2).then(a.0.cmp(&b.0)));
    centres
}

/// The group with a centre nearest `c` within `radius` that has no detection of `view` yet
/// (the first of equally near ones).
fn nearest_open_group(
    groups: &[Growing],
    dets: &[Detection<'_>],
    view: usize,
    c: &Vector3<f64>,
    radius: f64,
) -> Option<usize> {
    let mut best: Option<(usize, f64)> = None;
    for (gi, (g, gc, gw)) in groups.iter().enumerate() {
        if *gw == 0.0 || g.detections.iter().any(|&d| dets[d].view == view) {
            continue;
        }
        let dist = (gc - c).norm();
        if dist < radius && best.is_none_or(|(_, b)| dist < b) {
            best = Some((gi, dist));
        }
    }
    best.map(|(gi, _)| gi)
}

/// Adds detection `i` with centre `c` and weight `w` to a group, moving its centre.
fn join(group: &mut Growing, i: usize, c: &Vector3<f64>, w: f64) {
    let (g, gc, gw) = group;
    g.detections.push(i);
    *gc = (*gc * *gw + c * w) / (*gw + w);
    *gw += w;
    g.centre = Some(*gc);
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geom::transform::Pose;
    use crate::pose::fusion::{to_world, Candidate, CropBox, Heatmaps};
    use nalgebra::Matrix3;

    fn cam() -> Camera {
        let k = Matrix3::new(500.0, 0.0, 320.0, 0.0, 500.0, 240.0, 0.0, 0.0, 1.0);
        Camera::new(k, Pose::identity(), Some((640, 480))).unwrap()
    }

    #[test]
    fn robust_centre_ignores_a_third_of_outliers() {
        let mut rng = crate::geom::transform::Rng::new(3);
        let truth = Vector3::new(10.0, 20.0, 600.0);
        let mut v: Vec<_> = (0..70)
            .map(|_| truth + Vector3::new(rng.normal(), rng.normal(), rng.normal()) * 0.5)
            .collect();
        v.extend(
            (0..30)
                .map(|_| truth + Vector3::new(rng.uniform(), rng.uniform(), rng.uniform()) * 60.0),
        );
        let c = robust_centre(&v, 5.0).unwrap();
        assert!((c - truth).norm() < 0.3, "{c:?}");
        assert!(robust_centre(&[], 5.0).is_none());
    }

    #[test]
    fn association_groups_by_centre_and_never_twice_per_view() {
        let cams = vec![cam(), cam(), cam()];
        let crop = CropBox {
            x0: 0.0,
            y0: 0.0,
            sx: 1.0,
            sy: 1.0,
        };
        let det = |view, centre: Vector3<f64>| Detection {
            view,
            heatmaps: Heatmaps::new(2, 1, 1, vec![0.0; 2], crop).unwrap(),
            candidates: (0..5)
                .map(|i| Candidate {
                    kp: 1,
                    p: centre + Vector3::x() * (i as f64 * 0.1),
                    pixel: i,
                    src: centre,
                })
                .collect(),
        };
        let a = Vector3::new(0.0, 0.0, 500.0);
        let b = Vector3::new(30.0, 0.0, 500.0);
        // Two objects, seen in views 0-2; view 1 also has a second detection near a.
        let dets = vec![
            det(0, a),
            det(1, a),
            det(2, b),
            det(0, b),
            det(1, a + Vector3::x() * 2.0),
        ];
        let w = to_world(&cams, &dets).unwrap();
        let groups = associate(&dets, &w, 5.0).unwrap();
        let mut sets: Vec<Vec<usize>> = groups.iter().map(|g| g.detections.clone()).collect();
        sets.sort();
        assert_eq!(sets, vec![vec![0, 1], vec![2, 3], vec![4]]);
        assert!(associate(&dets, &w, 0.0).is_err());
        let bad = vec![det(7, a)];
        assert!(to_world(&cams, &bad).is_err());
    }
}
