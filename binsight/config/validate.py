"""Config of `binsight validate` (`validate:` in the YAML presets) and of `binsight demo` (`demo:`)."""

from __future__ import annotations

import itertools
from typing import Literal

from pydantic import Field, model_validator

from binsight.config.base import Section


class FusionConfig(Section):
    """Parameters handed to rust_core.estimate_poses (see rust_core.pyi for their meaning)."""

    assoc_radius_mm: float = Field(10.0, gt=0, le=500)
    # 1000 rather than 300: +4 points of correct detections on a held-out set of 3 default-preset scenes
    # (bench model, session 2); RANSAC stays a small part of the per-object time.
    ransac_iterations: int = Field(1000, ge=1, le=100_000)
    top_k: int = Field(5, ge=1, le=50)
    seed: int = Field(0, ge=0)
    views: Literal["detected", "all"] = "detected"
    cloud_keep_fraction: float = Field(0.7, gt=0, le=1)
    icp_max_corr_dist_mm: float = Field(10.0, gt=0, le=200)
    icp_max_points: int = Field(1000, ge=0)
    # ICP iterates on this many of them until its correspondence distance settles, then on all (0 = all).
    icp_coarse_points: int = Field(250, ge=0)
    # ICP also starts from each hypothesis turned by the part's near-symmetries: 180° turns whose
    # surface stays within this fraction of the diameter (binsight/cad/twins.py; 0.1: the tolerance of a
    # correct pose); 0 = off.
    twin_max_fraction: float = Field(0.1, ge=0, le=1)
    w_kp: float = Field(1.0, ge=0)
    w_rmse: float = Field(1.0, ge=0)
    w_outlier: float = Field(2.0, ge=0)
    # Voting pixels kept per detection (a deterministic subset): the cost is linear in votes.
    max_pixels_per_detection: int = Field(300, ge=10, le=100_000)


class OracleConfig(Section):
    """Ground-truth heatmaps, votes and masks: the upper bound of the geometry."""

    crop_size: int = Field(64, ge=16, le=256)
    crop_pad: float = Field(0.15, ge=0, le=1)
    heatmap_sigma_cells: float = Field(1.5, gt=0.1, le=20)
    min_visib_fract: float = Field(0.1, ge=0, le=1)  # an instance the detector could see
    min_px_visib: int = Field(30, ge=1)


class RecropConfig(Section):
    """Ours' second pass (binsight/pose/recrop.py): crops around each estimate's visible projection in the
    views its group has no detection in, fused again with the group; then duplicates are dropped.
    Chosen on 6 held-out test scenes (seed 1000, bench preset, session-6 network; 84 objects): first
    pass 90.5% correct, AP 0.73; with this pass 95.2%, AP 0.89 (a prototype without duplicate
    suppression: AP 0.57)."""

    enabled: bool = True
    # Of the front-facing surface samples, the share that must be in the image and not behind the
    # measured depth for a view to get a re-crop.
    min_visible_fraction: float = Field(0.3, ge=0, le=1)
    occlusion_tol_fraction: float = Field(0.1, gt=0, le=1)  # of the diameter: depth slack of "not behind"
    surface_points: int = Field(3000, ge=100, le=100_000)
    # Estimates closer than this (of the diameter) are one object: the most confident stays; 0 = keep all.
    duplicate_radius_fraction: float = Field(0.1, ge=0, le=1)


class DepthRefineConfig(Section):
    """The last step of every method (rust_core.refine_depth): each pose polished against the sensor
    depth of the views the method uses, along the camera rays. Chosen on the 6 tuning scenes (seed
    1000, bench preset, session-8 network, 80 correct objects; session 9): mean error of the correct
    detections 1.68 mm / 4.31 deg -> 1.17 / 3.05 (median 1.38 / 3.10 -> 0.65 / 1.51), none lost;
    6 or 10 iterations or a 0.5 Tukey scale end no better on average, and some lose a detection.
    The silhouette term and 10 iterations (session 10) were chosen from the true pose and from
    2 mm / 3 deg off it on 6 training scenes of the bench preset (93 objects): depth only, 4
    iterations 0.52 mm / 1.23 deg and 1.09 / 1.92 from the offsets; with edges, 10 iterations 0.25 /
    0.72 and 0.60 / 1.43 (median 0.27 / 0.86); edge_weight 2 or 8 within 0.03 mm of 4.
    40 iterations and min_pixels 100 (session 15, the tuning scenes, session-14 network, ours' and the
    oracle's refinements replayed offline): ours 0.64 mm / 1.88 deg -> 0.48 / 1.35, the same 80 of 84
    correct. The refinement rarely meets its step tolerance: it crawls, and the parts the stereo barely
    sees (a few hundred pixels within the band) are carried by their outline once they are refined at
    all. At shrink 0.8: 20 iterations 0.53 / 1.48, 30 0.49 / 1.36, 60 0.48 / 1.27; min_pixels 6 or 300
    the same as 100; edge_weight 2 or 8 0.53; 0 (depth only) loses two. Shrink 0.8 instead of 0.5 was
    0.002 mm better there (0.013 on both tuning sets) but drifted the oracle on the synthetic test
    scenes from 0.14 to 0.47 mm over 40 iterations (tests/test_validate_depth.py,
    test_the_silhouette_term_keeps_the_oracle_within_its_own_error)."""

    enabled: bool = True
    iterations: int = Field(40, ge=1, le=200)
    tau_start_mm: float = Field(5.0, gt=0, le=100)
    tau_end_mm: float = Field(2.0, gt=0, le=100)
    shrink: float = Field(0.5, gt=0, le=1)
    kernel_scale: float = Field(1.0, gt=0, le=10)
    # Fewer pixels within the band over all views: the pose stays as the method left it (a part seen
    # edge-on, or whose depth is mostly missing, is not pulled by a few dozen pixels; a few hundred
    # with the outline's pull do: 1000 left those parts where fusion put them, 2-4 mm off).
    min_pixels: int = Field(100, ge=6)
    # When the narrowed band holds fewer than min_pixels after a wider band has already moved the
    # pose, end at that last supported pose rather than give the method's pose back. Off: on the 6
    # tuning scenes (seed 1000, session-12 network, session 13) ours 97.6% either way, 1.02 mm /
    # 2.62 deg -> 1.01 / 2.60, pose fusion 1.43 -> 1.38 mm, the oracle 0.37 -> 0.40 mm: no clear gain.
    keep_last_supported: bool = False
    # The turn search: the method's pose also turned about each of the part's principal axes (through
    # its centroid) by k x search_step_deg, k = +-1..search_steps. A thin part's keypoints lie near its
    # long axis: a fused pose turned 10-30 deg about it can still count as correct or just miss, and
    # from there the refinement gives up or crawls. Scored by support: depth pixels within the band
    # less those where the sensor sees past the part, plus edge_weight x the outline's agreement
    # (contour pixels on an image edge less those on none). Session 15 refined only the turn best
    # supported before refinement (search_refine_each off): on the 12 tuning scenes (seed 1000 + 3000)
    # 163 of 167 objects instead of 161, but ours' mean 0.41 -> 0.47 mm, the two it added 6-10 mm off.
    # Session 16 refines every turn (search_refine_each, below): 163 of 167 and ours' mean 0.424 ->
    # 0.377 mm / 1.23 -> 1.01 deg (shrink 0.5), the two added 0.8 and 1.1 mm off; the oracle kept all
    # 167 (0.349 -> 0.382 mm). Margins of 300 / 500 / 1000 support: 0.393 / 0.397 / 0.409 mm (at 300
    # the oracle stays at 0.340 mm: the margin for who would rather never move a near-exact pose).
    search_steps: int = Field(3, ge=0, le=20)
    search_step_deg: float = Field(8.0, gt=0, le=90)
    # The search's shifts (session 32): the method's pose also moved along each principal axis by
    # +-d mm for each d listed, beside the turns (a part on its edge slides along its long axis as
    # easily as it turns about it). Empty = turns only. [2, 4] on tuning seed 1000 (bracket_84, 84
    # objects, rule written first): all 84 either way, but ours 0.59 -> 0.69 mm, 1.37 -> 1.57 deg
    # and the oracle 0.38 -> 0.40 mm: two parts on edge pushed from 0.16 / 0.55 to 6.6 / 2.8 mm by a
    # better-supported wrong shift (their depth is the specular, biased kind), none brought home.
    search_shift_mm: list[float] = Field(default_factory=list, max_length=10)
    # Refine every turn (not only the best supported before refinement) and keep the refined pose
    # best supported in the tau_end band, if it beats the start's own refinement by search_margin;
    # while a turn wins, search again about the winner, up to search_rounds. Each turn runs
    # search_iterations first (0 = all), the winner the full schedule (all 40 for every turn, one
    # round: 0.424 mm, a turn refined to the end outscoring the truth by a few hundred). Only where
    # the start's own refinement ends with fewer than search_below_pixels agreeing pixels (0 =
    # everywhere): the parts the stereo barely sees, whose outline must carry them (18 turns of 10
    # iterations a round, each).
    search_refine_each: bool = True
    search_below_pixels: int = Field(5000, ge=0)
    search_rounds: int = Field(3, ge=1, le=10)
    search_margin: float = Field(0.0, ge=0, le=1e7)
    # ... and by this fraction of the best support so far (the score's error grows with its pixels).
    search_margin_fraction: float = Field(0.0, ge=0, le=10)
    search_iterations: int = Field(10, ge=0, le=200)
    # The outline's weight in the search's score only (the refinement keeps edge_weight); None =
    # edge_weight. On a part on its edge the shiny, biased depth can agree with a wrong pose over more
    # pixels than with the true one, whose outline agrees better. Per contour pixel at
    # search_outline_focal_px and scaled with each view's focal length (None: not scaled), since a
    # contour pixel places the outline to ~1/fx, a depth pixel does not sharpen with it. Session 33
    # (bracket_84, the 12 tuning scenes at fx 1083, rule written first: out/s33/RULE.txt, quoted in
    # README): unscaled 16 gave ours 0.590 / 1.37 deg -> 0.456 / 1.31 on seed 1000 (on edge 1.30 ->
    # 0.79 mm) and 0.321 / 0.94 -> 0.327 / 0.97 on seed 3000, the same 164 of 167, pooled 0.459 ->
    # 0.393 mm, the oracle 0.380 -> 0.380 and 0.383 -> 0.305; 8 pooled 0.435 (oracle 0.380 / 0.299).
    # But unscaled 16 moved the oracle's exact pose of a part 0.26 -> 1.21 mm on make test's 320x256
    # synthetic scenes (fx 541.5; 8 there: unchanged), while at 640x512 (fx 1083) the same scenes
    # take 16, 32 or 64 with the search everywhere within 0.02 mm: the outline's worth per pixel goes
    # with the focal length. So 16 at 1083: the tuning figures of 16, and 8 on the small scenes. On
    # the test sets (with baselines) ours did not gain: benchmark 0.38 / 1.14 either way, seed 2000
    # 0.58 / 1.95 -> 0.57 / 1.96 (README, session 33).
    search_outline_weight: float | None = Field(16.0, ge=0, le=1000)
    search_outline_focal_px: float | None = Field(1083.0, gt=0, le=1e5)
    # The search's finalists: this many turns best supported after the search_iterations each run
    # the full schedule, and the best supported at the end wins the round (1 = the short schedule's
    # leader alone). A turn a few degrees off can lead after 10 iterations and crawl off as the band
    # narrows while the one behind it comes home. Session 34 (bracket_84, the 12 tuning scenes, rule
    # written first: out/s34/RULE.txt, quoted in README), ours pooled 0.393 mm / 1.14 deg, 164 of
    # 167: 3 finalists 0.413 (the regression a duplicate, below); 4-degree steps (6 x 4) with 3
    # finalists and the merge below 0.382 / 1.10, none lost or worse, at 1.6x ours' time: short of
    # the rule's 0.02 mm, so not taken (20 short iterations: 0.401; 4-degree steps alone: 0.403).
    search_finalists: int = Field(1, ge=1, le=50)
    # Creases (session 35): pixel pairs of the rendered part on faces turned apart by more than
    # search_crease_deg (and more than crease_clear_px from the outline). The search's score counts
    # them at search_crease_weight x the outline's weight, +1 on an image edge and -1 on none like
    # a contour pixel, and the refinement pulls them onto the nearest image edge at crease_weight x
    # edge_weight per crease pixel at crease_focal_px (scaled with each view's focal length, like
    # the search's outline weight). Session 34's diagnosis: a part on its edge reflects the bin on
    # its flank, its contact with the floor shows no edge while the bright top strip's creases do,
    # so the outline alone prefers a pose turned onto the strip; a flat, well-seen part (never
    # searched) slid 3 mm along its long axis, its outline's ends held by neighbours' edges, the
    # hole's rim not counted. Session 35 (bracket_84, four tuning seeds 1000 / 3000 / 4000 / 5000,
    # 24 scenes, 340 objects, rule written first: out/s35/RULE.txt, quoted in README), ours pooled
    # 0.350 mm / 1.04 deg, 329 correct: the score alone (1, 0) 0.333 / 1.00; both at 1 0.273 / 0.93,
    # none lost, the oracle 0.309 -> 0.218 mm; crease_weight 4 on seeds 1000 + 3000 0.333 mm but
    # 1.14 -> 1.30 deg. At 320x256 (make test's synthetic scenes, fx 541.5) the bracket's 3 mm sides
    # are 1-3 px: their creases, pulled at the full weight, moved the oracle on exact depth 0.14 ->
    # 0.46 mm; at half (the focal scaling) 0.07. Leaving out creases within 4 px of the outline
    # instead (crease_clear_px 4) lost a part on seed 1000 (0.23 -> 9.0 mm): at 640x512 those creases
    # carry the gain.
    search_crease_weight: float = Field(1.0, ge=0, le=100)
    search_crease_deg: float = Field(30.0, gt=0, lt=180)
    crease_weight: float = Field(1.0, ge=0, le=100)
    crease_focal_px: float | None = Field(1083.0, gt=0, le=1e5)
    crease_clear_px: float = Field(0.0, ge=0, le=50)
    # After the refinement, estimates closer than this (of the diameter) are one part: the best
    # supported pose stays, with the group's highest confidence (fusion_methods.merge_duplicates);
    # 0 = off. Two hypotheses of one part, apart before the refinement, can end on it together: the
    # evaluation then matches the more confident and counts the other as a false positive, however
    # much closer it is (session 34: one such, 11.8 mm off, brought to 4.3 mm by a wider search,
    # took the match from one 0.9 mm off). Every method's last step, so the baselines alike. On
    # by default as a fix: on the tuning scenes it changes no pose and merges one pair.
    duplicate_radius_fraction: float = Field(0.1, ge=0, le=1)
    # The silhouette term (session 10): every rendered contour pixel is also pulled onto the nearest
    # edge of the view's grey image along the contour's normal, weighted like `edge_weight` mm of
    # depth residual per px. Depth fixes the part along the rays, the outline across them, where the
    # stereo depth (9 px blocks) is blurred over the thin part's edges. 0 = depth only.
    edge_weight: float = Field(4.0, ge=0, le=1000)
    edge_reach_px: float = Field(4.0, gt=0, le=50)  # search range along the normal
    # Tukey scale of the edge offsets at the last band; wider by tau / tau_end before (coarse to fine).
    edge_kernel_px: float = Field(1.5, gt=0, le=50)
    edge_min_gradient: float = Field(3.0, ge=0, le=255)  # grey levels per px that make an edge
    edge_occlusion_mm: float = Field(5.0, gt=0, le=1000)  # nearer measured depth by it: hidden contour
    edge_sigma_px: float = Field(1.0, ge=0, le=10)  # blur before the gradient

    @model_validator(mode="after")
    def _band(self) -> DepthRefineConfig:
        if self.tau_end_mm > self.tau_start_mm:
            raise ValueError("tau_end_mm must not exceed tau_start_mm")
        if self.search_steps * self.search_step_deg > 180:
            raise ValueError("search_steps x search_step_deg must not exceed 180")
        if not all(0 < d <= 50 for d in self.search_shift_mm):
            raise ValueError("search_shift_mm: every shift must be in (0, 50] mm")
        return self


class ValidateConfig(Section):
    split: Literal["test", "train_pbr"] = "test"
    views: int = Field(0, ge=0, le=1024)  # views per scene used (the first V); 0 = all
    # "ideal": every method reads the renderer's exact depth (depth_gt/) instead of the sensor's, to
    # tell the method's error from the sensor's.
    depth: Literal["sensor", "ideal"] = "sensor"
    max_scenes: int = Field(0, ge=0)  # 0 = all
    # Evaluated objects: visible at least this much in the majority of the chosen views (the paper:
    # less than 40% occluded in most views), i.e. the top layer.
    min_visib_fract: float = Field(0.6, ge=0, le=1)
    error: Literal["auto", "add", "adi"] = "auto"  # auto: ADD-S (adi) for symmetric parts
    correct_fraction: float = Field(0.1, gt=0, le=1)  # of the diameter: green
    coarse_fraction: float = Field(0.3, gt=0, le=2)  # below this: yellow; above: red
    baselines: bool = True
    views_curve: list[int] = [1, 2, 4, 8, 16]
    pose_fusion_radius_fraction: float = Field(0.1, gt=0, le=1)  # cluster radius, of the diameter
    min_confidence: float = Field(0.0, ge=0, le=1)  # estimates below are dropped before evaluation
    report_scenes: int = Field(3, ge=0, le=1000)  # scenes with a contact sheet in the report
    threads: int = Field(2, ge=1, le=256)
    # Detector centre score for validation; None = the model card's (train.det_threshold). Lower finds
    # more of the parts; the multi-view association and the confidence score reject what is spurious.
    det_threshold: float | None = Field(None, gt=0.0, lt=1.0)
    fusion: FusionConfig = FusionConfig()
    recrop: RecropConfig = RecropConfig()
    depth_refine: DepthRefineConfig = DepthRefineConfig()
    oracle: OracleConfig = OracleConfig()

    @model_validator(mode="after")
    def _fractions(self) -> ValidateConfig:
        if self.coarse_fraction <= self.correct_fraction:
            raise ValueError("coarse_fraction must be greater than correct_fraction")
        if any(v < 1 for v in self.views_curve):
            raise ValueError("views_curve entries must be at least 1")
        return self


class FineTuneConfig(Section):
    """One fine-tune of the demo's network (`binsight train --init` of the run before it): more
    training scenes of the same config and seed, fewer epochs at a lower rate."""

    train_scenes: int = Field(ge=1, le=100_000)  # all of them, the earlier runs' scenes included
    keypoint_epochs: int = Field(ge=0, le=10_000)
    keypoint_lr: float = Field(1e-3, gt=0.0, le=1.0)
    detector_epochs: int = Field(0, ge=0, le=10_000)  # 0 = keep the earlier run's detector
    detector_lr: float = Field(1e-3, gt=0.0, le=1.0)


class DemoConfig(Section):
    """`binsight demo`: sizes of the end-to-end run on an embedded part."""

    train_scenes: int = Field(12, ge=1, le=100_000)
    test_scenes: int = Field(3, ge=1, le=100_000)
    # Fine-tunes after the first training, in order (OUT/run_ft1, run_ft2, ...); the last is validated.
    # The network a long recipe reaches on a CPU in resumable steps, each on a growing training set.
    fine_tunes: list[FineTuneConfig] = []

    @model_validator(mode="after")
    def _growing(self) -> DemoConfig:
        sizes = [self.train_scenes, *(f.train_scenes for f in self.fine_tunes)]
        if any(b < a for a, b in itertools.pairwise(sizes)):
            raise ValueError(f"fine_tunes' train_scenes must not shrink: {sizes}")
        return self
