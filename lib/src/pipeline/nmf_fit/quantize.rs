//! A quantized `peers`/`nmf` file: h rounded to codes, W refitted against
//! the rounded h and rounded in turn, in a pass that measures the file's
//! error (for plain NMF the final pass itself, beside the unquantized
//! model's refit: `plan` then takes the last iteration's W and loss).
//!
//! The model is linear in each factor, so the error a step adds is known:
//! rounding w_{c,r,k} adds about step²/12 · Σ_d (scale_cd h_ckd)² to the
//! squared error, rounding h_{c,k,d} about step²/12 · scale_cd² Σ_r
//! w_crk². Every code gets the same share D of the budget (as for the
//! Tucker model, `pipeline::quantize`), D set from the unquantized model's
//! error; the pass then measures what quantizing added against the final
//! pass's exact unquantized error,
//! and steps half as large are tried if that exceeds the budget.

use super::hals::{HalsPass, PassSums, Stored};
use super::options::Dims;
use super::state::State;
use crate::error::Result;
use crate::metrics::ErrorSums;
use crate::metrics::added_fraction;
use crate::pipeline::quantize::AIM;
use crate::pipeline::steps::PRECISION;
use crate::progress::Progress;
use crate::quant::{NmfCodes, dequant};

/// Steps per channel and term (C x K), of w and of h.
pub(super) struct NmfSteps {
    pub w: Vec<f64>,
    pub h: Vec<f64>,
    /// Every step at its floor (max |value| / 2^24).
    pub precision_limited: bool,
}

/// A quantized model's codes (its values follow from them and the
/// steps), its measured error and the passes it took.
pub(super) struct Quantized {
    pub steps: NmfSteps,
    pub attempts: usize,
    pub errors: ErrorSums,
    pub codes: NmfCodes,
}

/// Fitting passes at most to meet the budget.
const MAX_ATTEMPTS: usize = 3;

/// The steps that give every code the same share of `budget` of the
/// squared error `sse`, from H (`h32`) and W (`w`, C x N x K), and each
/// channel-term's largest |w| and |h| (the floors of their steps).
pub(super) struct Planned {
    pub steps: NmfSteps,
    w_max: Vec<f64>,
    h_max: Vec<f64>,
}

/// See [`Planned`].
pub(super) fn plan(
    dims: Dims,
    h32: &[f32],
    w: &[f32],
    sse: f64,
    scale: &[f32],
    budget: f64,
) -> Planned {
    let Dims { n, kd, c, k } = dims;
    let (mut w_weight, mut h_weight) = (vec![0.0f64; c * k], vec![0.0f64; c * k]);
    let (mut w_max, mut h_max) = (vec![0.0f64; c * k], vec![0.0f64; c * k]);
    for ch in 0..c {
        let sc = &scale[ch * kd..][..kd];
        let mean_sq: f64 = sc.iter().map(|&s| (s as f64).powi(2)).sum::<f64>() / kd as f64;
        for j in 0..k {
            let h = &h32[(ch * k + j) * kd..][..kd];
            let ck = ch * k + j;
            w_weight[ck] = h
                .iter()
                .zip(sc)
                .map(|(&h, &s)| (h as f64 * s as f64).powi(2))
                .sum();
            h_max[ck] = h.iter().fold(0.0, |m, &v| m.max(v as f64));
            let (mut energy, mut largest) = (0.0f64, 0.0f64);
            for r in 0..n {
                let w = w[(ch * n + r) * k + j] as f64;
                energy += w * w;
                largest = largest.max(w);
            }
            h_weight[ck] = energy * mean_sq;
            w_max[ck] = largest;
        }
    }
    let coefficients = (c * n * k + c * k * kd) as f64;
    let d = AIM * budget * sse / coefficients;
    let d = if d > 0.0 && d.is_finite() { d } else { 0.0 };
    let step = |weight: f64, max: f64| {
        if weight > 0.0 {
            (12.0 * d / weight).sqrt().max(floor(max))
        } else {
            floor(max).max(1.0)
        }
    };
    Planned {
        steps: NmfSteps {
            w: (0..c * k).map(|i| step(w_weight[i], w_max[i])).collect(),
            h: (0..c * k).map(|i| step(h_weight[i], h_max[i])).collect(),
            precision_limited: d == 0.0,
        },
        w_max,
        h_max,
    }
}

/// The smallest step a value of magnitude `max` keeps (2^-24 of it).
fn floor(max: f64) -> f64 {
    (max * PRECISION).max(f64::MIN_POSITIVE)
}

/// H rounded to `steps`: its codes, and the values they stand for.
pub(super) fn rounded_h(h32: &[f32], steps: &NmfSteps, kd: usize) -> (Vec<i32>, Vec<f32>) {
    let codes: Vec<i32> = h32
        .iter()
        .enumerate()
        .map(|(i, &v)| dequant::code(v as f64, steps.h[i / kd]))
        .collect();
    let values = dequant::h_values(&codes, &steps.h, kd);
    (codes, values)
}

/// Quantizes the model whose unquantized final pass gave `plain` (W
/// against the f32 H), within `budget` of its MSE: steps planned from
/// that pass's W and error, a pass per attempt.
pub(super) fn quantize(
    pass: &HalsPass<'_>,
    state: &State,
    plain: &PassSums,
    scale: &[f32],
    budget: f64,
    progress: &dyn Progress,
) -> Result<(usize, Option<Quantized>)> {
    let h32: Vec<f32> = state.h.iter().map(|&x| x as f32).collect();
    let planned = plan(pass.dims, &h32, &plain.w, plain.errors.sse, scale, budget);
    attempts(
        pass,
        state,
        &plain.errors,
        scale,
        budget,
        planned,
        None,
        progress,
    )
}

/// The attempts of [`quantize`] from `planned` steps; `first`: the first
/// attempt's pass, made already (beside the final pass).
#[allow(clippy::too_many_arguments)]
pub(super) fn attempts(
    pass: &HalsPass<'_>,
    state: &State,
    plain: &ErrorSums,
    scale: &[f32],
    budget: f64,
    planned: Planned,
    mut first: Option<PassSums>,
    progress: &dyn Progress,
) -> Result<(usize, Option<Quantized>)> {
    let kd = pass.dims.kd;
    let h32: Vec<f32> = state.h.iter().map(|&x| x as f32).collect();
    let Planned {
        mut steps,
        w_max,
        h_max,
    } = planned;
    let mut attempts = 0;
    loop {
        attempts += 1;
        let (h_codes, h) = rounded_h(&h32, &steps, kd);
        let sums = match first.take() {
            Some(sums) => sums,
            None => {
                let h64: Vec<f64> = h.iter().map(|&x| x as f64).collect();
                let stored = Stored {
                    h: &h,
                    scale,
                    w_steps: Some(&steps.w),
                };
                pass.run(&h64, &state.w, Some(stored), progress)?
            }
        };
        let added = added_fraction(&sums.errors, plain);
        if added <= budget {
            return Ok((
                attempts,
                Some(Quantized {
                    steps,
                    attempts,
                    errors: sums.errors,
                    codes: NmfCodes {
                        w: sums.codes,
                        h: h_codes,
                    },
                }),
            ));
        }
        if steps.precision_limited || attempts >= MAX_ATTEMPTS {
            // no steps met the budget: the model keeps its f32 sections
            // (a file is never written over its budget)
            return Ok((attempts, None));
        }
        // finer steps: a quarter of the added error
        let halve = |s: &mut Vec<f64>, max: &[f64]| {
            for (s, &m) in s.iter_mut().zip(max) {
                *s = (*s / 2.0).max(floor(m));
            }
        };
        halve(&mut steps.w, &w_max);
        halve(&mut steps.h, &h_max);
    }
}
