//! The refinement's and the turn search's parameters, with their checks.

use crate::error::{positive, CoreError, Result};

/// The product's defaults are `Default`'s (the config schema is checked against them); tests start
/// from [`DepthRefineParams::depth_only`].
#[derive(Debug, Clone, PartialEq)]
#[cfg_attr(
    feature = "python",
    pyo3::pyclass(get_all, set_all, module = "rust_core", from_py_object)
)]
pub struct DepthRefineParams {
    pub iterations: usize,
    /// Agreement band (mm) between measured and rendered depth: first and last iteration.
    pub tau_start: f64,
    pub tau_end: f64,
    /// Per-iteration factor from `tau_start` down to `tau_end`.
    pub shrink: f64,
    /// Tukey scale as a fraction of the current band.
    pub kernel_scale: f64,
    /// Fewer agreeing pixels than this over all views: the pose is left as it was.
    pub min_pixels: usize,
    /// Converged when the update is below these (rad, mm) once the band has reached `tau_end`.
    pub eps_rotation: f64,
    pub eps_translation: f64,
    /// The silhouette term's weight per contour pixel (a pixel of edge offset against a mm of
    /// depth residual); 0 = depth only.
    pub edge_weight: f64,
    /// How far (px) along the silhouette's normal the image edge is searched for.
    pub edge_reach_px: f64,
    /// Tukey scale of the edge offsets (px).
    pub edge_kernel_px: f64,
    /// The least |gradient| (grey levels per px, after the blur) that counts as an edge.
    pub edge_min_gradient: f64,
    /// A contour pixel with measured depth this much nearer within 2 px is hidden by another part.
    pub edge_occlusion_mm: f64,
    /// Gaussian blur of the grey image before its gradient (px).
    pub edge_sigma_px: f64,
    /// When a narrower band holds fewer than `min_pixels` after a wider one has already moved the
    /// pose, end at that last supported pose (success) instead of returning the start.
    pub keep_last_supported: bool,
    /// The turn search: the start turned about each principal axis through the centroid by
    /// k x `search_step_deg`, k = +-1..`search_steps`; the turn best supported within `tau_start`
    /// (`support`: agreeing pixels less see-through ones, and the outline's agreement), if better
    /// than the start's, is refined too, and the refined pose better supported within `tau_end`
    /// is kept. 0 steps = off.
    pub search_steps: usize,
    pub search_step_deg: f64,
    /// The search's shifts: the start also moved along each principal axis by +-d mm for each d
    /// here (none = turns only). A part on its edge slides along its long axis as easily as it
    /// turns about it: the stereo sees a thin strip, its ends' outline holds the slide.
    pub search_shift_mm: Vec<f64>,
    /// Refine every turn, not only the best-supported one, and keep the refined pose best
    /// supported within `tau_end` (the start's refinement among them): a turn's support before
    /// refinement says little when its outline is several px off.
    pub search_refine_each: bool,
    /// Search only where the start's refinement ends with fewer agreeing pixels than this (or
    /// fails): the parts the stereo barely sees, whose pose the outline alone must carry. 0 = always.
    pub search_below_pixels: usize,
    /// With `search_refine_each`: while a turn wins, search again about the winner, up to this
    /// many rounds (a part far off comes home in steps).
    pub search_rounds: usize,
    /// With `search_refine_each`: a turn wins only if its support beats the best so far by this
    /// much (support units: agreeing pixels), so noise in the score does not move a good pose.
    pub search_margin: f64,
    /// With `search_refine_each`: and by this fraction of the best support so far (the score's
    /// error grows with the pixels behind it: a shiny part's biased depth, not counting noise).
    pub search_margin_fraction: f64,
    /// With `search_refine_each`: iterations each turn is refined for before the scores are
    /// compared; the winner then runs the full `iterations` from there. 0 = `iterations`.
    pub search_iterations: usize,
    /// The outline's weight in the search's `support` score (the refinement keeps `edge_weight`);
    /// None = `edge_weight`; no effect without the silhouette term (`edge_weight` 0). A shiny
    /// part's biased depth can agree with a wrong pose over more pixels than with the true one,
    /// whose outline agrees better.
    pub search_outline_weight: Option<f64>,
    /// With it, the search's outline weight is per contour pixel at this focal length (px) and
    /// scales with each view's: the outline a contour pixel gives is sharper the longer the focal
    /// length, the depth a pixel gives is not. None = the same weight at every focal length.
    pub search_outline_focal_px: Option<f64>,
    /// With `search_refine_each` and a shortened schedule: this many turns best supported after it
    /// each run the full one, and the best supported of them at the end wins the round (1 = the best
    /// after the short schedule alone). What a turn scores after a few iterations need not be what
    /// it scores once refined to the end: a turn a few degrees off can lead after 10 iterations and
    /// crawl off as the band narrows, while the one behind it comes home.
    pub search_finalists: usize,
    /// The search's score also weighs the part's rendered creases (neighbouring pixels whose faces
    /// turn by more than `search_crease_deg`, not within `edge_reach_px` of the rendered outline,
    /// whose edge they could not be told from) by this fraction of the outline's weight: a crease
    /// pixel on an image edge counts +1, one on none -1, like a contour pixel. A part on its edge
    /// reflects the bin on its flank: its contact with the floor shows no edge, its bright top
    /// strip's creases do, and the outline alone prefers a pose turned onto the strip. 0 = off.
    pub search_crease_weight: f64,
    pub search_crease_deg: f64,
    /// The refinement pulls the rendered creases (as above, `search_crease_deg`) onto the nearest
    /// image edge too, at this fraction of `edge_weight`. 0 = the outline alone.
    pub crease_weight: f64,
    /// With it, `crease_weight` is per crease pixel at this focal length (px) and scales with each
    /// view's, like the search's outline weight (None: the same at every focal length).
    pub crease_focal_px: Option<f64>,
    /// Crease pixels within this many px (chessboard) of the rendered outline are left out, in the
    /// score and the pull: closer, the nearest edge the search finds may be the outline's. 0 = none.
    pub crease_clear_px: f64,
}

impl Default for DepthRefineParams {
    /// Depth, outline and creases over 40 iterations, with the turn search where the stereo sees
    /// little (docs/method.md gives the measurements behind each value).
    fn default() -> Self {
        DepthRefineParams {
            iterations: 40,
            min_pixels: 100,
            edge_weight: 4.0,
            search_steps: 3,
            search_refine_each: true,
            search_below_pixels: 5000,
            search_rounds: 3,
            search_iterations: 10,
            search_outline_weight: Some(16.0),
            search_outline_focal_px: Some(1083.0),
            search_crease_weight: 1.0,
            crease_weight: 1.0,
            crease_focal_px: Some(1083.0),
            ..DepthRefineParams::depth_only()
        }
    }
}

impl DepthRefineParams {
    /// Depth alone over 4 iterations: no outline, creases or search.
    pub fn depth_only() -> Self {
        DepthRefineParams {
            iterations: 4,
            tau_start: 5.0,
            tau_end: 2.0,
            shrink: 0.5,
            kernel_scale: 1.0,
            min_pixels: 50,
            eps_rotation: 1e-5,
            eps_translation: 1e-3,
            edge_weight: 0.0,
            edge_reach_px: 4.0,
            edge_kernel_px: 1.5,
            edge_min_gradient: 3.0,
            edge_occlusion_mm: 5.0,
            edge_sigma_px: 1.0,
            keep_last_supported: false,
            search_steps: 0,
            search_step_deg: 8.0,
            search_shift_mm: Vec::new(),
            search_refine_each: false,
            search_below_pixels: 0,
            search_rounds: 1,
            search_margin: 0.0,
            search_margin_fraction: 0.0,
            search_iterations: 0,
            search_outline_weight: None,
            search_outline_focal_px: None,
            search_finalists: 1,
            search_crease_weight: 0.0,
            search_crease_deg: 30.0,
            crease_weight: 0.0,
            crease_focal_px: None,
            crease_clear_px: 0.0,
        }
    }
}

impl DepthRefineParams {
    pub fn validate(&self) -> Result<()> {
        self.check_scales()?;
        self.check_search_moves()?;
        self.check_weights()?;
        self.check_schedule()
    }

    /// The bands, the Tukey scale and the edge search's reach, kernel and occlusion margin.
    fn check_scales(&self) -> Result<()> {
        positive(self.tau_start, "tau_start")?;
        positive(self.tau_end, "tau_end")?;
        positive(self.kernel_scale, "kernel_scale")?;
        positive(self.edge_reach_px, "edge_reach_px")?;
        positive(self.edge_kernel_px, "edge_kernel_px")?;
        positive(self.edge_occlusion_mm, "edge_occlusion_mm")
    }

    /// The turn search's step and shifts.
    fn check_search_moves(&self) -> Result<()> {
        if !(self.search_step_deg > 0.0 && self.search_step_deg * self.search_steps as f64 <= 180.0)
        {
            return Err(CoreError::input(
                "search_step_deg",
                "must be > 0 with search_steps x search_step_deg <= 180",
            ));
        }
        if !self
            .search_shift_mm
            .iter()
            .all(|&d| d > 0.0 && d.is_finite())
        {
            return Err(CoreError::input(
                "search_shift_mm",
                "every shift must be a finite number > 0",
            ));
        }
        Ok(())
    }

    /// Weights and margins (>= 0) and the focal lengths they are given at (> 0).
    fn check_weights(&self) -> Result<()> {
        for (v, name) in [
            (self.edge_weight, "edge_weight"),
            (
                self.search_outline_weight.unwrap_or(0.0),
                "search_outline_weight",
            ),
            (self.edge_min_gradient, "edge_min_gradient"),
            (self.edge_sigma_px, "edge_sigma_px"),
            (self.search_margin, "search_margin"),
            (self.search_margin_fraction, "search_margin_fraction"),
            (self.search_crease_weight, "search_crease_weight"),
            (self.crease_weight, "crease_weight"),
            (self.crease_clear_px, "crease_clear_px"),
        ] {
            if !(v >= 0.0 && v.is_finite()) {
                return Err(CoreError::input(name, "must be a finite number >= 0"));
            }
        }
        for (v, name) in [
            (self.search_outline_focal_px, "search_outline_focal_px"),
            (self.crease_focal_px, "crease_focal_px"),
        ] {
            if let Some(f) = v {
                positive(f, name)?;
            }
        }
        Ok(())
    }

    /// The crease angle, the finalists, and the band's schedule.
    fn check_schedule(&self) -> Result<()> {
        if !(self.search_crease_deg > 0.0 && self.search_crease_deg < 180.0) {
            return Err(CoreError::input(
                "search_crease_deg",
                "must be in (0, 180) degrees",
            ));
        }
        if self.search_finalists == 0 {
            return Err(CoreError::input("search_finalists", "must be >= 1"));
        }
        if self.tau_end > self.tau_start {
            return Err(CoreError::input("tau_end", "must be <= tau_start"));
        }
        if !(self.shrink > 0.0 && self.shrink <= 1.0) {
            return Err(CoreError::input("shrink", "must be in (0, 1]"));
        }
        if !(self.eps_rotation >= 0.0 && self.eps_translation >= 0.0) {
            return Err(CoreError::input("eps_rotation", "must be >= 0"));
        }
        Ok(())
    }
}
