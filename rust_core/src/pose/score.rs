//! Confidence of a final pose from its keypoint uncertainty and its ICP alignment.
//!
//! The two terms are complementary (paper, III-E): multi-view keypoint uncertainty is most
//! sensitive across the viewing direction, the depth alignment along it. The uncertainty score
//!
//! `s = w_kp · Ū + w_rmse · rmse + w_outlier · (1 − inlier_fraction)`
//!
//! combines Ū (mean −ln probability per keypoint and view at the final pose), the ICP inlier
//! point-to-plane RMSE (mm) and the fraction of cloud points that are not inliers. The
//! confidence is `exp(−s)` in (0, 1]; higher is better, and ranking by it is ranking by −s.

use crate::error::{CoreError, Result};
use crate::metrics::{precision_recall, PrCurve};

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ScoreWeights {
    pub w_kp: f64,
    pub w_rmse: f64,
    pub w_outlier: f64,
}

impl Default for ScoreWeights {
    fn default() -> Self {
        ScoreWeights {
            w_kp: 1.0,
            w_rmse: 1.0,
            w_outlier: 2.0,
        }
    }
}

impl ScoreWeights {
    pub fn validate(&self) -> Result<()> {
        let ws = [self.w_kp, self.w_rmse, self.w_outlier];
        if ws.iter().any(|w| !(w.is_finite() && *w >= 0.0)) {
            return Err(CoreError::input(
                "weights",
                "weights must be finite and >= 0",
            ));
        }
        Ok(())
    }
}

/// The uncertainty score s (lower is better). Non-finite terms (e.g. no ICP inliers: rmse = ∞)
/// give s = ∞ and confidence 0.
pub fn uncertainty_score(u_kp: f64, rmse: f64, inlier_fraction: f64, w: &ScoreWeights) -> f64 {
    let s = w.w_kp * u_kp + w.w_rmse * rmse + w.w_outlier * (1.0 - inlier_fraction.clamp(0.0, 1.0));
    if s.is_nan() {
        f64::INFINITY
    } else {
        s
    }
}

pub fn confidence(u_kp: f64, rmse: f64, inlier_fraction: f64, w: &ScoreWeights) -> f64 {
    (-uncertainty_score(u_kp, rmse, inlier_fraction, w)).exp()
}

/// One validation sample: the terms of a final pose and whether it was correct.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sample {
    pub u_kp: f64,
    pub rmse: f64,
    pub inlier_fraction: f64,
    pub correct: bool,
}

#[derive(Debug, Clone, PartialEq)]
pub struct FitResult {
    pub weights: ScoreWeights,
    /// Accept a pose when its confidence ≥ threshold.
    pub threshold: f64,
    /// Precision and recall (over the correct samples) of the accepted set on the fit data.
    pub precision: f64,
    pub recall: f64,
    /// Average precision of the ranking with these weights.
    pub average_precision: f64,
    /// Whether the target precision was reached with at least one accepted pose.
    pub achieved: bool,
}

/// Weight values tried for w_rmse and w_outlier (w_kp is 1, or 0 with the others free: the
/// threshold absorbs the overall scale, so only ratios matter).
pub const WEIGHT_GRID: [f64; 10] = [0.0, 0.1, 0.2, 0.5, 1.0, 2.0, 5.0, 10.0, 20.0, 50.0];

/// Fits weights and a confidence threshold on validation results: a grid search over
/// [`WEIGHT_GRID`] choosing the weights whose ranking accepts the most correct poses at
/// precision ≥ `target_precision` (ties: higher average precision). The threshold is the lowest
/// confidence of the accepted set. If no threshold reaches the target, the weights with the
/// highest average precision are returned with the threshold of their best-precision prefix and
/// `achieved = false`.
pub fn fit_weights(samples: &[Sample], target_precision: f64) -> Result<FitResult> {
    check_samples(samples, target_precision)?;
    let n_correct = samples.iter().filter(|s| s.correct).count();
    let tp: Vec<bool> = samples.iter().map(|s| s.correct).collect();
    // (achieved, accepted correct, AP, -index) ordering; the result for the best.
    let mut best: Option<(FitKey, FitResult)> = None;
    for w in weight_grid() {
        let (key, fit) = fit_of_weights(samples, &tp, n_correct, target_precision, w)?;
        let better = match &best {
            None => true,
            Some((bk, _)) => {
                (key.0, key.1) > (bk.0, bk.1) || ((key.0, key.1) == (bk.0, bk.1) && key.2 > bk.2)
            }
        };
        if better {
            best = Some((key, fit));
        }
    }
    best.map(|(_, r)| r)
        .ok_or_else(|| CoreError::input("samples", "no weights could be evaluated"))
}

/// How [`fit_weights`] ranks a fit: (achieved, accepted correct poses when achieved, AP).
type FitKey = (bool, usize, f64);

fn check_samples(samples: &[Sample], target_precision: f64) -> Result<()> {
    if samples.is_empty() {
        return Err(CoreError::input("samples", "no validation samples"));
    }
    if !(0.0..=1.0).contains(&target_precision) {
        return Err(CoreError::input("target_precision", "must be in [0, 1]"));
    }
    if samples
        .iter()
        .any(|s| s.u_kp.is_nan() || s.rmse.is_nan() || s.inlier_fraction.is_nan())
    {
        return Err(CoreError::input("samples", "NaN term"));
    }
    Ok(())
}

/// The weights [`fit_weights`] tries, in the order it tries them (all-zero left out).
fn weight_grid() -> Vec<ScoreWeights> {
    let mut grid = Vec::new();
    for &w_kp in &[1.0, 0.0] {
        for &w_rmse in &WEIGHT_GRID {
            for &w_outlier in &WEIGHT_GRID {
                if w_kp == 0.0 && w_rmse == 0.0 && w_outlier == 0.0 {
                    continue;
                }
                grid.push(ScoreWeights {
                    w_kp,
                    w_rmse,
                    w_outlier,
                });
            }
        }
    }
    grid
}

/// The best threshold of the weights `w` on the samples, and its rank key.
fn fit_of_weights(
    samples: &[Sample],
    tp: &[bool],
    n_correct: usize,
    target_precision: f64,
    w: ScoreWeights,
) -> Result<(FitKey, FitResult)> {
    let conf: Vec<f64> = samples
        .iter()
        .map(|s| confidence(s.u_kp, s.rmse, s.inlier_fraction, &w))
        .collect();
    let curve = precision_recall(&conf, tp, n_correct)?;
    let (achieved, i) = operating_point(&curve, target_precision);
    let (th, prec, rec) = match curve.thresholds.get(i) {
        Some(&t) => (t, curve.precision[i], curve.recall[i]),
        None => (1.0, 0.0, 0.0),
    };
    let accepted_correct = (rec * n_correct as f64).round() as usize;
    let key = (
        achieved,
        if achieved { accepted_correct } else { 0 },
        curve.average_precision,
    );
    let fit = FitResult {
        weights: w,
        threshold: th,
        precision: prec,
        recall: rec,
        average_precision: curve.average_precision,
        achieved,
    };
    Ok((key, fit))
}

/// Index on the curve of the largest accepted set (lowest threshold) meeting the target, and
/// true; else of the best precision (earliest on ties), and false.
fn operating_point(curve: &PrCurve, target_precision: f64) -> (bool, usize) {
    let mut pick: Option<usize> = None;
    for i in 0..curve.thresholds.len() {
        if curve.precision[i] >= target_precision && curve.recall[i] > 0.0 {
            pick = Some(i);
        }
    }
    let achieved = pick.is_some();
    let i = pick.unwrap_or_else(|| {
        (0..curve.precision.len())
            .max_by(|&a, &b| {
                curve.precision[a]
                    .total_cmp(&curve.precision[b])
                    .then(b.cmp(&a))
            })
            .unwrap_or(0)
    });
    (achieved, i)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geom::transform::Rng;

    #[test]
    fn confidence_decreases_with_every_term() {
        let w = ScoreWeights::default();
        let base = confidence(0.5, 0.3, 0.95, &w);
        assert!(base > 0.0 && base <= 1.0);
        assert!(confidence(1.0, 0.3, 0.95, &w) < base);
        assert!(confidence(0.5, 0.6, 0.95, &w) < base);
        assert!(confidence(0.5, 0.3, 0.5, &w) < base);
        assert_eq!(confidence(0.5, f64::INFINITY, 0.0, &w), 0.0);
        assert_eq!(confidence(0.0, 0.0, 1.0, &w), 1.0);
    }

    #[test]
    fn fit_finds_the_informative_term_and_reaches_the_target_precision() {
        // Correct poses have low rmse; U is pure noise. The fit must weight rmse and find a
        // threshold with precision ≥ 0.95.
        let mut rng = Rng::new(8);
        let samples: Vec<Sample> = (0..400)
            .map(|i| {
                let correct = i % 3 != 0;
                Sample {
                    u_kp: 0.5 + rng.uniform() * 3.0,
                    rmse: if correct {
                        0.2 + 0.1 * rng.uniform()
                    } else {
                        0.25 + 2.0 * rng.uniform()
                    },
                    inlier_fraction: 0.9,
                    correct,
                }
            })
            .collect();
        let fit = fit_weights(&samples, 0.95).unwrap();
        assert!(fit.achieved && fit.precision >= 0.95, "{fit:?}");
        assert!(fit.recall > 0.8, "{fit:?}");
        assert!(fit.weights.w_rmse > 4.0 * fit.weights.w_kp, "{fit:?}");
        // The threshold reproduces the reported precision.
        let acc: Vec<&Sample> = samples
            .iter()
            .filter(|s| {
                confidence(s.u_kp, s.rmse, s.inlier_fraction, &fit.weights) >= fit.threshold
            })
            .collect();
        let prec = acc.iter().filter(|s| s.correct).count() as f64 / acc.len() as f64;
        assert!((prec - fit.precision).abs() < 1e-12);
    }

    #[test]
    fn fit_reports_an_unreachable_target() {
        let samples = vec![
            Sample {
                u_kp: 1.0,
                rmse: 1.0,
                inlier_fraction: 1.0,
                correct: false,
            },
            Sample {
                u_kp: 1.0,
                rmse: 1.0,
                inlier_fraction: 1.0,
                correct: true,
            },
        ];
        let fit = fit_weights(&samples, 0.99).unwrap();
        assert!(!fit.achieved);
        assert!(fit_weights(&[], 0.9).is_err());
        assert!(fit_weights(&samples, 1.5).is_err());
    }
}
