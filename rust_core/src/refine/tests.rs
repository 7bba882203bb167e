//! The refinement's tests: synthetic parts rendered into exact (or doctored) depth and grey
//! images, refined from offset starts.

// Test code: a scene or scenario reads best whole, so the length limit does not apply here.
#![allow(clippy::too_many_lines)]

use super::mesh::placed;
use super::search::{best_finalist, shifted, support, turned};
use super::*;
use crate::geom::raster::{self, Instance};
use crate::geom::transform::{axis_angle, rotation_distance};
use crate::synth;
use nalgebra::{Matrix3, Vector3};

/// Axis-aligned boxes (min, max corners, mm) as one mesh.
fn boxes(parts: &[([f64; 3], [f64; 3])]) -> Mesh {
    let mut v: Vec<[f64; 3]> = Vec::new();
    let mut f: Vec<[usize; 3]> = Vec::new();
    for (lo, hi) in parts {
        let o = v.len();
        for i in 0..8 {
            v.push([
                if i & 1 == 0 { lo[0] } else { hi[0] },
                if i & 2 == 0 { lo[1] } else { hi[1] },
                if i & 4 == 0 { lo[2] } else { hi[2] },
            ]);
        }
        for q in [
            [0, 1, 3, 2],
            [4, 6, 7, 5],
            [0, 4, 5, 1],
            [2, 3, 7, 6],
            [0, 2, 6, 4],
            [1, 5, 7, 3],
        ] {
            f.push([o + q[0], o + q[1], o + q[2]]);
            f.push([o + q[0], o + q[2], o + q[3]]);
        }
    }
    Mesh::new(v, f).unwrap()
}

/// An L of two boxes (mm): no symmetry, so depth fixes all six degrees of freedom.
fn l_part() -> Mesh {
    boxes(&[
        ([-40.0, -10.0, -3.0], [40.0, 10.0, 3.0]),
        ([-40.0, -10.0, 3.0], [-34.0, 10.0, 30.0]),
    ])
}

fn assert_near(r: &Refined, truth: &Pose, mm: f64, deg: f64) {
    assert!((r.pose.t - truth.t).norm() < mm, "{r:?}");
    assert!(
        rotation_distance(&r.pose.r, &truth.r).to_degrees() < deg,
        "{r:?}"
    );
}

fn depth_of(mesh: &Mesh, cam: &Camera, poses: &[Pose]) -> Vec<f32> {
    let placed: Vec<Vec<[f64; 3]>> = poses
        .iter()
        .map(|p| placed(mesh, &cam.w2c.compose(p)))
        .collect();
    let inst: Vec<Instance> = placed
        .iter()
        .map(|v| Instance {
            vertices: v,
            faces: &mesh.faces,
        })
        .collect();
    raster::rasterize(&cam.k, &inst, 640, 480, false)
        .unwrap()
        .0
        .depth
}

fn views<'a>(cams: &'a [Camera], depths: &'a [Vec<f32>]) -> Vec<DepthView<'a>> {
    cams.iter()
        .zip(depths)
        .map(|(cam, d)| DepthView {
            cam,
            width: 640,
            height: 480,
            depth: d,
            gray: None,
        })
        .collect()
}

/// Enough iterations to converge on exact depth (the default 4 are tuned for sensor depth).
fn to_convergence() -> DepthRefineParams {
    DepthRefineParams {
        iterations: 30,
        ..DepthRefineParams::depth_only()
    }
}

fn off(p: &Pose) -> Pose {
    let d = axis_angle(&Vector3::new(0.3, -0.5, 0.8).normalize(), 2f64.to_radians());
    Pose::new(d * p.r, p.t + Vector3::new(1.5, -1.0, 0.8))
}

#[test]
fn an_offset_pose_is_pulled_back_onto_exact_depth() {
    let mesh = l_part();
    let truth = synth::pose(0.7, Vector3::new(0.0, 0.0, 0.0));
    let cams = synth::cameras(4, Vector3::zeros());
    let depths: Vec<Vec<f32>> = cams.iter().map(|c| depth_of(&mesh, c, &[truth])).collect();
    let p = to_convergence();
    let r = &refine_depth(&mesh, &views(&cams, &depths), &[off(&truth)], &p).unwrap()[0];
    assert!(r.success, "{r:?}");
    assert_near(r, &truth, 0.02, 0.02);
    assert!(r.pixels > 1000 && r.rmse < 0.05, "{r:?}");
}

#[test]
fn depth_outside_the_band_does_not_pull() {
    // A slab 8 mm behind the part (beyond tau_start) and noise-free part depth: the slab's
    // pixels never enter, so the pose still lands on the truth.
    let mesh = l_part();
    let truth = synth::pose(0.2, Vector3::zeros());
    let cams = synth::cameras(3, Vector3::zeros());
    let depths: Vec<Vec<f32>> = cams
        .iter()
        .map(|c| {
            let mut d = depth_of(&mesh, c, &[truth]);
            let mut k = 0;
            for z in d.iter_mut() {
                k += 1;
                if *z > 0.0 && k % 3 == 0 {
                    *z += 8.0;
                }
            }
            d
        })
        .collect();
    let p = to_convergence();
    let r = &refine_depth(&mesh, &views(&cams, &depths), &[off(&truth)], &p).unwrap()[0];
    assert!(r.success);
    assert_near(r, &truth, 0.05, 0.05);
}

#[test]
fn a_part_lying_on_another_is_refined_on_its_own_pixels() {
    // Two parts, one 12 mm above the other and shifted: where the upper one is seen the
    // measured depth is outside the lower one's band, so neither pulls the other.
    let mesh = l_part();
    let lower = synth::pose(0.4, Vector3::zeros());
    let upper = synth::pose(1.2, Vector3::new(15.0, 5.0, 12.0));
    let cams = synth::cameras(4, Vector3::zeros());
    let depths: Vec<Vec<f32>> = cams
        .iter()
        .map(|c| depth_of(&mesh, c, &[lower, upper]))
        .collect();
    let p = to_convergence();
    let r = refine_depth(&mesh, &views(&cams, &depths), &[off(&lower), upper], &p).unwrap();
    assert!((r[0].pose.t - lower.t).norm() < 0.05, "{:?}", r[0]);
    assert!((r[1].pose.t - upper.t).norm() < 0.02, "{:?}", r[1]);
}

#[test]
fn without_enough_depth_the_pose_is_left_as_it_was() {
    let mesh = l_part();
    let start = synth::pose(0.3, Vector3::zeros());
    let cams = synth::cameras(2, Vector3::zeros());
    let depths = vec![vec![0f32; 640 * 480]; 2];
    let r = &refine_depth(
        &mesh,
        &views(&cams, &depths),
        &[start],
        &DepthRefineParams::depth_only(),
    )
    .unwrap()[0];
    assert!(!r.success);
    assert_eq!(r.pose, start);
}

#[test]
fn a_pose_supported_only_by_the_wide_band_is_kept_when_asked() {
    // Depth noise uniform in +-4 mm: the 5 mm band holds nearly every part pixel, the 2.5 mm
    // band after it only ~60%. With min_pixels at 80% of the first count the second iteration
    // lacks support: by default the start comes back (failed), with keep_last_supported the
    // pose the first iteration reached (already closer to the truth).
    let mesh = l_part();
    let truth = synth::pose(0.7, Vector3::zeros());
    let cams = synth::cameras(4, Vector3::zeros());
    let depths: Vec<Vec<f32>> = cams
        .iter()
        .map(|c| {
            let mut d = depth_of(&mesh, c, &[truth]);
            for (k, z) in d.iter_mut().enumerate() {
                if *z > 0.0 {
                    let u = ((k as u64).wrapping_mul(2_654_435_761) % 8001) as f32 / 1000.0;
                    *z += u - 4.0;
                }
            }
            d
        })
        .collect();
    let start = off(&truth);
    let v = views(&cams, &depths);
    let one = DepthRefineParams {
        iterations: 1,
        min_pixels: 6,
        ..to_convergence()
    };
    let first = &refine_depth(&mesh, &v, &[start], &one).unwrap()[0];
    assert!(first.success, "{first:?}");
    let strict = DepthRefineParams {
        min_pixels: first.pixels * 4 / 5,
        ..to_convergence()
    };
    let gave_up = &refine_depth(&mesh, &v, &[start], &strict).unwrap()[0];
    assert!(!gave_up.success && gave_up.pose == start, "{gave_up:?}");
    let keep = DepthRefineParams {
        keep_last_supported: true,
        ..strict
    };
    let kept = &refine_depth(&mesh, &v, &[start], &keep).unwrap()[0];
    assert!(kept.success && kept.iterations == 2, "{kept:?}");
    assert!(
        kept.pose == first.pose && kept.pixels == first.pixels,
        "{kept:?}"
    );
    let err = |p: &Pose| (p.t - truth.t).norm();
    assert!(err(&kept.pose) < 0.8 * err(&start), "{kept:?}");
}

/// The L part seen by 4 cameras (exact depth) and a start turned 40 deg about its long axis.
fn l_part_turned_40_deg_about_its_long_axis() -> (Mesh, Pose, Vec<Camera>, Vec<Vec<f32>>, Pose) {
    let mesh = l_part();
    assert!(mesh.axes[0].x.abs() > 0.95, "{:?}", mesh.axes);
    let truth = synth::pose(0.7, Vector3::zeros());
    let cams = synth::cameras(4, Vector3::zeros());
    let depths: Vec<Vec<f32>> = cams.iter().map(|c| depth_of(&mesh, c, &[truth])).collect();
    let start = turned(&truth, &mesh.centroid, &mesh.axes[0], 40f64.to_radians());
    (mesh, truth, cams, depths, start)
}

#[test]
fn a_start_turned_about_the_long_axis_is_found_by_the_turn_search() {
    // 40 deg about the L's long axis: too few pixels agree for the refinement (it gives the
    // start back); one of the search's turns lies within 8 deg of the truth and converges.
    let (mesh, truth, cams, depths, start) = l_part_turned_40_deg_about_its_long_axis();
    let v = views(&cams, &depths);
    let p = DepthRefineParams {
        min_pixels: 3000,
        ..to_convergence()
    };
    let plain = &refine_depth(&mesh, &v, &[start], &p).unwrap()[0];
    assert!(!plain.success && plain.pose == start, "{plain:?}");
    let searched = DepthRefineParams {
        search_steps: 3,
        ..p
    };
    let r = &refine_depth(&mesh, &v, &[start, off(&truth)], &searched).unwrap();
    assert!(r[0].success, "{:?}", r[0]);
    assert_near(&r[0], &truth, 0.02, 0.02);
    // A start the refinement already brings home stays home.
    assert_near(&r[1], &truth, 0.02, 0.02);
    let bad = DepthRefineParams {
        search_step_deg: 0.0,
        ..searched
    };
    let e = refine_depth(&mesh, &v, &[start], &bad).unwrap_err();
    assert!(e.to_string().contains("search_step_deg"), "{e}");
}

#[test]
fn a_start_turned_about_an_axis_comes_home_from_the_given_turn_that_undoes_it() {
    // The refinement alone gives the 40 deg start back (too few pixels agree); of the turns given
    // (model frame, about the long axis), the one undoing it converges and is the best supported,
    // while a start already home stays home.
    let (mesh, truth, cams, depths, start) = l_part_turned_40_deg_about_its_long_axis();
    let v = views(&cams, &depths);
    let p = DepthRefineParams {
        min_pixels: 3000,
        search_iterations: 10,
        ..to_convergence()
    };
    let about = |deg: f64| {
        let ra = axis_angle(&mesh.axes[0], deg.to_radians());
        Pose::new(ra, mesh.centroid - ra * mesh.centroid)
    };
    let plain = &refine_depth_turned(&mesh, &v, &[start], &p, &[]).unwrap()[0];
    assert!(!plain.success && plain.pose == start && plain.support.is_none());
    let turns = [about(40.0), about(-40.0)];
    let r = &refine_depth_turned(&mesh, &v, &[start, off(&truth)], &p, &turns).unwrap();
    assert!(r[0].success && r[0].support.is_some(), "{:?}", r[0]);
    assert_near(&r[0], &truth, 0.02, 0.02);
    assert_near(&r[1], &truth, 0.02, 0.02);
    let bad = [Pose::new(Matrix3::identity() * f64::NAN, Vector3::zeros())];
    let e = refine_depth_turned(&mesh, &v, &[start], &p, &bad).unwrap_err();
    assert!(e.to_string().contains("turns[0]"), "{e}");
}

#[test]
fn a_start_slid_along_the_long_axis_is_brought_home_by_the_searchs_shifts() {
    // Slid 14 mm along the L's long axis: its own refinement stalls ~4 mm short (the slab's
    // depth agrees all along it), and no turn about the centroid undoes a slide; a shift of
    // 8 mm lands within the refinement's reach. Turns and shifts together still find the
    // turned start.
    let (mesh, truth, cams, depths, turned_start) = l_part_turned_40_deg_about_its_long_axis();
    let v = views(&cams, &depths);
    let start = shifted(&truth, &mesh.axes[0], 14.0);
    let plain = DepthRefineParams {
        min_pixels: 3000,
        ..to_convergence()
    };
    let own = &refine_depth(&mesh, &v, &[start], &plain).unwrap()[0];
    assert!(
        own.success && (own.pose.t - truth.t).norm() > 1.0,
        "{own:?}"
    );
    let turns = DepthRefineParams {
        search_steps: 3,
        search_refine_each: true,
        search_iterations: 10,
        search_rounds: 3,
        ..plain
    };
    let t = &refine_depth(&mesh, &v, &[start], &turns).unwrap()[0];
    assert!((t.pose.t - truth.t).norm() > 1.0, "{t:?}");
    let both = DepthRefineParams {
        search_shift_mm: vec![4.0, 8.0],
        ..turns.clone()
    };
    let r = &refine_depth(&mesh, &v, &[start, turned_start, off(&truth)], &both).unwrap();
    assert_near(&r[0], &truth, 0.02, 0.02);
    assert_near(&r[1], &truth, 0.02, 0.02);
    assert_near(&r[2], &truth, 0.02, 0.02);
    // Shifts alone (no turns) search too.
    let only = DepthRefineParams {
        search_steps: 0,
        ..both.clone()
    };
    assert_near(
        &refine_depth(&mesh, &v, &[start], &only).unwrap()[0],
        &truth,
        0.02,
        0.02,
    );
    for bad in [0.0, -2.0, f64::NAN] {
        let q = DepthRefineParams {
            search_shift_mm: vec![4.0, bad],
            ..both.clone()
        };
        let e = refine_depth(&mesh, &v, &[start], &q).unwrap_err();
        assert!(e.to_string().contains("search_shift_mm"), "{e}");
    }
}

#[test]
fn more_finalists_never_end_a_round_less_supported_and_the_best_finished_one_wins() {
    // One round, a 1-iteration short schedule (a poor forecast of where a turn ends): the
    // leader alone (1 finalist) against the 6 best after it each refined to the end. The
    // finalists include the leader, so they never end less supported (on this exact depth
    // every start ends as well supported either way: the rule itself is checked below).
    let mesh = l_part();
    let truth = synth::pose(0.7, Vector3::zeros());
    let cams = synth::cameras(2, Vector3::zeros());
    let depths: Vec<Vec<f32>> = cams.iter().map(|c| depth_of(&mesh, c, &[truth])).collect();
    let v = views(&cams, &depths);
    let starts: Vec<Pose> = (0..3)
        .flat_map(|a| [-70.0, -50.0, -35.0, 35.0, 50.0, 70.0].map(|d: f64| (a, d)))
        .map(|(a, deg)| {
            turned(
                &off(&truth),
                &mesh.centroid,
                &mesh.axes[a],
                deg.to_radians(),
            )
        })
        .collect();
    let one = DepthRefineParams {
        min_pixels: 3000,
        search_steps: 4,
        search_step_deg: 6.0,
        search_refine_each: true,
        search_iterations: 1,
        ..to_convergence()
    };
    let six = DepthRefineParams {
        search_finalists: 6,
        ..one.clone()
    };
    let (r1, r6) = (
        refine_depth(&mesh, &v, &starts, &one).unwrap(),
        refine_depth(&mesh, &v, &starts, &six).unwrap(),
    );
    for (a, b) in r1.iter().zip(&r6) {
        let (sa, sb) = (a.support.unwrap_or(f64::MIN), b.support.unwrap_or(f64::MIN));
        assert!(sb >= sa, "{a:?} {b:?}");
    }
    // The rule itself: the short schedule's leader (support 9) falls to 4 when refined to the
    // end, the runner-up (8) rises to 7: one finalist keeps the leader, two the runner-up; the
    // third (5) is not refined on with two.
    let leader = |mm: f64| Refined {
        pose: Pose::new(Matrix3::identity(), Vector3::new(mm, 0.0, 0.0)),
        success: true,
        pixels: 0,
        rmse: 0.0,
        edges: 0,
        iterations: 0,
        support: None,
    };
    let leaders = || vec![(5.0, leader(3.0)), (9.0, leader(1.0)), (8.0, leader(2.0))];
    let finish = |w: Refined, _| {
        let s = [0.0, 4.0, 7.0, 6.0][w.pose.t.x as usize];
        (w, s)
    };
    let x = |k| best_finalist(leaders(), k, finish).map(|(w, s)| (w.pose.t.x, s));
    assert_eq!(x(1), Some((1.0, 4.0)));
    assert_eq!(x(2), Some((2.0, 7.0)));
    assert_eq!(x(3), Some((2.0, 7.0)));
    assert_eq!(best_finalist(Vec::new(), 3, finish).map(|(_, s)| s), None);
    // 1 finalist is the default; 0 names the field.
    assert_eq!(DepthRefineParams::default().search_finalists, 1);
    let e = refine_depth(
        &mesh,
        &v,
        &starts[..1],
        &DepthRefineParams {
            search_finalists: 0,
            ..one
        },
    )
    .unwrap_err();
    assert!(e.to_string().contains("search_finalists"), "{e}");
}

#[test]
fn refining_every_turn_brings_home_a_start_its_own_refinement_cannot_hold() {
    // 40 deg about the long axis with a high pixel floor: the refinement gives the start back;
    // every turn of it is refined for 10 iterations, the best supported runs on and wins.
    let (mesh, truth, cams, depths, start) = l_part_turned_40_deg_about_its_long_axis();
    let v = views(&cams, &depths);
    let plain = DepthRefineParams {
        min_pixels: 3000,
        ..to_convergence()
    };
    assert!(!refine_depth(&mesh, &v, &[start], &plain).unwrap()[0].success);
    let p = DepthRefineParams {
        search_steps: 3,
        search_refine_each: true,
        search_iterations: 10,
        ..plain.clone()
    };
    let near = off(&truth);
    let r = &refine_depth(&mesh, &v, &[start, near], &p).unwrap();
    assert_near(&r[0], &truth, 0.02, 0.02);
    assert!(r[0].support.is_some_and(|s| s > 0.0), "{:?}", r[0]);
    // A start the refinement brings home stays home.
    assert_near(&r[1], &truth, 0.02, 0.02);
    // More rounds only ever keep a better-supported pose.
    let three = DepthRefineParams {
        search_rounds: 3,
        ..p.clone()
    };
    let r3 = &refine_depth(&mesh, &v, &[start], &three).unwrap()[0];
    assert!(r3.support >= r[0].support, "{r3:?}");
    // A margin no turn can beat leaves the start's own refinement; so does the pixel gate
    // (a start whose refinement keeps that many pixels is not searched), which still scores
    // the pose like the search does, so that poses can be compared.
    let own = &refine_depth(&mesh, &v, &[near], &plain).unwrap()[0];
    let mut supports = Vec::new();
    for q in [
        DepthRefineParams {
            search_margin: 1e9,
            ..p.clone()
        },
        DepthRefineParams {
            search_margin_fraction: 1e6,
            ..p.clone()
        },
        DepthRefineParams {
            search_below_pixels: own.pixels,
            ..p.clone()
        },
    ] {
        let kept = &refine_depth(&mesh, &v, &[near], &q).unwrap()[0];
        assert_eq!(kept.pose, own.pose);
        supports.push(kept.support);
    }
    assert!(
        supports[0].is_some() && supports.iter().all(|s| *s == supports[0]),
        "{supports:?}"
    );
    // The search off: no support.
    assert!(own.support.is_none(), "{own:?}");
    // A margin in proportion to the support never blocks a start whose own refinement failed.
    let proportional = DepthRefineParams {
        search_margin_fraction: 1e6,
        ..p.clone()
    };
    let home = &refine_depth(&mesh, &v, &[start], &proportional).unwrap()[0];
    assert_near(home, &truth, 0.02, 0.02);
    for (bad, field) in [
        (
            DepthRefineParams {
                search_margin: -1.0,
                ..p.clone()
            },
            "search_margin",
        ),
        (
            DepthRefineParams {
                search_margin_fraction: f64::NAN,
                ..p
            },
            "search_margin_fraction",
        ),
    ] {
        let e = refine_depth(&mesh, &v, &[start], &bad).unwrap_err();
        assert!(e.to_string().contains(field), "{e}");
    }
}

#[test]
fn bad_parameters_and_inputs_are_errors_naming_the_field() {
    let mesh = l_part();
    let cams = synth::cameras(1, Vector3::zeros());
    let good = vec![vec![0f32; 640 * 480]];
    let start = [synth::pose(0.3, Vector3::zeros())];
    let bad = DepthRefineParams {
        tau_end: 6.0,
        ..DepthRefineParams::depth_only()
    };
    let e = refine_depth(&mesh, &views(&cams, &good), &start, &bad).unwrap_err();
    assert!(e.to_string().contains("tau_end"), "{e}");
    let short = vec![vec![0f32; 10]];
    let e = refine_depth(
        &mesh,
        &views(&cams, &short),
        &start,
        &DepthRefineParams::depth_only(),
    )
    .unwrap_err();
    assert!(e.to_string().contains("views[0].depth"), "{e}");
    let nan = [Pose::new(
        Matrix3::identity(),
        Vector3::new(f64::NAN, 0.0, 0.0),
    )];
    let e = refine_depth(
        &mesh,
        &views(&cams, &good),
        &nan,
        &DepthRefineParams::depth_only(),
    )
    .unwrap_err();
    assert!(e.to_string().contains("poses[0]"), "{e}");
    assert!(Mesh::new(vec![[0.0; 3]; 3], vec![[0, 1, 5]]).is_err());
}

fn grey_view<'a>(cam: &'a Camera, depth: &'a [f32], gray: &'a [f32]) -> DepthView<'a> {
    DepthView {
        cam,
        width: 640,
        height: 480,
        depth,
        gray: Some(gray),
    }
}

/// A 60 x 40 x 4 mm plate 600 mm under a camera looking straight down.
fn plate_under_a_camera() -> (Mesh, Camera) {
    let k = Matrix3::new(600.0, 0.0, 320.0, 0.0, 600.0, 240.0, 0.0, 0.0, 1.0);
    let r_c2w = Matrix3::from_columns(&[Vector3::x(), -Vector3::y(), -Vector3::z()]);
    let c2w = Pose::new(r_c2w, Vector3::new(0.0, 0.0, 600.0));
    let plate = boxes(&[([-30.0, -20.0, -2.0], [30.0, 20.0, 2.0])]);
    (
        plate,
        Camera::new(k, c2w.inverse(), Some((640, 480))).unwrap(),
    )
}

#[test]
fn the_outline_fixes_a_sideways_offset_that_depth_cannot_see() {
    // Seen from straight above, the plate's depth is the same wherever it lies sideways: only
    // the silhouette term can bring it back.
    let (mesh, cam) = plate_under_a_camera();
    let truth = Pose::new(axis_angle(&Vector3::z(), 0.3), Vector3::new(0.0, 0.0, 0.0));
    let depth = depth_of(&mesh, &cam, &[truth]);
    let gray: Vec<f32> = depth
        .iter()
        .map(|&d| if d > 0.0 { 200.0 } else { 50.0 })
        .collect();
    let view = [grey_view(&cam, &depth, &gray)];
    let start = Pose::new(truth.r, Vector3::new(1.2, -0.9, 0.0));
    let depth_only = &refine_depth(&mesh, &view, &[start], &to_convergence()).unwrap()[0];
    assert!((depth_only.pose.t - truth.t).norm() > 1.0, "{depth_only:?}");
    let p = DepthRefineParams {
        edge_weight: 4.0,
        ..to_convergence()
    };
    let r = &refine_depth(&mesh, &view, &[start], &p).unwrap()[0];
    assert!(r.success && r.edges > 150, "{r:?}");
    // (the grey image is the pixel-sampled mask: its stairs along the 17 deg edges cost ~0.1 deg)
    assert_near(r, &truth, 0.1, 0.2);
}

/// A shiny plate on a floor: stereo finds one pixel in 30 of it and all of the floor; the grey
/// image shows the plate. Returns the plate, its view, the truth and the truth turned 20 deg.
fn a_barely_seen_plate_on_a_floor() -> (Mesh, Camera, Vec<f32>, Vec<f32>, Pose, Pose) {
    let (plate, cam) = plate_under_a_camera();
    let floor = boxes(&[([-200.0, -200.0, -12.0], [200.0, 200.0, -2.0])]);
    let truth = Pose::new(axis_angle(&Vector3::z(), 0.3), Vector3::zeros());
    let on_plate = depth_of(&plate, &cam, &[truth]);
    let under = depth_of(&floor, &cam, &[truth]);
    let depth: Vec<f32> = (0..on_plate.len())
        .map(|i| match on_plate[i] > 0.0 {
            true if i % 30 == 0 => on_plate[i],
            true => 0.0,
            false => under[i],
        })
        .collect();
    let gray: Vec<f32> = on_plate
        .iter()
        .map(|&d| if d > 0.0 { 200.0 } else { 50.0 })
        .collect();
    let turn = Pose::new(axis_angle(&Vector3::z(), 0.3 + 20f64.to_radians()), truth.t);
    (plate, cam, depth, gray, truth, turn)
}

#[test]
fn the_outline_tells_a_barely_seen_plate_from_a_turn_onto_the_floor() {
    // Turned 20 deg, the plate covers floor that agrees within the wide band, so depth alone
    // prefers the turn; the outline (the plate's edges in the grey image) prefers the truth.
    let (plate, cam, depth, gray, truth, turn) = a_barely_seen_plate_on_a_floor();
    let p = DepthRefineParams {
        edge_weight: 4.0,
        ..DepthRefineParams::depth_only()
    };
    let view = [grey_view(&cam, &depth, &gray)];
    let grads = [Some(Gradient::new(&gray, 640, 480, p.edge_sigma_px))];
    let score = |pose: &Pose, g: &[Option<Gradient>]| support(&plate, &view, g, pose, 5.0, &p);
    assert!(score(&turn, &[None]) > score(&truth, &[None]) + 100.0);
    assert!(score(&truth, &grads) > score(&turn, &grads) + 100.0);
}

/// A 40 x 40 x 20 mm block 600 mm from a camera tilted 40 deg about x, so that its top and
/// one side show, and a grey image shaded per face (`top`, `side`; the floor 50).
fn an_oblique_block(top: f32, side: f32) -> (Mesh, Camera, Vec<f32>, Vec<f32>) {
    let k = Matrix3::new(600.0, 0.0, 320.0, 0.0, 600.0, 240.0, 0.0, 0.0, 1.0);
    let down = Matrix3::from_columns(&[Vector3::x(), -Vector3::y(), -Vector3::z()]);
    let r_c2w = axis_angle(&Vector3::x(), 40f64.to_radians()) * down;
    let c2w = Pose::new(r_c2w, r_c2w * Vector3::new(0.0, 0.0, -600.0));
    let cam = Camera::new(k, c2w.inverse(), Some((640, 480))).unwrap();
    let block = boxes(&[([-20.0, -20.0, -10.0], [20.0, 20.0, 10.0])]);
    let pose = Pose::new(Matrix3::identity(), Vector3::zeros());
    let v = placed(&block, &cam.w2c.compose(&pose));
    let inst = Instance {
        vertices: &v,
        faces: &block.faces,
    };
    let r = raster::rasterize_faces(&cam.k, &inst, 640, 480);
    let depth = r
        .depth
        .iter()
        .map(|&d| if d > 0.0 { d } else { 0.0 })
        .collect();
    let gray = r
        .index
        .iter()
        .map(|&f| match f {
            f if f < 0 => 50.0,
            // (the helper's boxes wind inwards: the top's normal points down)
            f if block.normals[f as usize].z.abs() > 0.5 => top,
            _ => side,
        })
        .collect();
    (block, cam, depth, gray)
}

#[test]
fn creases_count_in_the_searchs_score_plus_on_an_image_edge_and_minus_on_none() {
    let base = DepthRefineParams {
        edge_weight: 4.0,
        ..DepthRefineParams::depth_only()
    };
    let with = |w: f64| DepthRefineParams {
        search_crease_weight: w,
        ..base.clone()
    };
    let truth = Pose::new(Matrix3::identity(), Vector3::zeros());
    let score = |top: f32, side: f32, w: f64| {
        let (block, cam, depth, gray) = an_oblique_block(top, side);
        let view = [grey_view(&cam, &depth, &gray)];
        let grads = [Some(Gradient::new(&gray, 640, 480, base.edge_sigma_px))];
        support(&block, &view, &grads, &truth, 2.0, &with(w))
    };
    // The top-to-side crease is ~40 px long: shaded apart, it adds; shaded alike, it costs;
    // twice the weight, twice as much either way.
    let gain = score(200.0, 100.0, 1.0) - score(200.0, 100.0, 0.0);
    assert!(gain > 4.0 * 30.0, "{gain}");
    assert!((score(200.0, 100.0, 2.0) - score(200.0, 100.0, 0.0) - 2.0 * gain).abs() < 1e-6);
    let cost = score(200.0, 200.0, 0.0) - score(200.0, 200.0, 1.0);
    assert!(cost > 4.0 * 30.0, "{cost}");
    // Cleared by more than the block's half-width from the outline, no crease is left.
    let (block, cam, depth, gray) = an_oblique_block(200.0, 100.0);
    let view = [grey_view(&cam, &depth, &gray)];
    let grads = [Some(Gradient::new(&gray, 640, 480, base.edge_sigma_px))];
    let cleared = DepthRefineParams {
        crease_clear_px: 40.0,
        ..with(1.0)
    };
    assert_eq!(
        support(&block, &view, &grads, &truth, 2.0, &cleared),
        support(&block, &view, &grads, &truth, 2.0, &with(0.0))
    );
    // The refinement does not read it; bad values are errors naming the field.
    let (block, cam, depth, gray) = an_oblique_block(200.0, 100.0);
    let view = [grey_view(&cam, &depth, &gray)];
    let start = Pose::new(
        axis_angle(&Vector3::z(), 0.02),
        Vector3::new(0.8, -0.6, 0.5),
    );
    let a = &refine_depth(&block, &view, &[start], &with(0.0)).unwrap()[0];
    let b = &refine_depth(&block, &view, &[start], &with(3.0)).unwrap()[0];
    assert_eq!((a.pose.r, a.pose.t), (b.pose.r, b.pose.t));
    for bad in [-1.0, f64::NAN] {
        let e = refine_depth(&block, &view, &[start], &with(bad)).unwrap_err();
        assert!(e.to_string().contains("search_crease_weight"), "{e}");
    }
    for bad in [0.0, 180.0, f64::NAN] {
        let q = DepthRefineParams {
            search_crease_deg: bad,
            ..base.clone()
        };
        let e = refine_depth(&block, &view, &[start], &q).unwrap_err();
        assert!(e.to_string().contains("search_crease_deg"), "{e}");
    }
}

#[test]
fn the_refinements_crease_pull_brings_an_offset_block_home() {
    // Depth only on the top face (the sides shiny), its outline and crease edges in the image:
    // with the creases pulled as well the offset start ends nearer the truth.
    let (block, cam, full, gray) = an_oblique_block(200.0, 100.0);
    let depth: Vec<f32> = full
        .iter()
        .zip(&gray)
        .map(|(&d, &g)| if g == 200.0 { d } else { 0.0 })
        .collect();
    let view = [grey_view(&cam, &depth, &gray)];
    let truth = Pose::new(Matrix3::identity(), Vector3::zeros());
    let start = Pose::new(
        axis_angle(&Vector3::z(), 0.02),
        Vector3::new(0.8, -0.6, 0.5),
    );
    let off = |crease_weight: f64| {
        let p = DepthRefineParams {
            edge_weight: 4.0,
            crease_weight,
            ..to_convergence()
        };
        let r = refine_depth(&block, &view, &[start], &p).unwrap().remove(0);
        assert!(r.success, "{crease_weight}: {r:?}");
        // (the grey image is the pixel-sampled mask: its stairs cost a few tenths of a degree)
        assert_near(&r, &truth, 0.3, 0.4);
        (r.pose.t - truth.t).norm()
    };
    // The outline alone leaves the block ~0.25 mm off along the crease's normal.
    let (alone, pulled) = (off(0.0), off(4.0));
    assert!(pulled < 0.08 && pulled < alone / 3.0, "{alone} {pulled}");
    // Per crease pixel at a reference focal length: a view at half the reference pulls half.
    let refined = |crease_weight: f64, crease_focal_px: Option<f64>| {
        let p = DepthRefineParams {
            edge_weight: 4.0,
            crease_weight,
            crease_focal_px,
            ..to_convergence()
        };
        let r = refine_depth(&block, &view, &[start], &p).unwrap().remove(0);
        (r.pose.r, r.pose.t)
    };
    let fx = cam.k[(0, 0)];
    assert_eq!(refined(4.0, Some(2.0 * fx)), refined(2.0, None));
    assert_eq!(refined(4.0, Some(fx)), refined(4.0, None));
    for bad in [0.0, f64::NAN] {
        let q = DepthRefineParams {
            crease_focal_px: Some(bad),
            ..to_convergence()
        };
        let e = refine_depth(&block, &view, &[start], &q).unwrap_err();
        assert!(e.to_string().contains("crease_focal_px"), "{e}");
    }
    let bad = DepthRefineParams {
        crease_weight: -1.0,
        ..to_convergence()
    };
    let e = refine_depth(&block, &view, &[start], &bad).unwrap_err();
    assert!(e.to_string().contains("crease_weight"), "{e}");
}

#[test]
fn the_searchs_outline_weight_sets_what_the_outline_counts_in_its_score_alone() {
    let (plate, cam, depth, gray, truth, turn) = a_barely_seen_plate_on_a_floor();
    let view = [grey_view(&cam, &depth, &gray)];
    let base = DepthRefineParams {
        edge_weight: 4.0,
        ..DepthRefineParams::depth_only()
    };
    let grads = [Some(Gradient::new(&gray, 640, 480, base.edge_sigma_px))];
    let with = |w: Option<f64>| DepthRefineParams {
        search_outline_weight: w,
        ..base.clone()
    };
    let score = |pose: &Pose, w| support(&plate, &view, &grads, pose, 5.0, &with(w));
    // None: the refinement's own edge_weight.
    assert_eq!(score(&truth, None), score(&truth, Some(4.0)));
    // 0: depth alone, which prefers the turn, though the refinement still pulls the outline.
    assert!(score(&turn, Some(0.0)) > score(&truth, Some(0.0)) + 100.0);
    // Heavier: the truth's lead grows with the weight.
    let lead = |w| score(&truth, Some(w)) - score(&turn, Some(w));
    assert!(
        lead(16.0) > lead(4.0) + 100.0,
        "{} {}",
        lead(16.0),
        lead(4.0)
    );
    // The refinement itself does not read the search's weight.
    let start = Pose::new(truth.r, Vector3::new(1.2, -0.9, 0.0));
    let a = &refine_depth(&plate, &view, &[start], &with(None)).unwrap()[0];
    let b = &refine_depth(&plate, &view, &[start], &with(Some(16.0))).unwrap()[0];
    assert_eq!((a.pose.r, a.pose.t), (b.pose.r, b.pose.t));
    for bad in [-1.0, f64::NAN, f64::INFINITY] {
        let e = refine_depth(&plate, &view, &[start], &with(Some(bad))).unwrap_err();
        assert!(e.to_string().contains("search_outline_weight"), "{e}");
    }
    // Per contour pixel at a reference focal length: a view at twice the reference counts
    // the outline twice, one at the reference as the plain weight.
    let fx = cam.k[(0, 0)];
    let at = |f: f64, w| {
        let q = DepthRefineParams {
            search_outline_focal_px: Some(f),
            ..with(Some(w))
        };
        support(&plate, &view, &grads, &truth, 5.0, &q)
    };
    assert_eq!(at(fx, 4.0), score(&truth, Some(4.0)));
    assert!((at(fx / 2.0, 4.0) - score(&truth, Some(8.0))).abs() < 1e-9);
    for bad in [0.0, -500.0, f64::NAN] {
        let q = DepthRefineParams {
            search_outline_focal_px: Some(bad),
            ..base.clone()
        };
        let e = refine_depth(&plate, &view, &[start], &q).unwrap_err();
        assert!(e.to_string().contains("search_outline_focal_px"), "{e}");
    }
}

#[test]
fn a_grey_image_of_the_wrong_size_is_an_error_naming_it() {
    let (mesh, cam) = plate_under_a_camera();
    let depth = vec![0f32; 640 * 480];
    let gray = vec![0f32; 100];
    let view = [grey_view(&cam, &depth, &gray)];
    let start = [Pose::new(Matrix3::identity(), Vector3::zeros())];
    let e = refine_depth(&mesh, &view, &start, &DepthRefineParams::depth_only()).unwrap_err();
    assert!(e.to_string().contains("views[0].gray"), "{e}");
    let bad = DepthRefineParams {
        edge_weight: -1.0,
        ..DepthRefineParams::depth_only()
    };
    let e = refine_depth(&mesh, &view[..0], &start, &bad).unwrap_err();
    assert!(e.to_string().contains("edge_weight"), "{e}");
}
