//! The fitting pass: the last pass of every compression. Per row, it takes
//! the factorization's coefficients (stored by the solver, or projected here
//! with one GEMM per chunk), reconstructs the normalized mean from exactly
//! the f32 values the file will hold, fits the colour coefficients, and
//! measures the stored model's error against the row.

use std::borrow::Cow;

use faer::{Accum, MatMut, MatRef, Par};
use serde_json::json;

use super::CompressOptions;
use crate::checkpoint::{Array, Checkpointer, Loaded, Record};
use crate::dataset::RowSource;
use crate::error::Result;
use crate::fit::RowFitter;
use crate::metrics::ErrorSums;
use crate::model::reconstruct::{RowScratch, Terms, colour_row};
use crate::model::{Header, Method, Model, Parts};
use crate::preprocess::{Aligner, RowAlign};
use crate::solve::{AlignedChunk, AlignedOperator, Factors, RowCoefficients};
use crate::stream::Step;

struct FitChunk {
    /// f rows computed in this pass (projected coefficients only).
    f: Vec<f32>,
    beta: Vec<f32>,
    align: Vec<RowAlign>,
    errors: ErrorSums,
    zero_rows: u64,
}

/// What the fitting pass has produced for rows `..next_row`.
struct Output {
    next_row: usize,
    /// Projected f (empty when the solver stored f).
    f: Vec<f32>,
    beta: Vec<f32>,
    row_max: Vec<f32>,
    row_shift: Vec<[u32; 2]>,
    errors: ErrorSums,
    zero_rows: u64,
}

impl Output {
    fn new(n: usize, width: usize) -> Self {
        Output {
            next_row: 0,
            f: Vec::new(),
            beta: Vec::with_capacity(n * width),
            row_max: Vec::with_capacity(n),
            row_shift: Vec::with_capacity(n),
            errors: ErrorSums::default(),
            zero_rows: 0,
        }
    }
}

fn f64_array(v: &[f64]) -> Array<'_> {
    Array::F64(Cow::Borrowed(v))
}

/// The fitting pass's record: the factors it works from and its output.
fn record<'a>(factors: &'a Factors, out: &'a Output) -> Record<'a> {
    let e = &out.errors;
    let mut arrays = vec![
        ("g", f64_array(&factors.g)),
        ("h", f64_array(&factors.h)),
        ("f", Array::F32(Cow::Borrowed(&out.f))),
        ("beta", Array::F32(Cow::Borrowed(&out.beta))),
        ("row_max", Array::F32(Cow::Borrowed(&out.row_max))),
        (
            "row_shift",
            Array::U32(Cow::Owned(
                out.row_shift.iter().flatten().copied().collect(),
            )),
        ),
        (
            "errors",
            Array::F64(Cow::Owned(vec![e.sse, e.sumsq, e.data_max, e.max_abs_err])),
        ),
    ];
    if let RowCoefficients::Stored(f) = &factors.coefficients {
        arrays.push(("f_stored", f64_array(f)));
    }
    Record {
        stage: crate::checkpoint::Stage::Fit,
        meta: json!({
            "next_row": out.next_row,
            "zero_rows": out.zero_rows,
            "stored": matches!(factors.coefficients, RowCoefficients::Stored(_)),
            "report": factors.report,
        }),
        arrays,
    }
}

/// Reads a record of stage `fit`: the factors, and the output so far.
fn load(
    mut r: Loaded,
    op: &AlignedOperator<'_>,
    opts: &CompressOptions,
    channels: usize,
) -> Result<(Factors, Output)> {
    let (n, k, t) = (op.rows(), op.cols(), opts.terms);
    let width = channels * (opts.degree + 1);
    let next_row = r.row("next_row", n, op.chunk_rows())?;
    let stored: bool = r.meta("stored")?;
    let factors = Factors {
        terms: t,
        rows: n,
        offsets: k,
        coefficients: if stored {
            RowCoefficients::Stored(r.f64s("f_stored", n * t)?)
        } else {
            RowCoefficients::Project
        },
        g: r.f64s("g", t)?,
        h: r.f64s("h", t * k)?,
        report: r.meta("report")?,
    };
    let e = r.f64s("errors", 4)?;
    let shifts = r.u32s("row_shift", next_row * 2)?;
    let mut out = Output::new(n, width);
    out.next_row = next_row;
    out.f = r.f32s("f", if stored { 0 } else { next_row * t })?;
    out.beta = r.f32s("beta", next_row * width)?;
    out.row_max = r.f32s("row_max", next_row)?;
    out.row_shift = shifts.chunks_exact(2).map(|s| [s[0], s[1]]).collect();
    out.errors = ErrorSums {
        sse: e[0],
        sumsq: e[1],
        data_max: e[2],
        max_abs_err: e[3],
    };
    out.zero_rows = r.meta("zero_rows")?;
    Ok((factors, out))
}

/// The factors of a checkpoint taken in the fitting pass, and the rest of
/// its record for [`fit_colours`].
pub fn resume_factors(
    r: Loaded,
    op: &AlignedOperator<'_>,
    opts: &CompressOptions,
    channels: usize,
) -> Result<(Factors, Resumed)> {
    let (factors, out) = load(r, op, opts, channels)?;
    Ok((factors, Resumed(out)))
}

/// The output of an interrupted fitting pass.
pub struct Resumed(Output);

/// Runs the fitting pass and assembles the model, checkpointing through
/// `ckpt`, continuing `resumed` if given.
pub fn fit_colours(
    op: &AlignedOperator<'_>,
    factors: Factors,
    opts: &CompressOptions,
    source: &dyn RowSource,
    ckpt: &Checkpointer,
    resumed: Option<Resumed>,
) -> Result<Model> {
    op.progress().stage("colour regression");
    let shape = source.shape();
    let (n, k, c, np, t) = (
        shape.rows(),
        shape.offsets(),
        shape.channels(),
        opts.degree + 1,
        opts.terms,
    );
    let stored: Option<Vec<f32>> = match &factors.coefficients {
        RowCoefficients::Stored(f) => Some(f.iter().map(|&x| x as f32).collect()),
        RowCoefficients::Project => None,
    };
    let h32: Vec<f32> = factors.h.iter().map(|&x| x as f32).collect();
    let terms = Terms::new(t, k, &h32, &factors.g);
    let inv_g: Vec<f64> = factors
        .g
        .iter()
        .map(|&g| if g > 0.0 { 1.0 / g } else { 0.0 })
        .collect();
    let h_mat = MatRef::from_row_major_slice(&factors.h, t, k);
    let aligner = *op.aligner();
    let mut out = match resumed {
        Some(Resumed(out)) => out,
        None => {
            let out = Output::new(n, c * np);
            // the factorization is a unit of its own
            ckpt.unit(op.counts(), || record(&factors, &out))?;
            out
        }
    };
    let pass = FitPass {
        terms: &terms,
        inv_g: &inv_g,
        h: h_mat,
        aligner,
        stored: stored.as_deref(),
        dims: (k, c, t),
        degree: opts.degree,
    };
    op.pass_from(
        out.next_row,
        |chunk| pass.chunk(&chunk),
        |step| match step {
            Step::Chunk(chunk) => {
                out.f.extend_from_slice(&chunk.f);
                out.beta.extend_from_slice(&chunk.beta);
                for a in &chunk.align {
                    out.row_max.push(a.max);
                    out.row_shift.push(a.shift);
                }
                out.errors.merge(&chunk.errors);
                out.zero_rows += chunk.zero_rows;
                Ok(())
            }
            Step::BlockEnd { next_row } => {
                out.next_row = next_row;
                ckpt.unit(op.counts(), || record(&factors, &out))
            }
        },
    )?;
    let fit = out
        .errors
        .stats(shape.element_count().unwrap_or(1), out.zero_rows);
    let header = Header {
        terms: t,
        degree: opts.degree,
        shift: opts.shift,
        ..Header::new(
            Method::Tucker,
            shape,
            source.fingerprint(),
            factors.report,
            op.passes(),
            fit,
        )
    };
    Model::from_parts(
        header,
        Parts {
            row_max: out.row_max,
            row_shift: out.row_shift,
            f: stored.unwrap_or(out.f),
            g: factors.g,
            h: h32,
            beta: out.beta,
        },
    )
}

/// The fitting pass's per-chunk work, with what every chunk shares.
struct FitPass<'a> {
    terms: &'a Terms,
    /// 1 / g_j (0 for a zero term), to turn projections into f.
    inv_g: &'a [f64],
    h: MatRef<'a, f64>,
    aligner: Aligner,
    /// f as the solver left it, or None: projected here.
    stored: Option<&'a [f32]>,
    /// (offsets, channels, terms)
    dims: (usize, usize, usize),
    degree: usize,
}

impl FitPass<'_> {
    /// f of the chunk's rows: projections for the whole chunk at once,
    /// P = A H^T (rows x T), scaled by 1/g; empty when f is stored.
    fn projected(&self, chunk: &AlignedChunk<'_>) -> Vec<f32> {
        let (k, _, t) = self.dims;
        let rows = chunk.rows();
        if self.stored.is_some() {
            Vec::new()
        } else {
            let mut proj = vec![0.0f64; rows * t];
            let a = MatRef::from_row_major_slice(&chunk.aligned, rows, k);
            let p = MatMut::from_row_major_slice_mut(&mut proj, rows, t);
            faer::linalg::matmul::matmul(p, Accum::Replace, a, self.h.transpose(), 1.0, Par::Seq);
            proj.chunks_exact(t.max(1))
                .flat_map(|r| r.iter().zip(self.inv_g).map(|(p, ig)| (p * ig) as f32))
                .collect()
        }
    }

    /// Every row of a chunk: its mean from the terms, the colour fit, the
    /// row reconstructed as the file decodes it and its error.
    fn chunk(&self, chunk: &AlignedChunk<'_>) -> Result<FitChunk> {
        let (k, c, t) = self.dims;
        let np = self.degree + 1;
        let rows = chunk.rows();
        let f_chunk = self.projected(chunk);
        let mut out = FitChunk {
            f: f_chunk,
            beta: vec![0.0; rows * c * np],
            align: chunk.align.to_vec(),
            errors: ErrorSums::default(),
            zero_rows: 0,
        };
        let mut scratch = RowScratch::new(k, self.degree);
        let mut targets = vec![0.0f64; k * c];
        let mut recon = vec![0.0f32; k * c];
        let mut fitter = RowFitter::new(k, c, self.degree);
        let mut fitted = vec![0.0f64; c * np];
        for r in 0..rows {
            let row = chunk.first_row + r;
            let raw = &chunk.raw[r * k * c..(r + 1) * k * c];
            let align = chunk.align[r];
            let b = &mut out.beta[r * c * np..(r + 1) * c * np];
            if align.is_zero() {
                out.zero_rows += 1;
                if !out.f.is_empty() {
                    out.f[r * t..(r + 1) * t].fill(0.0);
                }
            } else {
                let f_row = match &self.stored {
                    Some(f) => &f[row * t..(row + 1) * t],
                    None => &out.f[r * t..(r + 1) * t],
                };
                self.terms.mean_row(f_row, &mut scratch.mean);
                let inv = 1.0 / align.max as f64;
                self.aligner
                    .gather_scaled(align.shift, raw, c, inv, &mut targets);
                fitter.fit(&scratch.mean, &targets, &mut fitted)?;
                for (dst, src) in b.iter_mut().zip(&fitted) {
                    *dst = *src as f32;
                }
            }
            colour_row(&self.aligner, align, b, c, &mut scratch, &mut recon);
            out.errors.add_row(raw, &recon);
        }
        Ok(out)
    }
}
