//! The turn search: a start turned about, and shifted along, the model's principal axes, each
//! candidate scored by how well the views support it, the best refined and kept where it wins.

use super::accumulate::{accumulate, Normal};
use super::mesh::Mesh;
use super::solve::refine_one;
use super::{DepthRefineParams, DepthView, Refined};
use crate::geom::edges::Gradient;
use crate::geom::transform::{axis_angle, Pose};
use nalgebra::Vector3;

/// How well the views support the model rendered at `pose` (the turn search's score): depth pixels
/// within `tau` less pixels where the sensor sees past the part and, with the silhouette term,
/// `search_outline_weight` (or `edge_weight`) x (visible contour pixels on an image edge less those
/// on none), that weight scaled by each view's focal length over `search_outline_focal_px` where
/// set. Pixels a nearer surface hides say nothing. (Depth alone cannot tell a barely-seen part's
/// pose from a turn that covers its neighbours: the neighbours' depth agrees, their outline does
/// not.)
pub(super) fn support(
    mesh: &Mesh,
    views: &[DepthView],
    grads: &[Option<Gradient>],
    pose: &Pose,
    tau: f64,
    p: &DepthRefineParams,
) -> f64 {
    let w = p.search_outline_weight.unwrap_or(p.edge_weight);
    views
        .iter()
        .zip(grads)
        .map(|(view, grad)| {
            let mut acc = Normal {
                want_creases: p.search_crease_weight > 0.0,
                ..Normal::default()
            };
            accumulate(mesh, view, grad.as_ref(), pose, tau, p, &mut acc);
            let outline = 2.0 * acc.edges as f64 - acc.contour as f64
                + p.search_crease_weight * (2.0 * acc.crease_edges as f64 - acc.creases as f64);
            // A contour pixel places the outline to ~1/fx of the distance, a depth pixel does not
            // sharpen with the focal length.
            let scale = p
                .search_outline_focal_px
                .map_or(1.0, |f| 0.5 * (view.cam.k[(0, 0)] + view.cam.k[(1, 1)]) / f);
            acc.pixels as f64 - acc.behind as f64 + w * scale * outline
        })
        .sum()
}

/// `pose` turned by `angle` (rad) about the model's `axis` through its centroid.
pub(super) fn turned(
    pose: &Pose,
    centroid: &Vector3<f64>,
    axis: &Vector3<f64>,
    angle: f64,
) -> Pose {
    let ra = axis_angle(axis, angle);
    Pose::new(pose.r * ra, pose.t + pose.r * (centroid - ra * centroid))
}

/// `pose` moved by `d` mm along the model's `axis`.
pub(super) fn shifted(pose: &Pose, axis: &Vector3<f64>, d: f64) -> Pose {
    Pose::new(pose.r, pose.t + pose.r * (axis * d))
}

/// A search round's winner among the turns that beat its bar after the short schedule (`leaders`:
/// support and refined pose, in candidate order): the `k` best supported each `finish` (support
/// and pose after the full schedule), and the best supported after it wins; among equals the
/// earlier. None when there are no leaders.
pub(super) fn best_finalist(
    mut leaders: Vec<(f64, Refined)>,
    k: usize,
    finish: impl Fn(Refined, f64) -> (Refined, f64),
) -> Option<(Refined, f64)> {
    // Stable: among equal supports the earlier candidate stays ahead.
    leaders.sort_by(|a, b| b.0.total_cmp(&a.0));
    let mut top: Option<(Refined, f64)> = None;
    for (s, w) in leaders.into_iter().take(k.max(1)) {
        let f = finish(w, s);
        if top.as_ref().is_none_or(|t| f.1 > t.1) {
            top = Some(f);
        }
    }
    top
}

/// `refine_searched` from the start and from the start composed with each of `turns`: each turn
/// on the short schedule (`search_iterations`), the one best supported after it on the full one;
/// the result best supported within `tau_end` wins, the start's own on ties (no turns:
/// `refine_searched` alone).
pub(super) fn refine_turned(
    mesh: &Mesh,
    views: &[DepthView],
    grads: &[Option<Gradient>],
    start: &Pose,
    p: &DepthRefineParams,
    turns: &[Pose],
) -> Refined {
    let base = refine_searched(mesh, views, grads, start, p);
    if turns.is_empty() {
        return base;
    }
    let score = |r: &Refined| {
        r.success
            .then(|| support(mesh, views, grads, &r.pose, p.tau_end, p))
    };
    let short = short_schedule(p);
    let leader = turns
        .iter()
        .map(|tw| refine_one(mesh, views, grads, &start.compose(tw), &short))
        .filter_map(|r| score(&r).map(|s| (s, r)))
        .fold(None, |best: Option<(f64, Refined)>, (s, r)| match best {
            Some((b, _)) if b >= s => best,
            _ => Some((s, r)),
        });
    // With the search off nothing was scored: the start's own is scored the same way.
    let base_support = base.support.or_else(|| score(&base));
    let Some((_, lead)) = leader else {
        return Refined {
            support: base_support,
            ..base
        };
    };
    let done = refine_searched(mesh, views, grads, &lead.pose, p);
    let done_support = done.support.or_else(|| score(&done));
    match (done_support, base_support) {
        (Some(a), b) if b.is_none_or(|b| a > b) => Refined {
            support: Some(a),
            ..done
        },
        _ => Refined {
            support: base_support,
            ..base
        },
    }
}

/// `refine_one` from the start and, with the turn search on, from its best-supported turn (or
/// shift).
// (a thin part's keypoints lie near its long axis, so a fused pose can be turned tens of degrees
// about it and still count as correct; from there few pixels agree and the refinement gives up)
pub(super) fn refine_searched(
    mesh: &Mesh,
    views: &[DepthView],
    grads: &[Option<Gradient>],
    start: &Pose,
    p: &DepthRefineParams,
) -> Refined {
    let base = refine_one(mesh, views, grads, start, p);
    if p.search_steps == 0 && p.search_shift_mm.is_empty() {
        return base;
    }
    let well_seen =
        p.search_below_pixels > 0 && base.success && base.pixels >= p.search_below_pixels;
    if well_seen {
        // Not searched, but scored like the searched ones, so that poses can be compared.
        let s = support(mesh, views, grads, &base.pose, p.tau_end, p);
        return Refined {
            support: Some(s),
            ..base
        };
    }
    let search = Search {
        mesh,
        views,
        grads,
        p,
    };
    if p.search_refine_each {
        return search.refine_each(base, start);
    }
    search.best_turn(base, start)
}

/// What every candidate of one start's search is refined and scored against.
struct Search<'a> {
    mesh: &'a Mesh,
    views: &'a [DepthView<'a>],
    grads: &'a [Option<Gradient>],
    p: &'a DepthRefineParams,
}

impl Search<'_> {
    /// Each round's candidates: the pose turned about, and shifted along, each principal axis.
    fn neighbours(&self, from: Pose) -> impl Iterator<Item = Pose> + '_ {
        let (mesh, p) = (self.mesh, self.p);
        let step = p.search_step_deg.to_radians();
        mesh.axes.iter().flat_map(move |axis| {
            let turns = (1..=p.search_steps).flat_map(move |k| {
                [-1.0, 1.0].map(|sign| turned(&from, &mesh.centroid, axis, sign * k as f64 * step))
            });
            let shifts = p
                .search_shift_mm
                .iter()
                .flat_map(move |&d| [-1.0, 1.0].map(|sign| shifted(&from, axis, sign * d)));
            turns.chain(shifts)
        })
    }

    /// A refined pose's support within `tau_end`.
    fn end(&self, r: &Refined) -> f64 {
        support(
            self.mesh,
            self.views,
            self.grads,
            &r.pose,
            self.p.tau_end,
            self.p,
        )
    }

    fn refine(&self, start: &Pose, p: &DepthRefineParams) -> Refined {
        refine_one(self.mesh, self.views, self.grads, start, p)
    }

    /// `search_refine_each`: every candidate refined, rounds about the winner while one wins.
    fn refine_each(&self, base: Refined, start: &Pose) -> Refined {
        let p = self.p;
        let short = short_schedule(p);
        let mut best_support = if base.success {
            self.end(&base)
        } else {
            f64::MIN
        };
        let mut best = base;
        let mut from = *start;
        for _ in 0..p.search_rounds.max(1) {
            let bar = if best_support == f64::MIN {
                f64::MIN // the start's own refinement failed: any supported turn wins
            } else {
                best_support + p.search_margin + p.search_margin_fraction * best_support.abs()
            };
            let Some((done, done_support)) = self.round(from, bar, &short) else {
                break;
            };
            if done_support <= best_support {
                break;
            }
            best_support = done_support;
            from = done.pose;
            best = done;
        }
        let support = best.success.then_some(best_support);
        Refined { support, ..best }
    }

    /// One round about `from`: the candidates refined on the short schedule that beat `bar`, and
    /// the winner among them (with its support); None when none beats it.
    fn round(&self, from: Pose, bar: f64, short: &DepthRefineParams) -> Option<(Refined, f64)> {
        let p = self.p;
        let leaders: Vec<(f64, Refined)> = self
            .neighbours(from)
            .filter_map(|h| {
                let r = self.refine(&h, short);
                r.success
                    .then(|| (self.end(&r), r))
                    .filter(|(s, _)| *s > bar)
            })
            .collect();
        if leaders.is_empty() {
            return None;
        }
        // The leaders of a shortened schedule run the full one; otherwise the leader's score stands.
        if short.iterations < p.iterations {
            best_finalist(leaders, p.search_finalists, |w, _| {
                let d = self.refine(&w.pose, p);
                let s = if d.success { self.end(&d) } else { f64::MIN };
                (d, s)
            })
        } else {
            best_finalist(leaders, 1, |w, s| (w, s))
        }
    }

    /// Without `search_refine_each`: the candidate best supported within `tau_start`, if better
    /// than the start, is refined, and the better supported of the two refinements is kept.
    fn best_turn(&self, base: Refined, start: &Pose) -> Refined {
        let (mesh, views, grads, p) = (self.mesh, self.views, self.grads, self.p);
        let (mut best, mut best_support) =
            (None, support(mesh, views, grads, start, p.tau_start, p));
        for h in self.neighbours(*start) {
            let s = support(mesh, views, grads, &h, p.tau_start, p);
            if s > best_support {
                (best, best_support) = (Some(h), s);
            }
        }
        let scored = |r: Refined| Refined {
            support: r.success.then(|| self.end(&r)),
            ..r
        };
        let Some(h) = best else { return scored(base) };
        let (alt, base) = (scored(self.refine(&h, p)), scored(base));
        match (alt.support, base.support) {
            (Some(a), b) if b.is_none_or(|b| a > b) => alt,
            _ => base,
        }
    }
}

/// The schedule each candidate is refined on before the scores are compared (`search_iterations`).
fn short_schedule(p: &DepthRefineParams) -> DepthRefineParams {
    DepthRefineParams {
        iterations: if p.search_iterations == 0 {
            p.iterations
        } else {
            p.search_iterations.min(p.iterations)
        },
        ..p.clone()
    }
}
