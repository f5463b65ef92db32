//! The baselines: Peers et al. 2006 (`peers`) and plain NMF (`nmf`),
//! fitted by streamed HALS (hierarchical alternating least squares,
//! Cichocki and Phan 2009), one pass over the data per iteration.
//!
//! Per channel c, the matrix factored is M'(xi, d) = Rd(xi, d) s(d):
//!
//! * `peers`: the data divided by a homogeneous profile p(|d|) (the mean of
//!   Rd over all rows, averaged in rings of one pixel around the light),
//!   with the loss weighted by p(d)^a on offset d. A column-weighted
//!   least-squares NMF is a plain one of the columns rescaled by the square
//!   root of the weights, so s = p^(a/2 - 1): a = 0 is Peers et al.'s
//!   squared error of the remainder (s = 1/p), a = 2 the data's squared
//!   error (s = 1: the same minimizers as plain NMF, because H absorbs a
//!   column scaling);
//! * `nmf`: s = 1.
//!
//! Passes: one for the profile (and the start), four for a sketch of the
//! data where the rank is 2 or more (`sketch.rs`; a plain NMF fit that a
//! target search starts from the Gram matrices of the data or of a sample
//! of its rows, [`SpectralStart`], makes one sketch pass and no profile
//! pass), one per iteration (each
//! row's w updated against the current H, with W^T W and W^T M'
//! accumulated for H's update at the pass's end), one final pass that
//! updates W once more and measures the stored model's exact error, and,
//! for a quantized file, the same against the rounded H, rounding W
//! (`quantize.rs`): for plain NMF in the final pass itself, its steps
//! planned from the last iteration (whose loss is the data's squared
//! error), for `peers` in a pass of its own after it. The stopping rule: the
//! loss's relative decrease over an iteration falls below `tolerance`, or
//! `max_iterations` passes. Chunks are fixed and folded in order, so results
//! do not depend on the thread count.

use std::time::Instant;

use serde::Serialize;

use std::sync::Arc;
use std::sync::atomic::AtomicBool;

use super::identity::{Identity, Input, ModelParams, NmfParams, Reading};
use crate::checkpoint::{Checkpointer, Counts, Resume};
use crate::dataset::RowSource;
use crate::error::Result;
use crate::model::{Header, NmfInfo, NmfModel};
use crate::model::{LimitedBy, Quantization};
use crate::progress::Progress;
use crate::solve::SolverReport;
use crate::stream::BlockPlan;
use hals::{HalsPass, PassSums, Stored};
pub use sketch::SpectralStart;
pub(crate) use start::{add_sums, column_sums};

/// The columns of a rank-`rank` fit's sketch of `rows` rows of `offsets`
/// offsets (what a [`SpectralStart`] for it holds at least).
pub fn sketch_columns(rows: usize, offsets: usize, rank: usize) -> usize {
    sketch::columns(Dims {
        n: rows,
        kd: offsets,
        c: 1,
        k: rank,
    })
}

mod hals;
mod options;
mod quantize;
mod row_sweeps;
mod sketch;
mod start;
mod state;

pub use options::{Baseline, NmfOptions};
use options::{Dims, check};
use state::State;

#[derive(Clone, Debug, Serialize)]
pub struct NmfStats {
    pub seconds: f64,
    pub passes: usize,
    pub bytes_read: u64,
    pub iterations: usize,
    pub converged: bool,
    /// Each channel's HALS iterations on the sketch of the data before
    /// the streamed `iterations` (ranks of 2 and more; none for rank 1, a
    /// fit with `sketch` off, or one resumed after its first iteration).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub sketch_iterations: Option<Vec<usize>>,
}

/// What makes a baseline fit's result, for its checkpoints (see
/// [`super::identity()`]).
pub fn identity(source: &dyn RowSource, opts: &NmfOptions) -> Identity {
    let params = NmfParams {
        rank: opts.rank,
        // plain NMF is the data's squared error: profile weights squared
        weight_exponent: if opts.method == Baseline::Peers {
            opts.weight_exponent
        } else {
            2.0
        },
        tolerance: opts.tolerance,
        max_iterations: opts.max_iterations,
        inner_sweeps: opts.inner,
        seed: opts.seed,
        quantize: opts.quantize,
        sketch: opts.sketch,
    };
    Identity {
        version: env!("CARGO_PKG_VERSION").into(),
        input: Input::of(source),
        shape: source.shape().as_array(),
        model: match opts.method {
            Baseline::Peers => ModelParams::Peers(params),
            Baseline::Nmf => ModelParams::Nmf(params),
        },
        reading: Reading::default(),
    }
}

/// Fits a baseline model of `source`.
pub fn fit(
    source: &dyn RowSource,
    opts: &NmfOptions,
    progress: &dyn Progress,
) -> Result<(NmfModel, NmfStats)> {
    let never = Arc::new(AtomicBool::new(false));
    fit_resumable(source, opts, progress, &Checkpointer::disabled(never), None)
}

/// [`fit`] with a checkpoint after every HALS iteration through `ckpt`,
/// continuing from `resume` if given (its identity checked by the caller):
/// the state after an iteration (W, H, the loss history) is exact, so a
/// resumed fit writes the same file as an uninterrupted one.
pub fn fit_resumable(
    source: &dyn RowSource,
    opts: &NmfOptions,
    progress: &dyn Progress,
    ckpt: &Checkpointer,
    resume: Option<Resume>,
) -> Result<(NmfModel, NmfStats)> {
    fit_resumable_from(source, opts, progress, ckpt, resume, None)
}

/// Where a plain NMF fit of rank 2 or more that starts afresh can start
/// instead of its profile pass and its sketch's range finder.
#[derive(Clone, Copy, Debug)]
pub enum Start<'a> {
    /// Leading right singular vectors of the data (from its Gram
    /// matrices, or a sample's): the profile pass and three of the
    /// sketch's four saved ([`SpectralStart`]).
    Spectral(&'a SpectralStart),
}

/// [`fit_resumable`], starting from `start` where that is given and the
/// fit is a plain NMF fit starting afresh (a spectral start only for ranks
/// of 2 and more).
pub fn fit_resumable_from(
    source: &dyn RowSource,
    opts: &NmfOptions,
    progress: &dyn Progress,
    ckpt: &Checkpointer,
    resume: Option<Resume>,
    start_at: Option<Start<'_>>,
) -> Result<(NmfModel, NmfStats)> {
    let start = Instant::now();
    check(opts)?;
    let shape = source.shape();
    let dims = Dims {
        n: shape.rows(),
        kd: shape.offsets(),
        c: shape.channels(),
        k: opts.rank,
    };
    let Dims { n, kd, c, k } = dims;
    let (kh, kw) = (shape.kh as usize, shape.kw as usize);
    // W twice (this pass's and the next), H and the totals for its update;
    // quantizing, the final passes hold W three times more (the unquantized
    // one, the quantized one and its codes)
    let w_copies = if opts.quantize.is_some() { 5 } else { 2 };
    // ranks of 2 and more: the sketch too, whatever the budget (so that
    // the file is the same for any budget; a budget that cannot hold it is
    // refused with the total that is enough)
    let sketched_start = opts.sketch && k >= 2;
    let sketch_bytes = if sketched_start {
        sketch::bytes(dims)
    } else {
        0
    };
    let resident =
        (w_copies * c * n * k * 4 + c * k * kd * 8 * 3 + c * kd * 8) as u64 + sketch_bytes;
    let chunk_rows = BlockPlan::chunk_rows_for(shape.row_len());
    let plan = BlockPlan::within(
        &shape,
        opts.mem_budget,
        resident,
        if sketched_start {
            "the factors being fitted and the sketch of the data they start from"
        } else {
            "the factors being fitted"
        },
        // per row: M' of every channel, H M', W of the chunk; per chunk:
        // its sums for H
        (c * kd * 8 + k * 16 + c * k * 4) as u64
            + (c * k * (k + kd) * 8 / chunk_rows.max(1)) as u64,
    )?;
    let row_bytes = shape.row_len() as u64 * 4;
    let exponent = match opts.method {
        Baseline::Peers => opts.weight_exponent,
        Baseline::Nmf => 2.0,
    };
    // (s = 1 only: the spectrum is the data's, not M''s)
    let spectral = match start_at {
        Some(Start::Spectral(sp)) if opts.method == Baseline::Nmf && sketched_start => Some(sp),
        _ => None,
    };
    let mut state = match resume {
        Some(r) => State::resumed(r, opts, dims)?,
        None if spectral.is_some() => {
            let sums = spectral.expect("a spectral start").sums.clone();
            progress.plan(opts.max_iterations as u64 + 2, n as u64, true);
            let (s, h) = start::start_from_sums(sums, opts, dims, (kh, kw), exponent);
            State {
                passes: 0,
                iterations: 0,
                history: Vec::new(),
                first_loss: None,
                s,
                h,
                w: vec![0.0f32; c * n * k],
            }
        }
        None => {
            // the start point's pass, the iterations, the final pass
            progress.plan(opts.max_iterations as u64 + 2, n as u64, true);
            let (s, h) =
                start::start_point(source, &plan, progress, opts, dims, (kh, kw), exponent)?;
            State {
                passes: 1,
                iterations: 0,
                history: Vec::new(),
                first_loss: None,
                s,
                h,
                w: vec![0.0f32; c * n * k],
            }
        }
    };
    let s = state.s.clone();
    let pass = HalsPass {
        source,
        plan: &plan,
        s: &s,
        dims,
        inner: opts.inner,
    };
    // ranks of 2 and more: the iterations start on a sketch of the data
    // (module sketch)
    let mut sketched = None;
    if state.iterations == 0 && sketched_start {
        let from_spectrum = match spectral {
            Some(sp) => sketch::Sketch::from_spectrum(&pass, sp, progress)?,
            None => None,
        };
        let sk = match from_spectrum {
            Some(sk) => {
                state.passes += 1;
                sk
            }
            None => {
                state.passes += sketch::PASSES;
                sketch::Sketch::build(&pass, opts.seed, progress)?
            }
        };
        progress.stage(&format!(
            "{}: HALS on the sketch (K = {k})",
            opts.method.name()
        ));
        let out = sk.iterate(&mut state.h, dims, opts.inner, opts.tolerance);
        state.w = out.w;
        sketched = Some(out.iterations);
    }
    // a fit resumed after its last iteration converged goes on to the final pass
    let mut converged = state.resumed_converged(opts.tolerance);
    let left = opts.max_iterations.saturating_sub(state.iterations) as u64;
    progress.plan(if converged { 1 } else { left + 1 }, n as u64, !converged);
    while state.iterations < opts.max_iterations && !converged {
        progress.stage(&format!(
            "{}: HALS iteration {} (K = {k})",
            opts.method.name(),
            state.iterations + 1
        ));
        let sums = pass.run(&state.h, &state.w, None, progress)?;
        state.passes += 1;
        state.iterations += 1;
        state.w = sums.w;
        hals::update_h(
            &mut state.h,
            &mut state.w,
            &sums.a,
            &sums.b,
            dims,
            opts.inner,
        );
        let loss = sums.loss.max(0.0);
        let base = *state.first_loss.get_or_insert(loss.max(f64::MIN_POSITIVE));
        let previous = state.history.last().map(|r| r * base);
        state.history.push(loss / base);
        // the exact loss, not its stored ratio, decides here
        converged = loss == 0.0
            || previous.is_some_and(|prev| prev > 0.0 && (prev - loss) / prev < opts.tolerance);
        let counts = Counts {
            passes: state.passes,
            bytes_read: state.passes as u64 * n as u64 * row_bytes,
        };
        ckpt.unit(counts, || state.record())?;
    }

    // the final pass is all that is left (quantizing may add attempts)
    progress.plan(1, n as u64, false);
    let profile_bins = if opts.method == Baseline::Peers {
        start::ring_of(0, 0, kh, kw) + 1
    } else {
        0
    };
    let fit = Fitted {
        state,
        converged,
        exponent,
        profile_bins,
        sketched,
    };
    finish(&pass, opts, fit, progress, start)
}

/// The outcome of the iterations.
struct Fitted {
    state: State,
    converged: bool,
    exponent: f64,
    profile_bins: usize,
    /// Each channel's iterations on the sketch, if the fit started there.
    sketched: Option<Vec<usize>>,
}

/// The final pass: W once more against the stored (f32) H, and the stored
/// model's exact error; then the model.
fn finish(
    pass: &HalsPass<'_>,
    opts: &NmfOptions,
    fitted: Fitted,
    progress: &dyn Progress,
    start: Instant,
) -> Result<(NmfModel, NmfStats)> {
    let Fitted {
        state,
        converged,
        exponent,
        profile_bins,
        sketched,
    } = fitted;
    let (source, k, n) = (pass.source, pass.dims.k, pass.dims.n);
    let shape = source.shape();
    let row_bytes = shape.row_len() as u64 * 4;
    progress.stage(&format!("{}: final pass", opts.method.name()));
    let h32: Vec<f32> = state.h.iter().map(|&x| x as f32).collect();
    let scale32: Vec<f32> = pass.s.iter().map(|&x| (1.0 / x) as f32).collect();
    let h_stored: Vec<f64> = h32.iter().map(|&x| x as f64).collect();
    let stored = Stored {
        h: &h32,
        scale: &scale32,
        w_steps: None,
    };
    // plain NMF (s = 1, so the loss is the data's squared error):
    // quantizing's first attempt rides on the final pass, its steps planned
    // from the last iteration's W and loss; a weighted fit plans them from
    // the final pass and makes its attempts after it
    let (sums, first) = match (
        opts.quantize,
        exponent == 2.0,
        state.history.last(),
        state.first_loss,
    ) {
        (Some(budget), true, Some(&last), Some(base)) => {
            let planned = quantize::plan(pass.dims, &h32, &state.w, last * base, &scale32, budget);
            let (_, hq) = quantize::rounded_h(&h32, &planned.steps, pass.dims.kd);
            let hq64: Vec<f64> = hq.iter().map(|&x| x as f64).collect();
            let quantized = Stored {
                h: &hq,
                scale: &scale32,
                w_steps: Some(&planned.steps.w),
            };
            let models = [(&h_stored[..], Some(stored)), (&hq64[..], Some(quantized))];
            let [plain, first]: [PassSums; 2] = pass
                .run_models(&models, &state.w, progress)?
                .try_into()
                .map_err(|_| ())
                .expect("two models, two results");
            (plain, Some((planned, first)))
        }
        _ => (pass.run(&h_stored, &state.w, Some(stored), progress)?, None),
    };
    let mut passes = state.passes + 1;
    let entries = shape.element_count().unwrap_or(1);
    let mut fit = sums.errors.stats(entries, 0);
    let quantized = match opts.quantize {
        Some(budget) => {
            let (attempts, q) = match first {
                Some((planned, first)) => {
                    let (attempts, q) = quantize::attempts(
                        pass,
                        &state,
                        &sums.errors,
                        &scale32,
                        budget,
                        planned,
                        Some(first),
                        progress,
                    )?;
                    // the first attempt was the final pass
                    (attempts - 1, q)
                }
                None => quantize::quantize(pass, &state, &sums, &scale32, budget, progress)?,
            };
            passes += attempts;
            q.map(|q| {
                fit = q.errors.stats(entries, 0);
                let info = Quantization {
                    budget,
                    h_steps: q.steps.h.clone(),
                    w_steps: q.steps.w.clone(),
                    unquantized: sums.errors.stats(entries, 0).into(),
                    added_mse_fraction: crate::metrics::added_fraction(&q.errors, &sums.errors),
                    limited_by: if q.steps.precision_limited {
                        LimitedBy::Precision
                    } else {
                        LimitedBy::Budget
                    },
                    attempts: q.attempts,
                    sample_rows: 0,
                    f_step: 0.0,
                    beta_step: 0.0,
                    row_max_bits: 0,
                    exit_u_step: 0.0,
                    exit_v_steps: Vec::new(),
                    exit_added_mse_fraction: 0.0,
                    tucker_added_mse_fraction: None,
                    rounds: 0,
                    refined_rows: 0,
                    unmet_rows: 0,
                };
                (info, q)
            })
        }
        None => None,
    };
    let report = SolverReport {
        name: "hals".into(),
        tolerance: opts.tolerance,
        max_iterations: opts.max_iterations,
        seed: opts.seed,
        passes,
        effective_terms: k,
        ..Default::default()
    };
    let iterations = state.iterations;
    let header = Header {
        terms: k,
        nmf: Some(NmfInfo {
            weight_exponent: exponent,
            profile_bins,
            iterations,
            converged,
            tolerance: opts.tolerance,
            max_iterations: opts.max_iterations,
            seed: opts.seed,
            loss_history: state.history,
        }),
        ..Header::new(
            opts.method.into(),
            shape,
            source.fingerprint(),
            report,
            passes,
            fit,
        )
    };
    let model = match quantized {
        Some((info, q)) => {
            let header = Header {
                quantization: Some(info),
                ..header
            };
            NmfModel::from_codes(header, q.codes, scale32)?
        }
        None => NmfModel::from_parts(header, sums.w, h32, scale32)?,
    };
    let stats = NmfStats {
        seconds: start.elapsed().as_secs_f64(),
        passes,
        bytes_read: passes as u64 * n as u64 * row_bytes,
        iterations,
        converged,
        sketch_iterations: sketched,
    };
    Ok((model, stats))
}
