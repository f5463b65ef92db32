//! Compression: a row source in, a factored model out.
//!
//! Stages, in passes over the data: the solver's passes (each one aligns the
//! rows on the fly and multiplies), then one fitting pass that computes each
//! row's colour coefficients and, with them, the model's exact error.

use std::time::Instant;

use indicatif::ProgressBar;

use crate::budget;
use crate::dataset::RowSource;
use crate::error::{Error, Result};
use crate::fit::RowFitter;
use crate::model::reconstruct::{Terms, colour_row};
use crate::model::{FitStats, Header, Model};
use crate::preprocess::{Aligner, RowAlign, ShiftMode};
use crate::solve::{AlignedOperator, Factors, rank1};
use crate::stream::BlockPlan;

/// Options of `compress`, with the defaults of the CLI.
#[derive(Clone, Debug)]
pub struct CompressOptions {
    /// T, the number of Tucker terms.
    pub terms: usize,
    /// P, the degree of the colour polynomials.
    pub degree: usize,
    /// Bytes the whole computation may keep resident.
    pub mem_budget: u64,
    pub shift: ShiftMode,
    pub rank1: rank1::Rank1Options,
}

impl Default for CompressOptions {
    fn default() -> Self {
        CompressOptions {
            terms: 15,
            degree: 4,
            mem_budget: budget::DEFAULT_BUDGET,
            shift: ShiftMode::TwoD,
            rank1: rank1::Rank1Options::default(),
        }
    }
}

impl CompressOptions {
    fn check(&self) -> Result<()> {
        let bad = |option, reason: &str| {
            Err(Error::Option {
                option,
                reason: reason.into(),
            })
        };
        if self.terms == 0 || self.terms > 10_000 {
            return bad("-T", "the number of terms must be between 1 and 10000");
        }
        if self.degree > 32 {
            return bad("-P", "the polynomial degree must be at most 32");
        }
        if !(self.rank1.tolerance > 0.0 && self.rank1.tolerance < 1.0) {
            return bad("--tolerance", "must be in (0, 1)");
        }
        if self.rank1.max_iterations == 0 {
            return bad("--max-iterations", "must be at least 1");
        }
        Ok(())
    }
}

/// How a compression ran.
#[derive(Clone, Debug, serde::Serialize)]
pub struct CompressStats {
    pub seconds: f64,
    pub passes: usize,
    pub bytes_read: u64,
    /// Bytes kept resident for the model being built.
    pub resident_bytes: u64,
    pub block_rows: usize,
    pub block_buffer_bytes: u64,
}

/// Compresses `source` into a model.
pub fn compress(
    source: &dyn RowSource,
    opts: &CompressOptions,
    progress: &ProgressBar,
) -> Result<(Model, CompressStats)> {
    opts.check()?;
    let start = Instant::now();
    let shape = source.shape();
    let (n, k, c) = (shape.rows() as u64, shape.offsets() as u64, shape.c);
    let (t, np) = (opts.terms as u64, opts.degree as u64 + 1);
    // F (f64 while solving, then f32), E h, colour coefficients, max and shift.
    let resident = n * (t * 12 + 8 + c * np * 4 + 12) + k * t * 16;
    let for_blocks = budget::for_blocks(opts.mem_budget, resident, "the model being built")?;
    let plan = BlockPlan::new(
        &shape,
        for_blocks,
        AlignedOperator::scratch_per_row(k as usize) + c * np * 4 + 64,
    )?;
    let aligner = Aligner::new(&shape, opts.shift);
    let op = AlignedOperator::new(source, plan, aligner, progress.clone());

    let factors = rank1::solve(&op, opts.terms, &opts.rank1)?;
    progress.set_message("colour regression");
    let model = fit_colours(&op, factors, opts, source)?;
    let stats = CompressStats {
        seconds: start.elapsed().as_secs_f64(),
        passes: op.passes(),
        bytes_read: op.bytes_read(),
        resident_bytes: resident,
        block_rows: plan.block_rows,
        block_buffer_bytes: plan.buffer_bytes(),
    };
    Ok((model, stats))
}

struct FitChunk {
    beta: Vec<f32>,
    align: Vec<RowAlign>,
    sse: f64,
    sumsq: f64,
    data_max: f64,
    max_abs_err: f64,
    zero_rows: u64,
}

/// The fitting pass: per row, the colour coefficients; with them, the error
/// of the stored (f32) model, exactly as `eval` will measure it.
fn fit_colours(
    op: &AlignedOperator<'_>,
    factors: Factors,
    opts: &CompressOptions,
    source: &dyn RowSource,
) -> Result<Model> {
    faer::set_global_parallelism(faer::Par::Seq);
    let shape = source.shape();
    let (k, c, np, t) = (
        shape.offsets(),
        shape.channels(),
        opts.degree + 1,
        opts.terms,
    );
    let f32_f: Vec<f32> = factors.f.iter().map(|&x| x as f32).collect();
    drop(factors.f);
    let h32: Vec<f32> = factors.h.iter().map(|&x| x as f32).collect();
    let terms = Terms::new(t, k, &h32, &factors.g);
    let aligner = *op.aligner();
    let n = shape.rows();
    let mut beta = Vec::with_capacity(n * c * np);
    let mut row_max = Vec::with_capacity(n);
    let mut row_shift = Vec::with_capacity(n);
    let mut acc = FitChunk {
        beta: vec![],
        align: vec![],
        sse: 0.0,
        sumsq: 0.0,
        data_max: f64::NEG_INFINITY,
        max_abs_err: 0.0,
        zero_rows: 0,
    };
    op.pass(
        |chunk| {
            let rows = chunk.rows();
            let mut out = FitChunk {
                beta: vec![0.0; rows * c * np],
                align: chunk.align.to_vec(),
                sse: 0.0,
                sumsq: 0.0,
                data_max: f64::NEG_INFINITY,
                max_abs_err: 0.0,
                zero_rows: 0,
            };
            let mut mean = vec![0.0f64; k];
            let mut targets = vec![0.0f64; k * c];
            let mut recon = vec![0.0f32; k * c];
            let mut fitter = RowFitter::new(k, c, opts.degree);
            let mut fitted = vec![0.0f64; c * np];
            for r in 0..rows {
                let row = chunk.first_row + r;
                let raw = &chunk.raw[r * k * c..(r + 1) * k * c];
                let align = chunk.align[r];
                let b = &mut out.beta[r * c * np..(r + 1) * c * np];
                if align.is_zero() {
                    out.zero_rows += 1;
                } else {
                    terms.mean_row(&f32_f[row * t..(row + 1) * t], &mut mean);
                    let inv = 1.0 / align.max as f64;
                    aligner.for_each_pair(align.shift, |a, o| {
                        for ch in 0..c {
                            targets[a * c + ch] = raw[o * c + ch] as f64 * inv;
                        }
                    });
                    fitter.fit(&mean, &targets, &mut fitted)?;
                    for (dst, src) in b.iter_mut().zip(&fitted) {
                        *dst = *src as f32;
                    }
                }
                colour_row(&aligner, align, &mean, b, c, &mut recon);
                for (&x, &y) in raw.iter().zip(&recon) {
                    let (x, e) = (x as f64, (y as f64 - x as f64));
                    out.sse += e * e;
                    out.sumsq += x * x;
                    out.data_max = out.data_max.max(x);
                    out.max_abs_err = out.max_abs_err.max(e.abs());
                }
            }
            Ok(out)
        },
        |chunk| {
            beta.extend_from_slice(&chunk.beta);
            for a in &chunk.align {
                row_max.push(a.max);
                row_shift.push(a.shift);
            }
            acc.sse += chunk.sse;
            acc.sumsq += chunk.sumsq;
            acc.data_max = acc.data_max.max(chunk.data_max);
            acc.max_abs_err = acc.max_abs_err.max(chunk.max_abs_err);
            acc.zero_rows += chunk.zero_rows;
            Ok(())
        },
    )?;
    let count = shape.element_count().unwrap_or(1) as f64;
    let fit = FitStats::from_sums(
        acc.sse,
        acc.sumsq,
        acc.data_max,
        acc.max_abs_err,
        count,
        acc.zero_rows,
    );
    let mut report = factors.report;
    let header = Header {
        format: "sssf".into(),
        method: "tucker".into(),
        shape: shape.as_array(),
        terms: t,
        degree: opts.degree,
        shift: opts.shift,
        basis: "chebyshev01".into(),
        passes: op.passes(),
        input: source.fingerprint(),
        fit,
        created_by: format!("sssfactor {}", env!("CARGO_PKG_VERSION")),
        solver: {
            report.passes = report.passes.min(op.passes());
            report
        },
    };
    let model = Model::from_parts(header, row_max, row_shift, f32_f, factors.g, h32, beta)?;
    Ok(model)
}
