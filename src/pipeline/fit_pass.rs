//! The fitting pass: the last pass of every compression. Per row, it takes
//! the factorization's coefficients (stored by the solver, or projected here
//! with one GEMM per chunk), reconstructs the normalized mean from exactly
//! the f32 values the file will hold, fits the colour coefficients, and
//! measures the stored model's error against the row.

use faer::{Accum, MatMut, MatRef, Par};

use super::CompressOptions;
use crate::dataset::RowSource;
use crate::error::Result;
use crate::fit::RowFitter;
use crate::metrics::ErrorSums;
use crate::model::reconstruct::{RowScratch, Terms, colour_row};
use crate::model::{Header, Model};
use crate::preprocess::RowAlign;
use crate::solve::{AlignedOperator, Factors, RowCoefficients};

struct FitChunk {
    /// f rows computed in this pass (projected coefficients only).
    f: Vec<f32>,
    beta: Vec<f32>,
    align: Vec<RowAlign>,
    errors: ErrorSums,
    zero_rows: u64,
}

/// Runs the fitting pass and assembles the model.
pub fn fit_colours(
    op: &AlignedOperator<'_>,
    factors: Factors,
    opts: &CompressOptions,
    source: &dyn RowSource,
) -> Result<Model> {
    op.progress().set_message("colour regression");
    let shape = source.shape();
    let (n, k, c, np, t) = (
        shape.rows(),
        shape.offsets(),
        shape.channels(),
        opts.degree + 1,
        opts.terms,
    );
    let stored: Option<Vec<f32>> = match factors.coefficients {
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
    let mut f_out: Vec<f32> = Vec::with_capacity(if stored.is_some() { 0 } else { n * t });
    let mut beta = Vec::with_capacity(n * c * np);
    let mut row_max = Vec::with_capacity(n);
    let mut row_shift = Vec::with_capacity(n);
    let mut errors = ErrorSums::default();
    let mut zero_rows = 0u64;
    op.pass(
        |chunk| {
            let rows = chunk.rows();
            // projections for the whole chunk at once: P = A H^T (rows x T)
            let f_chunk: Vec<f32> = if stored.is_some() {
                Vec::new()
            } else {
                let mut proj = vec![0.0f64; rows * t];
                let a = MatRef::from_row_major_slice(&chunk.aligned, rows, k);
                let p = MatMut::from_row_major_slice_mut(&mut proj, rows, t);
                faer::linalg::matmul::matmul(
                    p,
                    Accum::Replace,
                    a,
                    h_mat.transpose(),
                    1.0,
                    Par::Seq,
                );
                proj.chunks_exact(t.max(1))
                    .flat_map(|r| r.iter().zip(&inv_g).map(|(p, ig)| (p * ig) as f32))
                    .collect()
            };
            let mut out = FitChunk {
                f: f_chunk,
                beta: vec![0.0; rows * c * np],
                align: chunk.align.to_vec(),
                errors: ErrorSums::default(),
                zero_rows: 0,
            };
            let mut scratch = RowScratch::new(k, opts.degree);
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
                    if !out.f.is_empty() {
                        out.f[r * t..(r + 1) * t].fill(0.0);
                    }
                } else {
                    let f_row = match &stored {
                        Some(f) => &f[row * t..(row + 1) * t],
                        None => &out.f[r * t..(r + 1) * t],
                    };
                    terms.mean_row(f_row, &mut scratch.mean);
                    let inv = 1.0 / align.max as f64;
                    aligner.for_each_pair(align.shift, |a, o| {
                        for ch in 0..c {
                            targets[a * c + ch] = raw[o * c + ch] as f64 * inv;
                        }
                    });
                    fitter.fit(&scratch.mean, &targets, &mut fitted)?;
                    for (dst, src) in b.iter_mut().zip(&fitted) {
                        *dst = *src as f32;
                    }
                }
                colour_row(&aligner, align, b, c, &mut scratch, &mut recon);
                out.errors.add_row(raw, &recon);
            }
            Ok(out)
        },
        |chunk| {
            f_out.extend_from_slice(&chunk.f);
            beta.extend_from_slice(&chunk.beta);
            for a in &chunk.align {
                row_max.push(a.max);
                row_shift.push(a.shift);
            }
            errors.merge(&chunk.errors);
            zero_rows += chunk.zero_rows;
            Ok(())
        },
    )?;
    let fit = errors.stats(shape.element_count().unwrap_or(1), zero_rows);
    let report = factors.report;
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
        solver: report,
    };
    let f = stored.unwrap_or(f_out);
    Model::from_parts(header, row_max, row_shift, f, factors.g, h32, beta)
}
