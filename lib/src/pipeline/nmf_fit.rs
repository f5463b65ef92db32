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
//! Passes: one for the profile (and the start), one per iteration (each row's
//! w updated against the current H, with W^T W and W^T M' accumulated for
//! H's update at the pass's end), one final pass that updates W once more
//! and measures the stored model's exact error. The stopping rule: the
//! loss's relative decrease over an iteration falls below `tolerance`, or
//! `max_iterations` passes. Chunks are fixed and folded in order, so results
//! do not depend on the thread count.

use std::time::Instant;

use crate::progress::Progress;
use faer::{Accum, MatMut, MatRef, Par};
use serde::Serialize;

use std::borrow::Cow;
use std::sync::Arc;
use std::sync::atomic::AtomicBool;

use serde_json::json;

use super::identity::{Identity, Input, ModelParams, NmfParams, Reading};
use crate::budget;
use crate::checkpoint::{Array, Checkpointer, Counts, Record, Resume};
use crate::dataset::RowSource;
use crate::error::{Error, Result};
use crate::metrics::ErrorSums;
use crate::model::{Header, Method, NmfInfo, NmfModel};
use crate::solve::SolverReport;
use crate::stream::{BlockPlan, run_pass};

/// Which baseline.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Baseline {
    /// Peers et al. 2006: the remainder after a homogeneous profile.
    Peers,
    /// Plain NMF of the data.
    Nmf,
}

impl Baseline {
    pub fn name(self) -> &'static str {
        Method::from(self).name()
    }
}

impl From<Baseline> for Method {
    fn from(b: Baseline) -> Method {
        match b {
            Baseline::Peers => Method::Peers,
            Baseline::Nmf => Method::Nmf,
        }
    }
}

/// Options of a baseline fit.
#[derive(Clone, Debug)]
pub struct NmfOptions {
    pub method: Baseline,
    /// K, the rank per channel.
    pub rank: usize,
    /// `peers`: the loss weights offsets by profile^weight_exponent.
    pub weight_exponent: f64,
    pub tolerance: f64,
    pub max_iterations: usize,
    /// HALS sweeps per row (W) and per pass (H).
    pub inner: usize,
    pub seed: u64,
    pub mem_budget: u64,
    /// The option K comes from, for errors (`-T`, `--ranks`).
    pub rank_option: &'static str,
}

impl Default for NmfOptions {
    fn default() -> Self {
        NmfOptions {
            method: Baseline::Peers,
            rank: 8,
            weight_exponent: 0.0,
            tolerance: 1e-4,
            max_iterations: 200,
            inner: 2,
            seed: 0,
            mem_budget: budget::DEFAULT_BUDGET,
            rank_option: "-T",
        }
    }
}

/// How a baseline fit ran.
#[derive(Clone, Debug, Serialize)]
pub struct NmfStats {
    pub seconds: f64,
    pub passes: usize,
    pub bytes_read: u64,
    pub iterations: usize,
    pub converged: bool,
}

/// Radial bins of the profile: ring r holds the offsets whose distance from
/// the light rounds to r pixels.
fn ring_of(dy: usize, dx: usize, kh: usize, kw: usize) -> usize {
    let (y, x) = (dy as f64 - (kh / 2) as f64, dx as f64 - (kw / 2) as f64);
    (y * y + x * x).sqrt().round() as usize
}

/// A seeded uniform number in [0, 1) for (seed, i): the i-th output of the
/// splitmix64 stream from `seed` (the 0-th being its output function of
/// `seed` itself).
fn uniform(seed: u64, i: u64) -> f64 {
    use crate::rng::{GOLDEN, finalize, to_unit};
    to_unit(finalize(seed.wrapping_add(i.wrapping_mul(GOLDEN))))
}

/// HALS sweeps for one row's coefficients w (K) given b = H m and G = H H^T.
fn update_w(w: &mut [f64], b: &[f64], g: &[f64], sweeps: usize) {
    let k = w.len();
    for _ in 0..sweeps {
        for j in 0..k {
            let gjj = g[j * k + j];
            if gjj <= 0.0 {
                w[j] = 0.0;
                continue;
            }
            let gw: f64 = (0..k).map(|l| g[j * k + l] * w[l]).sum();
            w[j] = (w[j] + (b[j] - gw) / gjj).max(0.0);
        }
    }
}

/// What one chunk contributes to an iteration, per channel.
struct ChunkSums {
    first_row: usize,
    /// rows x K per channel (channel-major), the updated coefficients.
    w: Vec<f32>,
    /// W^T W (K x K) and W^T M' (K x KD) per channel.
    a: Vec<f64>,
    b: Vec<f64>,
    loss: f64,
    errors: ErrorSums,
}

/// A pass's totals: W's new rows and the sums of every chunk.
struct PassSums {
    w: Vec<f32>,
    a: Vec<f64>,
    b: Vec<f64>,
    loss: f64,
    errors: ErrorSums,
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
    let start = Instant::now();
    let bad = |option, reason: &str| Error::Option {
        option,
        reason: reason.into(),
    };
    if opts.rank == 0 || opts.rank > 1000 {
        return Err(bad(
            opts.rank_option,
            "the rank per channel must be between 1 and 1000",
        ));
    }
    if !(opts.tolerance > 0.0 && opts.tolerance < 1.0) {
        return Err(bad("--nmf-tolerance", "must be in (0, 1)"));
    }
    if opts.max_iterations == 0 {
        return Err(bad("--nmf-iterations", "must be at least 1"));
    }
    let shape = source.shape();
    let (n, kd, c, k) = (shape.rows(), shape.offsets(), shape.channels(), opts.rank);
    let (kh, kw) = (shape.kh as usize, shape.kw as usize);
    // W twice (this pass's and the next), H and the totals for its update
    let resident = (2 * c * n * k * 4 + c * k * kd * 8 * 3 + c * kd * 8) as u64;
    let chunk_rows = BlockPlan::chunk_rows_for(shape.row_len());
    let plan = BlockPlan::new(
        &shape,
        budget::for_blocks(opts.mem_budget, resident, "the factors being fitted")?,
        // per row: M', H M', W of the chunk; per chunk: its sums for H
        (kd * 8 + k * 16 + c * k * 4) as u64 + (c * k * (k + kd) * 8 / chunk_rows.max(1)) as u64,
    )?;
    let row_bytes = shape.row_len() as u64 * 4;
    let mut passes = 0usize;

    let mut history = Vec::new();
    let mut iterations = 0;
    let mut first_loss = None;
    let rings = ring_of(0, 0, kh, kw) + 1;
    let exponent = match opts.method {
        Baseline::Peers => opts.weight_exponent,
        Baseline::Nmf => 2.0,
    };
    let (s, mut h, mut w) = match resume {
        Some(r) => {
            let mut rec = r.record;
            if rec.stage != crate::checkpoint::Stage::Hals {
                return Err(rec.invalid(format!("stage '{}' is not a HALS fit's", rec.stage)));
            }
            passes = r.counts.passes;
            iterations = rec.meta("iteration")?;
            history = rec.meta("loss_history")?;
            first_loss = rec.meta("first_loss")?;
            if iterations == 0 || iterations > opts.max_iterations || history.len() != iterations {
                return Err(rec.invalid(format!(
                    "iteration {iterations} of a fit of at most {}",
                    opts.max_iterations
                )));
            }
            let s = rec.f64s("scale", c * kd)?;
            let h = rec.f64s("h", c * k * kd)?;
            let w = rec.f32s("w", c * n * k)?;
            (s, h, w)
        }
        None => {
            let (s, h) = start_point(
                source,
                &plan,
                progress,
                opts,
                (n, kd, c, k),
                (kh, kw),
                exponent,
            )?;
            passes += 1;
            (s, h, vec![0.0f32; c * n * k])
        }
    };

    // One pass: rows' w against the current H; sums for H's update; with
    // `measure`, the exact error of the stored (f32) model instead.
    let pass = |h: &[f64],
                w_prev: &[f32],
                measure: Option<(&[f32], &[f32])>,
                progress: &dyn Progress|
     -> Result<PassSums> {
        let mut gram = vec![0.0f64; c * k * k];
        for ch in 0..c {
            let hm = MatRef::from_row_major_slice(&h[ch * k * kd..][..k * kd], k, kd);
            let g = MatMut::from_row_major_slice_mut(&mut gram[ch * k * k..][..k * k], k, k);
            faer::linalg::matmul::matmul(g, Accum::Replace, hm, hm.transpose(), 1.0, Par::Seq);
        }
        // folded as chunks arrive: W's new rows, the sums for H, the loss
        let mut out = PassSums {
            w: vec![0.0f32; c * n * k],
            a: vec![0.0f64; c * k * k],
            b: vec![0.0f64; c * k * kd],
            loss: 0.0,
            errors: ErrorSums::default(),
        };
        run_pass(
            source,
            &plan,
            progress,
            |chunk| {
                let rows = chunk.data.len() / (kd * c);
                let mut sums = ChunkSums {
                    first_row: chunk.first_row,
                    w: vec![0.0; c * rows * k],
                    a: vec![0.0; c * k * k],
                    b: vec![0.0; c * k * kd],
                    loss: 0.0,
                    errors: ErrorSums::default(),
                };
                let mut m = vec![0.0f64; rows * kd];
                let mut bm = vec![0.0f64; rows * k];
                let mut wc = vec![0.0f64; rows * k];
                for ch in 0..c {
                    for (r, row) in chunk.data.chunks_exact(kd * c).enumerate() {
                        for d in 0..kd {
                            m[r * kd + d] = row[d * c + ch] as f64 * s[ch * kd + d];
                        }
                    }
                    let hm = MatRef::from_row_major_slice(&h[ch * k * kd..][..k * kd], k, kd);
                    let mm = MatRef::from_row_major_slice(&m, rows, kd);
                    faer::linalg::matmul::matmul(
                        MatMut::from_row_major_slice_mut(&mut bm, rows, k),
                        Accum::Replace,
                        mm,
                        hm.transpose(),
                        1.0,
                        Par::Seq,
                    );
                    let g = &gram[ch * k * k..][..k * k];
                    for r in 0..rows {
                        let row = chunk.first_row + r;
                        let wr = &mut wc[r * k..(r + 1) * k];
                        for (x, p) in wr.iter_mut().zip(&w_prev[(ch * n + row) * k..][..k]) {
                            *x = *p as f64;
                        }
                        let b = &bm[r * k..(r + 1) * k];
                        update_w(
                            wr,
                            b,
                            g,
                            if measure.is_some() {
                                2 * opts.inner
                            } else {
                                opts.inner
                            },
                        );
                        for (dst, x) in sums.w[(ch * rows + r) * k..][..k].iter_mut().zip(wr.iter())
                        {
                            *dst = *x as f32;
                        }
                        // loss of (w, H): ||m||^2 - 2 w.b + w^T G w
                        let mrow = &m[r * kd..(r + 1) * kd];
                        let mm2: f64 = mrow.iter().map(|x| x * x).sum();
                        let wb: f64 = wr.iter().zip(b).map(|(x, y)| x * y).sum();
                        let wgw: f64 = (0..k)
                            .map(|i| wr[i] * (0..k).map(|j| g[i * k + j] * wr[j]).sum::<f64>())
                            .sum();
                        sums.loss += mm2 - 2.0 * wb + wgw;
                    }
                    let wm = MatRef::from_row_major_slice(&wc, rows, k);
                    faer::linalg::matmul::matmul(
                        MatMut::from_row_major_slice_mut(&mut sums.a[ch * k * k..][..k * k], k, k),
                        Accum::Replace,
                        wm.transpose(),
                        wm,
                        1.0,
                        Par::Seq,
                    );
                    faer::linalg::matmul::matmul(
                        MatMut::from_row_major_slice_mut(
                            &mut sums.b[ch * k * kd..][..k * kd],
                            k,
                            kd,
                        ),
                        Accum::Replace,
                        wm.transpose(),
                        mm,
                        1.0,
                        Par::Seq,
                    );
                }
                if let Some((h32, scale32)) = measure {
                    let mut acc = vec![0.0f64; kd];
                    let mut recon = vec![0.0f32; kd * c];
                    for (r, raw) in chunk.data.chunks_exact(kd * c).enumerate() {
                        crate::model::nmf::reconstruct(
                            |ch| &sums.w[(ch * rows + r) * k..][..k],
                            h32,
                            scale32,
                            (k, kd, c),
                            &mut acc,
                            &mut recon,
                        );
                        sums.errors.add_row(raw, &recon);
                    }
                }
                Ok(sums)
            },
            |sums| {
                let rows = sums.w.len() / (c * k);
                for ch in 0..c {
                    out.w[(ch * n + sums.first_row) * k..][..rows * k]
                        .copy_from_slice(&sums.w[ch * rows * k..][..rows * k]);
                }
                out.a.iter_mut().zip(&sums.a).for_each(|(x, y)| *x += y);
                out.b.iter_mut().zip(&sums.b).for_each(|(x, y)| *x += y);
                out.loss += sums.loss;
                out.errors.merge(&sums.errors);
                Ok(())
            },
        )?;
        Ok(out)
    };

    let mut converged = false;
    // a fit resumed after its last iteration converged goes on to the final pass
    if let (Some(&last), Some(base)) = (history.last(), first_loss) {
        let prev = history.len().checked_sub(2).map(|i| history[i] * base);
        let loss = last * base;
        converged =
            loss == 0.0 || prev.is_some_and(|p: f64| p > 0.0 && (p - loss) / p < opts.tolerance);
    }
    while iterations < opts.max_iterations && !converged {
        progress.stage(&format!(
            "{}: HALS iteration {} (K = {k})",
            opts.method.name(),
            iterations + 1
        ));
        let sums = pass(&h, &w, None, progress)?;
        passes += 1;
        iterations += 1;
        let PassSums { a, b, loss, .. } = sums;
        w = sums.w;
        let loss = loss.max(0.0);
        // H: HALS sweeps on each channel, then unit rows (W absorbs the norm)
        for ch in 0..c {
            let (aa, bb) = (&a[ch * k * k..][..k * k], &b[ch * k * kd..][..k * kd]);
            let hh = &mut h[ch * k * kd..][..k * kd];
            for _ in 0..opts.inner {
                for j in 0..k {
                    let ajj = aa[j * k + j];
                    if ajj <= 0.0 {
                        continue;
                    }
                    for d in 0..kd {
                        let ah: f64 = (0..k).map(|l| aa[j * k + l] * hh[l * kd + d]).sum();
                        hh[j * kd + d] = (hh[j * kd + d] + (bb[j * kd + d] - ah) / ajj).max(0.0);
                    }
                }
            }
            for j in 0..k {
                let norm = hh[j * kd..(j + 1) * kd]
                    .iter()
                    .map(|x| x * x)
                    .sum::<f64>()
                    .sqrt();
                if norm > 0.0 {
                    hh[j * kd..(j + 1) * kd].iter_mut().for_each(|x| *x /= norm);
                    for row in 0..n {
                        let x = &mut w[(ch * n + row) * k + j];
                        *x = (*x as f64 * norm) as f32;
                    }
                }
            }
        }
        let base = *first_loss.get_or_insert(loss.max(f64::MIN_POSITIVE));
        let previous = history.last().map(|r: &f64| r * base);
        history.push(loss / base);
        // an exact fit (loss 0) has nothing left to lower
        converged = loss == 0.0
            || previous.is_some_and(|prev| prev > 0.0 && (prev - loss) / prev < opts.tolerance);
        let counts = Counts {
            passes,
            bytes_read: passes as u64 * n as u64 * row_bytes,
        };
        ckpt.unit(counts, || Record {
            stage: crate::checkpoint::Stage::Hals,
            meta: json!({
                "iteration": iterations,
                "loss_history": history,
                "first_loss": first_loss,
                "next_row": 0,
            }),
            arrays: vec![
                ("scale", Array::F64(Cow::Borrowed(&s))),
                ("h", Array::F64(Cow::Borrowed(&h))),
                ("w", Array::F32(Cow::Borrowed(&w))),
            ],
        })?;
    }

    // Final pass: W once more against the final (stored) H, and the error.
    progress.stage(&format!("{}: final pass", opts.method.name()));
    let h32: Vec<f32> = h.iter().map(|&x| x as f32).collect();
    let scale32: Vec<f32> = s.iter().map(|&x| (1.0 / x) as f32).collect();
    let h_stored: Vec<f64> = h32.iter().map(|&x| x as f64).collect();
    let sums = pass(&h_stored, &w, Some((&h32, &scale32)), progress)?;
    passes += 1;
    let (w, errors) = (sums.w, sums.errors);
    let fit = errors.stats(shape.element_count().unwrap_or(1), 0);
    let report = SolverReport {
        name: "hals".into(),
        tolerance: opts.tolerance,
        max_iterations: opts.max_iterations,
        seed: opts.seed,
        passes,
        effective_terms: k,
        ..Default::default()
    };
    let header = Header {
        terms: k,
        nmf: Some(NmfInfo {
            weight_exponent: exponent,
            profile_bins: if opts.method == Baseline::Peers {
                rings
            } else {
                0
            },
            iterations,
            converged,
            tolerance: opts.tolerance,
            max_iterations: opts.max_iterations,
            seed: opts.seed,
            loss_history: history,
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
    let model = NmfModel::from_parts(header, w, h32, scale32)?;
    let stats = NmfStats {
        seconds: start.elapsed().as_secs_f64(),
        passes,
        bytes_read: passes as u64 * n as u64 * row_bytes,
        iterations,
        converged,
    };
    Ok((model, stats))
}

/// The profile pass and the start: the scale s(d) of every channel and
/// offset (module docs) and H's first rows, each the mean row of M' times a
/// seeded factor in [0.5, 1.5) (W starts at zero: the first sweep solves
/// from there).
fn start_point(
    source: &dyn RowSource,
    plan: &BlockPlan,
    progress: &dyn Progress,
    opts: &NmfOptions,
    (n, kd, c, k): (usize, usize, usize, usize),
    (kh, kw): (usize, usize),
    exponent: f64,
) -> Result<(Vec<f64>, Vec<f64>)> {
    progress.stage(&format!("{}: profile", opts.method.name()));
    let mut mean = vec![0.0f64; kd * c];
    run_pass(
        source,
        plan,
        progress,
        |chunk| {
            let mut s = vec![0.0f64; kd * c];
            for (_, row) in chunk.iter() {
                for (a, v) in s.iter_mut().zip(row) {
                    *a += *v as f64;
                }
            }
            Ok(s)
        },
        |s| {
            mean.iter_mut().zip(&s).for_each(|(a, b)| *a += b);
            Ok(())
        },
    )?;
    mean.iter_mut().for_each(|m| *m /= n.max(1) as f64);
    // the profile: ring averages of the mean, floored to stay positive
    let rings = ring_of(0, 0, kh, kw) + 1;
    let mut profile = vec![0.0f64; c * kd];
    for ch in 0..c {
        let (mut sum, mut count) = (vec![0.0f64; rings], vec![0usize; rings]);
        for dy in 0..kh {
            for dx in 0..kw {
                let r = ring_of(dy, dx, kh, kw);
                sum[r] += mean[(dy * kw + dx) * c + ch];
                count[r] += 1;
            }
        }
        let ring: Vec<f64> = sum
            .iter()
            .zip(&count)
            .map(|(s, &n)| s / n.max(1) as f64)
            .collect();
        let top = ring.iter().cloned().fold(0.0, f64::max);
        let floor = if top > 0.0 { top * 1e-6 } else { 1.0 };
        for dy in 0..kh {
            for dx in 0..kw {
                profile[ch * kd + dy * kw + dx] = ring[ring_of(dy, dx, kh, kw)].max(floor);
            }
        }
    }
    // s(d) = p(d)^(a/2 - 1); exactly 1 for nmf
    let s: Vec<f64> = profile
        .iter()
        .map(|&p| {
            if exponent == 2.0 {
                1.0
            } else {
                p.powf(exponent / 2.0 - 1.0)
            }
        })
        .collect();
    let mut h = vec![0.0f64; c * k * kd];
    for ch in 0..c {
        for j in 0..k {
            for d in 0..kd {
                let i = ((ch * k + j) * kd + d) as u64;
                h[(ch * k + j) * kd + d] =
                    (mean[d * c + ch] * s[ch * kd + d]).max(0.0) * (0.5 + uniform(opts.seed, i));
            }
        }
    }
    Ok((s, h))
}
