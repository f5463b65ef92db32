//! The quantization steps of a fitting pass, and what the pass shares
//! once they are chosen (h rounded, the terms reconstruction uses). How
//! they are chosen is [`super::quantize`]'s business; the rows that use
//! them are [`super::fit_rows`]'s.

use serde::{Deserialize, Serialize};

use crate::model::reconstruct::Terms;
use crate::quant::{CODE_LIMIT, dequant};
use crate::solve::Factors;

/// The quantization steps of one fitting pass, with the floors below which
/// a finer step would only keep bits f32 does not have.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Steps {
    pub f: f64,
    pub beta: f64,
    /// One per term.
    pub h: Vec<f64>,
    pub f_floor: f64,
    pub beta_floor: f64,
    pub h_floor: Vec<f64>,
    /// Whether every step sits on its floor.
    pub precision_limited: bool,
    pub sample_rows: usize,
    /// The least relative error (squared error over sum of squares) a
    /// row's own bound is measured against: a sixteenth of the sample's
    /// median, so that rows fitted far better than the rest are not
    /// priced as if each were the file (see [`ROW_SLACK`]).
    #[serde(default)]
    pub row_relative_floor: f64,
    /// How many times the budget a row may add to its own error before its
    /// steps are made finer ([`ROW_SLACK`] at first, a quarter of
    /// it each finer attempt: where the shared steps sit on their floors,
    /// the rows' own steps are what can still bring the file within its
    /// budget).
    #[serde(default = "first_slack")]
    pub row_slack: f64,
}

fn first_slack() -> f64 {
    ROW_SLACK
}

/// How many times the budget one row may add of its own error: its RMSE
/// then stays within sqrt(1 + 8 · budget) of its unquantized fit's (1.08×
/// at the default 2%). Rows' added errors scatter about the file's, so a
/// bound at the budget itself would give a third of a file's rows finer
/// steps (the chessboard4 preset's file grew by 15%, at 8 by 4%); the
/// file's own total is held to the budget by the pass's measurement, and
/// the per-row bound is there for the rows the file's steps would ruin
/// (dim rows of data spanning 1e-30 to 1e30 keep their per-row error
/// within 1.04× of the f32 file's on average).
pub(super) const ROW_SLACK: f64 = 8.0;

impl Steps {
    /// The steps half as large (a quarter of the added error), floors kept,
    /// and the rows held to a quarter of their slack.
    pub fn finer(&self) -> Steps {
        let mut s = self.clone();
        s.f = (s.f / 2.0).max(s.f_floor);
        s.beta = (s.beta / 2.0).max(s.beta_floor);
        for (h, floor) in s.h.iter_mut().zip(&s.h_floor) {
            *h = (*h / 2.0).max(*floor);
        }
        s.precision_limited = s.at_floors();
        s.row_slack /= 4.0;
        s
    }

    /// Whether values of the largest magnitudes `extremes` (of f and beta,
    /// in Rd units) saturate their codes.
    pub fn saturated(&self, extremes: [f64; 2]) -> bool {
        let limit = CODE_LIMIT as f64 - 1.0;
        extremes[0] / self.f > limit || extremes[1] / self.beta > limit
    }

    /// The steps with their floors raised to what values of magnitudes
    /// `extremes` need (the sample had seen none so large).
    pub fn floored(&self, extremes: [f64; 2]) -> Steps {
        let mut s = self.clone();
        s.f_floor = s.f_floor.max(extremes[0] * PRECISION);
        s.beta_floor = s.beta_floor.max(extremes[1] * PRECISION);
        s.f = s.f.max(s.f_floor);
        s.beta = s.beta.max(s.beta_floor);
        s.precision_limited = s.at_floors();
        s
    }

    pub(super) fn at_floors(&self) -> bool {
        self.f <= self.f_floor
            && self.beta <= self.beta_floor
            && self.h.iter().zip(&self.h_floor).all(|(h, f)| h <= f)
    }
}

/// What a quantized fitting pass shares: the steps, h quantized, and the
/// terms reconstruction uses (from the quantized h).
pub struct Quantizer {
    pub steps: Steps,
    pub h_codes: Vec<i32>,
    pub h: Vec<f32>,
    pub terms: Terms,
}

impl Quantizer {
    pub fn new(steps: Steps, factors: &Factors) -> Self {
        let k = factors.offsets;
        let h_codes: Vec<i32> = factors
            .h
            .iter()
            .enumerate()
            .map(|(i, &v)| dequant::code(v, steps.h[i / k]))
            .collect();
        let h: Vec<f32> = h_codes
            .iter()
            .enumerate()
            .map(|(i, &q)| dequant::h_value(q, steps.h[i / k]))
            .collect();
        let terms = Terms::new(factors.terms, k, &h, &factors.g);
        Quantizer {
            steps,
            h_codes,
            h,
            terms,
        }
    }
}

/// Codes finer than this fraction of a section's largest magnitude would
/// keep more bits than an f32 has.
pub(super) const PRECISION: f64 = 1.0 / (1u64 << 24) as f64;
