//! The exit-term search's forecast (issue 34): each base's RMSE with S
//! exit terms for every S at once, before any of them is fitted, so that
//! an error target's search fits the one S it predicts meets the target
//! (and the S below it where that may meet too) instead of walking up
//! from S = 4, a compression's fit a step.
//!
//! The prediction is the early basis's ([`crate::pipeline::exit_fit::EarlyBasis`]):
//! the base's RMSE (the sweep's, unquantized) times the square root of
//! the share of its squared error that S exit terms leave on the basis
//! sample, and of 1 + the quantization budget. It runs a little low or
//! high, by a factor that is much the same for the bases of one P, so
//! every fit calibrates the next forecasts of its P (its measured RMSE over
//! its forecast). A forecast decides which files are fitted (so a file
//! it wrongly skips is not found); the file chosen is always one that was
//! fitted and measured.

use super::stage::{Ctx, TARGET_EXIT_TERMS};
use crate::error::Result;

/// How far (relatively) a calibrated forecast may lie above the target
/// for a count below a fitted one still to be fitted.
pub const FORECAST_SLACK: f64 = 0.05;

/// How far above the target the calibrated forecast at the most exit terms
/// under its ceiling puts a base that is not tried (where a file meeting
/// the target is known).
pub const FORECAST_MISS: f64 = 0.25;

/// How far above the target the forecast of the most accurate candidate
/// with the most exit terms may lie for a target the paper's model cannot
/// meet to be searched for (uncalibrated forecasts measured 1.04–1.19 of
/// the fitted files' RMSE on the benchmark).
pub const FORECAST_REACH: f64 = 0.3;

/// The forecasts of one search: the RMSE the target asks for, and each
/// P's calibration (the last fit's measured RMSE over its forecast).
pub(super) struct Forecast {
    rmse: f64,
    budget: f64,
    ratio: Vec<(usize, f64)>,
}

/// One base's forecast: its RMSE with `TARGET_EXIT_TERMS[k]` exit terms
/// at k, uncalibrated.
pub(super) struct BaseForecast {
    pub p: usize,
    pub rmse: Vec<f64>,
}

impl Forecast {
    /// For an RMSE or PSNR target (`None` for a render or size target,
    /// whose searches are not forecast).
    pub fn new(cx: &Ctx<'_>, budget: f64) -> Option<Forecast> {
        let rmse = cx.goal.allowed_rmse(Some(cx.sweep.fit(0).data_max))?;
        (rmse.is_finite() && rmse > 0.0).then_some(Forecast {
            rmse,
            budget,
            ratio: Vec::new(),
        })
    }

    /// Base `index`'s forecast for every S the search tries (from one early
    /// basis of the most exit terms: its first S columns stand in for the
    /// basis a fit of S chooses, which its own sketch of S + 8 directions
    /// finds a little differently; the calibration absorbs that).
    pub fn base(&self, cx: &Ctx<'_>, index: usize) -> Result<BaseForecast> {
        let sw = cx.sweep;
        let most = TARGET_EXIT_TERMS[TARGET_EXIT_TERMS.len() - 1];
        let gains = sw.exit_gains(index, cx.data, cx.mem_budget, most)?;
        let rmse0 = sw.fit(index).rmse;
        let rmse = TARGET_EXIT_TERMS
            .iter()
            .map(|&s| {
                let gain = match gains.len() {
                    0 => 1.0,
                    n => gains[s.min(n) - 1],
                };
                rmse0 * (gain * (1.0 + self.budget)).sqrt()
            })
            .collect();
        Ok(BaseForecast {
            p: sw.params(index).1,
            rmse,
        })
    }

    /// The RMSE the target asks for.
    pub fn target_rmse(&self) -> f64 {
        self.rmse
    }

    /// Whether a fit of P has calibrated its forecasts.
    pub fn calibrated(&self, p: usize) -> bool {
        self.ratio(p).is_some()
    }

    /// The calibration of P's forecasts, if a fit of that P has been
    /// measured.
    fn ratio(&self, p: usize) -> Option<f64> {
        self.ratio.iter().find(|r| r.0 == p).map(|r| r.1)
    }

    /// A fit of `base` with `TARGET_EXIT_TERMS[k]` exit terms measured at
    /// `rmse`: the calibration of its P.
    pub fn measured(&mut self, base: &BaseForecast, k: usize, rmse: f64) {
        let predicted = base.rmse[k];
        if !(predicted > 0.0 && rmse.is_finite() && rmse > 0.0) {
            return;
        }
        let ratio = rmse / predicted;
        match self.ratio.iter_mut().find(|r| r.0 == base.p) {
            Some(r) => r.1 = ratio,
            None => self.ratio.push((base.p, ratio)),
        }
    }

    /// Where `base`'s search starts among the first `ceiling` exit-term
    /// counts: the fewest whose calibrated forecast meets the target (the
    /// last, if none does); `None` where there are none, or, where `may_skip`
    /// (a file meeting the target is known, so a skip can lose at most a
    /// smaller one), where even the last is forecast over the target by more
    /// than [`FORECAST_MISS`] (calibrated forecasts only).
    pub fn start(&self, base: &BaseForecast, ceiling: usize, may_skip: bool) -> Option<usize> {
        let last = ceiling.min(base.rmse.len()).checked_sub(1)?;
        let ratio = self.ratio(base.p);
        let r = ratio.unwrap_or(1.0);
        let far = base.rmse[last] * r > self.rmse * (1.0 + FORECAST_MISS);
        if may_skip && ratio.is_some() && far {
            return None;
        }
        Some(
            (0..=last)
                .find(|&k| base.rmse[k] * r <= self.rmse)
                .unwrap_or(last),
        )
    }

    /// Whether a fit of `base` with `TARGET_EXIT_TERMS[k]` exit terms,
    /// below one that met the target, is worth making: uncalibrated, yes;
    /// else where its forecast is within [`FORECAST_SLACK`] of the target.
    pub fn may_meet(&self, base: &BaseForecast, k: usize) -> bool {
        match self.ratio(base.p) {
            None => true,
            Some(r) => base.rmse[k] * r <= self.rmse * (1.0 + FORECAST_SLACK),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn forecast(rmse: f64) -> Forecast {
        Forecast {
            rmse,
            budget: 0.0,
            ratio: Vec::new(),
        }
    }

    fn base(p: usize, rmse: &[f64]) -> BaseForecast {
        BaseForecast {
            p,
            rmse: rmse.to_vec(),
        }
    }

    #[test]
    fn a_base_starts_where_its_calibrated_forecast_meets_the_target() {
        let mut f = forecast(1.0);
        let b = base(2, &[1.4, 1.2, 1.05, 0.95, 0.9]);
        // uncalibrated: the first forecast to meet the target
        assert_eq!(f.start(&b, 5, true), Some(3));
        // under a ceiling: the last count below it, however far off
        assert_eq!(f.start(&b, 2, true), Some(1));
        assert_eq!(f.start(&b, 0, true), None);
        assert!(f.may_meet(&b, 0), "uncalibrated, every count may meet");
        // a fit measured 10% over its forecast moves P = 2's start up
        f.measured(&b, 3, 0.95 * 1.1);
        assert_eq!(f.start(&b, 5, true), Some(4));
        // and decides which counts below a meeting one may meet
        assert!(f.may_meet(&b, 3), "1.045 is within 5% of the target");
        assert!(!f.may_meet(&b, 2), "1.155 is not");
        // another P is not calibrated by it
        let other = base(4, &[1.4, 1.2, 1.05, 0.95, 0.9]);
        assert_eq!(f.start(&other, 5, true), Some(3));
        assert!(f.may_meet(&other, 0));
    }

    #[test]
    fn a_calibrated_base_that_misses_by_far_is_not_tried() {
        let mut f = forecast(1.0);
        let near = base(2, &[1.5, 1.3, 1.1]);
        f.measured(&near, 2, 1.1);
        // 1.1 at most: within FORECAST_MISS, tried at its last count
        assert_eq!(f.start(&near, 3, true), Some(2));
        let far = base(2, &[2.0, 1.8, 1.3]);
        assert_eq!(f.start(&far, 3, true), None);
        // with no file meeting the target known, it is tried at its most
        assert_eq!(f.start(&far, 3, false), Some(2));
        // a forecast that is not a number decides nothing
        f.measured(&near, 0, f64::NAN);
        assert_eq!(f.start(&far, 3, true), None);
    }
}
