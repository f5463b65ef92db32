//! The correction pass (`compress --max-abs-error ε`): one pass over the
//! data beside the finished model's reconstruction, which codes what the
//! model leaves so that every decoded value lies within ε of the data
//! ([`crate::model::correction`]), and checks it value by value.
//!
//! A value's code is the nearest integer to (data − model) / step, with the
//! step 2ε(1 − δ): quantizing leaves at most ε(1 − δ), and δ ε covers the
//! rounding of the decoded sum to f32 (at most 2^-24 of its magnitude).
//! The pass decodes each value as a reader does and takes the neighbouring
//! code where that rounding still lands outside; a value no code brings
//! within ε is an error. Each chunk of the pass is one block of the layer,
//! coded by the worker that read it.

use std::time::Instant;

use serde::Serialize;

use crate::dataset::RowSource;
use crate::error::{Error, Result, Setting};
use crate::metrics::ErrorSums;
use crate::model::correction::{self, Correction, MAX_CODE};
use crate::model::{CorrectionInfo, Model};
use crate::progress::Progress;
use crate::stream::{BlockPlan, run_pass};

/// What the correction pass did.
#[derive(Clone, Debug, Default, Serialize)]
pub struct CorrectStats {
    pub seconds: f64,
    pub passes: usize,
    pub bytes_read: u64,
    /// Blocks of the layer, and those whose codes are all 0 (no bytes).
    pub blocks: usize,
    pub empty_blocks: usize,
    /// Bytes of the blocks' frames.
    pub data_bytes: u64,
    /// Values whose code is not 0.
    pub nonzero: u64,
    /// Values the f32 rounding pushed to the neighbouring code.
    pub nudged: u64,
}

/// The least share of 2ε the step gives up to rounding.
const LEAST_MARGIN: f64 = 1.0 / 1024.0;

/// The step for bound `eps` on data whose values reach `peak` in
/// magnitude: 2ε(1 − δ) with δ at least [`LEAST_MARGIN`] and enough that
/// f32 rounding of any decoded value (at most 2^-24 of about peak + ε,
/// taken twice over) fits in δ ε. A bound too small for that is refused,
/// naming the least one the data allows.
pub fn step_for(eps: f64, peak: f64) -> Result<f64> {
    if !(eps.is_finite() && eps > 0.0) {
        return Err(Error::Option {
            option: Setting::MaxAbsError,
            reason: format!("{eps} is not a positive number"),
        });
    }
    let rounding = 2.0 * (peak.abs() + eps) / (1u64 << 24) as f64;
    let margin = LEAST_MARGIN.max(rounding / eps);
    if margin > 0.5 {
        let least = 4.0 * peak.abs() / (1u64 << 24) as f64;
        return Err(Error::Option {
            option: Setting::MaxAbsError,
            reason: format!(
                "{eps:e} is finer than float32 values near the data's largest magnitude \
                 ({peak:e}) can be placed: at least {least:.3e}"
            ),
        });
    }
    Ok(2.0 * eps * (1.0 - margin))
}

/// One chunk's share of the pass.
struct Chunk {
    frame: Vec<u8>,
    model: ErrorSums,
    corrected: ErrorSums,
    nonzero: u64,
    nudged: u64,
    max_code: u64,
}

/// Adds a correction layer for bound `eps` to `model`, fitted to `source`:
/// one pass. The header's `fit` becomes the corrected file's error
/// (measured on the values a reader decodes); `correction.model_fit` keeps
/// the model's own.
pub fn correct(
    model: Model,
    source: &dyn RowSource,
    eps: f64,
    mem_budget: u64,
    progress: &dyn Progress,
    stop: &dyn Fn() -> Result<()>,
) -> Result<(Model, CorrectStats)> {
    let start = Instant::now();
    let shape = source.shape();
    let peak = model.header.fit.data_max.abs().max(model.header.fit.data_rms);
    let step = step_for(eps, peak)?;
    let row_len = shape.row_len();
    let plan = BlockPlan::within(
        &shape,
        mem_budget,
        model.resident_bytes(),
        "the model being corrected",
        row_len as u64 * 16,
    )?;
    let block_rows = plan.chunk_rows;
    progress.stage("correction");
    let mut frames = Vec::with_capacity(Correction::block_count(shape.rows(), block_rows));
    let (mut before, mut after) = (ErrorSums::default(), ErrorSums::default());
    let mut stats = CorrectStats::default();
    let mut max_code = 0u64;
    let bytes = run_pass(
        source,
        &plan,
        progress,
        |chunk| {
            let mut recon = vec![0.0f32; chunk.data.len()];
            model.reconstruct_rows(chunk.first_row, &mut model.scratch(), &mut recon);
            let mut out = Chunk {
                frame: Vec::new(),
                model: ErrorSums::default(),
                corrected: ErrorSums::default(),
                nonzero: 0,
                nudged: 0,
                max_code: 0,
            };
            for (x, r) in chunk.data.chunks_exact(row_len).zip(recon.chunks_exact(row_len)) {
                out.model.add_row(x, r);
            }
            let mut codes = vec![0i32; chunk.data.len()];
            for (i, ((&x, r), q)) in chunk.data.iter().zip(&mut recon).zip(&mut codes).enumerate() {
                let (code, value, nudged) = code_for(x, *r, step, eps).ok_or_else(|| {
                    let row = chunk.first_row + i / row_len;
                    Error::Option {
                        option: Setting::MaxAbsError,
                        reason: format!(
                            "no code brings value {} of row {row} ({x:e}, the model {:e}) \
                             within {eps:e}",
                            i % row_len,
                            *r
                        ),
                    }
                })?;
                *q = code;
                *r = value;
                out.nonzero += (code != 0) as u64;
                out.nudged += nudged as u64;
                out.max_code = out.max_code.max(code.unsigned_abs() as u64);
            }
            for (x, r) in chunk.data.chunks_exact(row_len).zip(recon.chunks_exact(row_len)) {
                out.corrected.add_row(x, r);
            }
            out.frame = correction::encode_frame(&codes);
            Ok(out)
        },
        |c| {
            stop()?;
            before.merge(&c.model);
            after.merge(&c.corrected);
            stats.nonzero += c.nonzero;
            stats.nudged += c.nudged;
            stats.empty_blocks += c.frame.is_empty() as usize;
            max_code = max_code.max(c.max_code);
            frames.push(c.frame);
            Ok(())
        },
    )?;
    // the guarantee, as measured on the decoded values themselves
    if !(after.max_abs_err <= eps) {
        return Err(Error::Option {
            option: Setting::MaxAbsError,
            reason: format!(
                "the corrected values are {:e} from the data at most, over {eps:e}",
                after.max_abs_err
            ),
        });
    }
    let entries = shape.element_count().unwrap_or(0);
    let zero_rows = model.header.fit.zero_rows;
    let layer = Correction::from_frames(step, block_rows, shape.rows(), row_len, frames);
    stats.blocks = layer.blocks();
    stats.data_bytes = layer.data().len() as u64;
    stats.passes = 1;
    stats.bytes_read = bytes;
    stats.seconds = start.elapsed().as_secs_f64();
    let info = CorrectionInfo {
        max_abs_error: eps,
        step,
        block_rows: block_rows as u64,
        data_bytes: stats.data_bytes,
        nonzero: stats.nonzero,
        max_code,
        model_fit: before.stats(entries, zero_rows),
    };
    let mut model = model.with_correction(layer, info);
    model.header.fit = after.stats(entries, zero_rows);
    model.header.passes += 1;
    Ok((model, stats))
}

/// The code for data value `x` over model value `base`: the nearest, or
/// (where rounding to f32 lands outside `eps`) a neighbour that lands
/// within; with the decoded value and whether it was a neighbour.
fn code_for(x: f32, base: f32, step: f64, eps: f64) -> Option<(i32, f32, bool)> {
    let within = |q: i64| -> Option<(i32, f32)> {
        if q.abs() > MAX_CODE {
            return None;
        }
        let v = correction::corrected(base, q as i32, step);
        ((v as f64 - x as f64).abs() <= eps).then_some((q as i32, v))
    };
    let e = x as f64 - base as f64;
    let q = (e / step).round();
    if !q.is_finite() || q.abs() > MAX_CODE as f64 {
        return None;
    }
    let q = q as i64;
    if let Some((q, v)) = within(q) {
        return Some((q, v, false));
    }
    within(q - 1)
        .or_else(|| within(q + 1))
        .map(|(q, v)| (q, v, true))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_value_lands_within_the_bound() {
        let mut rng = crate::rng::SplitMix64(7);
        for &eps in &[1e-2, 1e-4, 6e-7] {
            let step = step_for(eps, 1.0).unwrap();
            assert!(step < 2.0 * eps && step > 1.9 * eps);
            for _ in 0..20_000 {
                let x = rng.next_unit() as f32;
                let base = (x as f64 + (rng.next_unit() - 0.5) * 0.2) as f32;
                let (q, v, _) = code_for(x, base, step, eps).expect("a code");
                assert_eq!(v, correction::corrected(base, q, step));
                assert!((v as f64 - x as f64).abs() <= eps, "{x} {base} {eps}");
            }
        }
    }

    #[test]
    fn a_bound_below_float32_is_refused_naming_the_least() {
        let err = step_for(1e-9, 1.0).unwrap_err().to_string();
        assert!(err.contains("at least"), "{err}");
        assert!(step_for(0.0, 1.0).is_err() && step_for(f64::NAN, 1.0).is_err());
    }
}
