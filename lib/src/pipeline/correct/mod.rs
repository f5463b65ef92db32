//! The correction pass (`compress --max-abs-error ε`): one pass over the
//! data beside the finished model's reconstruction, which codes what the
//! model leaves so that every decoded value lies within ε of the data
//! ([`crate::model::correction`]), and checks it value by value.
//!
//! A value's code is the nearest integer to (data − prediction) / step, the
//! prediction the model's value or the block's own decoded neighbours'
//! (each block tries every [`Predictor`] and keeps the one whose frame is
//! smallest), with the step 2ε(1 − δ): quantizing leaves at most ε(1 − δ),
//! and δ ε covers the rounding of the decoded sum to f32 (at most 2^-24 of
//! its magnitude). The pass decodes each value as a reader does and takes
//! the neighbouring code where that rounding still lands outside; a value
//! no code brings within ε is an error. Each chunk of the pass is one block
//! of the layer, coded by the worker that read it.

use std::time::Instant;

use serde::Serialize;

use crate::dataset::RowSource;
use crate::error::{Error, Result, Setting};
use crate::metrics::ErrorSums;
use crate::model::correction::{self, Correction, MAX_CODE, Neighbours, Predictor};
use crate::model::{CorrectionInfo, Model};
use crate::progress::Progress;
use crate::stream::{BlockPlan, run_pass};

pub mod estimate;

/// What the correction pass did.
#[derive(Clone, Debug, Default, Serialize)]
pub struct CorrectStats {
    pub seconds: f64,
    pub passes: usize,
    pub bytes_read: u64,
    /// Blocks of the layer, and those whose codes are all 0 (no bytes).
    pub blocks: usize,
    pub empty_blocks: usize,
    /// Bytes of the blocks' frames (the header's `data_bytes`).
    #[serde(skip)]
    pub data_bytes: u64,
    /// Values whose code is not 0 (the header's `nonzero`).
    #[serde(skip)]
    pub nonzero: u64,
    /// Values the f32 rounding pushed to the neighbouring code.
    pub nudged: u64,
    /// Blocks by predictor: the model, left, lorenzo, average.
    pub predictors: [usize; 4],
    /// Passes of the small model also built beneath a layer
    /// (`shrink_model`), its correction pass aside.
    pub rebuilt_passes: usize,
    /// Blocks coded for each model's estimate where the run chose the
    /// model beneath the layer (`shrink_model`; [`estimate`]).
    pub estimated_blocks: usize,
}

/// The least share of 2ε the step gives up to rounding.
const LEAST_MARGIN: f64 = 1.0 / 1024.0;

/// The step for bound `eps` on data whose values reach `peak` in
/// magnitude: 2ε(1 − δ) with δ at least 2^-10 and enough that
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
        let least = least_bound(peak);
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

/// The magnitude the data's values reach, as a layer over `model` sees it
/// (its bound must be coarser than float32 spacing there).
pub fn peak_of(model: &Model) -> f64 {
    let fit = &model.header.fit;
    fit.data_max.abs().max(fit.data_rms)
}

/// The least bound [`step_for`] accepts on data reaching `peak`: the f32
/// rounding near the peak (2^-24 of it, twice over) takes at most half of ε.
pub fn least_bound(peak: f64) -> f64 {
    4.0 * peak.abs() / ((1u64 << 24) - 4) as f64
}

/// One block's share of the pass.
struct Block {
    frame: Vec<u8>,
    predictor: Predictor,
    model: ErrorSums,
    corrected: ErrorSums,
    nonzero: u64,
    nudged: u64,
    max_code: u64,
}

/// Values a block aims at: big enough that zstd finds the repeats
/// between rows, small enough that a random access decodes it in a few
/// milliseconds.
const BLOCK_VALUES: usize = 1 << 19;

/// A block's rows for `shape`: whole rows of the light grid, at least two
/// (so that rows have a neighbour above in the block), near
/// 2^19 values; where two grid rows would exceed 8 times that, rows
/// near it (their neighbours to the left only).
pub fn block_rows_for(shape: &crate::dataset::Shape) -> usize {
    let (w, len) = (shape.w as usize, shape.row_len());
    let grid_row = w * len;
    if 2 * grid_row <= 8 * BLOCK_VALUES {
        (BLOCK_VALUES / grid_row).max(2) * w
    } else {
        (BLOCK_VALUES / len).max(1)
    }
    .min(shape.rows())
}

/// The pass's plan: a chunk is one block of the layer (its worker predicts,
/// codes and checks it), and a buffer holds one block per thread where the
/// budget allows (else one): the chunks, and so the file, are the same
/// whatever the budget and the threads.
fn plan(
    shape: &crate::dataset::Shape,
    chunk: usize,
    budget: u64,
    resident: u64,
) -> Result<BlockPlan> {
    let len = shape.row_len() as u64;
    // a worker's block: the model's values, two coded candidates (codes
    // and decoded values), a frame's zigzagged codes and raw bytes; and a
    // row's f64 prediction
    let worker = chunk as u64 * len * 32 + len * 8;
    let threads = rayon::current_num_threads().max(1) as u64;
    let need = |n: u64| {
        resident
            + crate::budget::BASELINE
            + crate::stream::BUFFERS as u64 * n * chunk as u64 * len * 4
            // a buffer's chunks are its only work in flight
            + n.min(threads) * worker
    };
    let per = (1..=threads)
        .rev()
        .find(|&n| need(n) <= budget)
        .ok_or(Error::Budget {
            budget,
            needed: need(1),
            what: format!("the correction pass's blocks of {chunk} rows beside the model"),
        })?;
    Ok(BlockPlan {
        rows: shape.rows(),
        row_len: shape.row_len(),
        chunk_rows: chunk,
        block_rows: (per as usize * chunk).min(shape.rows().div_ceil(chunk) * chunk),
    })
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
    let blocks = Blocks {
        rows: block_rows_for(&source.shape()),
        predictors: &Predictor::ALL,
    };
    correct_in_blocks(model, source, eps, blocks, mem_budget, progress, stop)
}

/// How a layer is cut and predicted: [`correct`] takes
/// [`block_rows_for`] and every predictor; a test may take any number of
/// rows from 1 (a block need not hold whole rows of the light grid) and
/// one predictor.
#[derive(Clone, Copy, Debug)]
pub struct Blocks<'a> {
    pub rows: usize,
    pub predictors: &'a [Predictor],
}

/// [`correct`] with the blocks and predictors `blocks` says.
pub fn correct_in_blocks(
    model: Model,
    source: &dyn RowSource,
    eps: f64,
    blocks: Blocks<'_>,
    mem_budget: u64,
    progress: &dyn Progress,
    stop: &dyn Fn() -> Result<()>,
) -> Result<(Model, CorrectStats)> {
    let block_rows = blocks.rows;
    let start = Instant::now();
    let shape = source.shape();
    let block_rows = block_rows.clamp(1, shape.rows());
    let step = step_for(eps, peak_of(&model))?;
    let row_len = shape.row_len();
    let plan = plan(&shape, block_rows, mem_budget, model.resident_bytes())?;
    let width = shape.w as usize;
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
            let coding = Coding {
                row_len,
                width,
                step,
                eps,
            };
            code_block(
                &model,
                chunk.data,
                chunk.first_row,
                blocks.predictors,
                coding,
            )
        },
        |c| {
            stop()?;
            before.merge(&c.model);
            after.merge(&c.corrected);
            stats.nonzero += c.nonzero;
            stats.nudged += c.nudged;
            stats.empty_blocks += c.frame.is_empty() as usize;
            stats.predictors[c.predictor as usize] += 1;
            max_code = max_code.max(c.max_code);
            frames.push((c.frame, c.predictor));
            Ok(())
        },
    )?;
    // the guarantee, as measured on the decoded values themselves
    if after.max_abs_err.is_nan() || after.max_abs_err > eps {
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
    let layer = Correction::from_frames(step, block_rows, &shape, frames);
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

/// What coding any block needs: its rows' length, the light grid's width,
/// the step and the bound.
#[derive(Clone, Copy)]
struct Coding {
    row_len: usize,
    width: usize,
    step: f64,
    eps: f64,
}

/// Block `data` (rows `first..`) coded with each of `predictors`: the
/// model's values reconstructed, every predictor's codes compared by
/// their frame at zstd's fastest level (docs/benchmarks.md: sampled trials
/// were 2x faster and up to 16% larger), the best one's frame.
fn code_block(
    model: &Model,
    data: &[f32],
    first: usize,
    predictors: &[Predictor],
    c: Coding,
) -> Result<Block> {
    let row_len = c.row_len;
    let mut recon = vec![0.0f32; data.len()];
    model.reconstruct_rows(first, &mut model.scratch(), &mut recon);
    let mut out = Block {
        frame: Vec::new(),
        predictor: Predictor::Model,
        model: ErrorSums::default(),
        corrected: ErrorSums::default(),
        nonzero: 0,
        nudged: 0,
        max_code: 0,
    };
    for (x, r) in data.chunks_exact(row_len).zip(recon.chunks_exact(row_len)) {
        out.model.add_row(x, r);
    }
    let coder = BlockCoder {
        data,
        model: &recon,
        first,
        row_len,
        width: c.width,
        step: c.step,
        eps: c.eps,
    };
    let (mut best, mut other) = (Coded::default(), Coded::default());
    let mut best_len = usize::MAX;
    for &pred in predictors {
        coder.code(pred, &mut other)?;
        let len = correction::trial_len(pred, &other.codes);
        if len < best_len {
            best_len = len;
            std::mem::swap(&mut best, &mut other);
        }
    }
    for (x, r) in data
        .chunks_exact(row_len)
        .zip(best.decoded.chunks_exact(row_len))
    {
        out.corrected.add_row(x, r);
    }
    out.nonzero = best.codes.iter().filter(|&&q| q != 0).count() as u64;
    out.max_code = best
        .codes
        .iter()
        .map(|q| q.unsigned_abs() as u64)
        .max()
        .unwrap_or(0);
    out.nudged = best.nudged;
    out.predictor = best.predictor;
    out.frame = correction::encode_frame(best.predictor, &best.codes, row_len, Some(best_len));
    Ok(out)
}

/// A block's data and model values, and what coding them needs.
struct BlockCoder<'a> {
    data: &'a [f32],
    model: &'a [f32],
    first: usize,
    row_len: usize,
    width: usize,
    step: f64,
    eps: f64,
}

/// A block coded with one predictor.
struct Coded {
    predictor: Predictor,
    codes: Vec<i32>,
    decoded: Vec<f32>,
    nudged: u64,
}

impl Default for Coded {
    fn default() -> Self {
        Coded {
            predictor: Predictor::Model,
            codes: Vec::new(),
            decoded: Vec::new(),
            nudged: 0,
        }
    }
}

impl BlockCoder<'_> {
    /// The block's codes with `pred`, row by row as a reader decodes them,
    /// into `out`'s buffers.
    fn code(&self, pred: Predictor, out: &mut Coded) -> Result<()> {
        let n = self.row_len;
        let rows = self.data.len() / n;
        out.predictor = pred;
        out.codes.clear();
        out.codes.resize(self.data.len(), 0);
        out.decoded.clear();
        out.decoded.resize(self.data.len(), 0.0);
        out.nudged = 0;
        let mut p = vec![0.0f64; n];
        let (step, eps, inv) = (self.step, self.eps, 1.0 / self.step);
        for i in 0..rows {
            let nb = Neighbours::of(self.first, i, self.width);
            let model = &self.model[i * n..(i + 1) * n];
            correction::predict_row(pred, i, nb, n, &out.decoded, model, &mut p);
            let x = &self.data[i * n..(i + 1) * n];
            let codes = &mut out.codes[i * n..(i + 1) * n];
            let decoded = &mut out.decoded[i * n..(i + 1) * n];
            for (j, (&xv, &pv)) in x.iter().zip(&p).enumerate() {
                // the nearest code, and the value a reader decodes from it
                let t = nearest((xv as f64 - pv) * inv);
                let v = correction::decoded(pv, t as i32, step);
                let (q, v) = if t.abs() <= MAX_CODE as f64 && (v as f64 - xv as f64).abs() <= eps {
                    (t as i32, v)
                } else {
                    let (q, v, nudged) =
                        code_for(xv, pv, step, eps).ok_or_else(|| Error::Option {
                            option: Setting::MaxAbsError,
                            reason: format!(
                                "no code brings value {j} of row {} ({xv:e}, predicted {pv:e}) \
                                 within {eps:e}",
                                self.first + i
                            ),
                        })?;
                    out.nudged += nudged as u64;
                    (q, v)
                };
                codes[j] = q;
                decoded[j] = v;
            }
        }
        Ok(())
    }
}

/// `t` rounded to the nearest integer (ties to even), exactly, for
/// |t| < 2^51; beyond that, `t` itself (a caller refuses it as a code).
#[inline(always)]
fn nearest(t: f64) -> f64 {
    const SHIFT: f64 = 6755399441055744.0; // 1.5 x 2^52
    if t.abs() < (1u64 << 51) as f64 {
        (t + SHIFT) - SHIFT
    } else {
        t
    }
}

/// The code for data value `x` over prediction `base`: the nearest, or
/// (where rounding to f32 lands outside `eps`) a neighbour that lands
/// within; with the decoded value and whether it was a neighbour.
fn code_for(x: f32, base: f64, step: f64, eps: f64) -> Option<(i32, f32, bool)> {
    let within = |q: i64| -> Option<(i32, f32)> {
        if q.abs() > MAX_CODE {
            return None;
        }
        let v = correction::decoded(base, q as i32, step);
        ((v as f64 - x as f64).abs() <= eps).then_some((q as i32, v))
    };
    let e = x as f64 - base;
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
            assert!(step < 2.0 * eps && step >= eps);
            for _ in 0..20_000 {
                let x = rng.next_unit() as f32;
                let base = (x as f64 + (rng.next_unit() - 0.5) * 0.2) as f32;
                let (q, v, _) = code_for(x, base as f64, step, eps).expect("a code");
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
