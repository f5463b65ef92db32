//! The sweep pass's per-chunk work: for every row, the mean built term by
//! term; at each swept T one QR serving every swept P; each candidate's
//! row reconstructed as its file decodes and its error summed (or, for a
//! target run, the least-squares residual, on the rows of its
//! [`RowSample`]); per-row costs measured on the first chunk's sample rows.

use std::time::Instant;

use faer::{Accum, MatMut, MatRef, Par};

use crate::error::Result;
use crate::fit::RowFitter;
use crate::metrics::ErrorSums;
use crate::model::reconstruct::{RowScratch, Terms, colour_row};
use crate::preprocess::RowAlign;
use crate::solve::{AlignedChunk, AlignedOperator, Factors, RowCoefficients};

use super::sample::RowSample;

/// Sample rows per candidate for the per-row costs.
const SAMPLE_ROWS: usize = 64;
/// Timings of each candidate's sample, the least kept.
const TIMINGS: usize = 3;

/// What one chunk contributes, per candidate in (T, P) order.
pub(super) struct SweepChunk {
    pub f: Vec<f32>,
    pub align: Vec<RowAlign>,
    /// Per candidate, the colour coefficients of the chunk's rows in the
    /// size sample (every row where every row is measured).
    pub betas: Vec<Vec<f32>>,
    /// Those rows (indices into the dataset), in order.
    pub drawn: Vec<usize>,
    /// Per candidate: the error sums (a drawn row's squared error counted
    /// for its stratum), and the sum of the drawn rows' squared errors and
    /// of their squares (for the estimate's spread).
    pub errors: Vec<ErrorSums>,
    pub moments: Vec<[f64; 2]>,
    /// The sum of the drawn rows' squared weights.
    pub weight_sq: f64,
    pub zero_rows: u64,
    /// Seconds spent on candidate work (fits, reconstructions, errors).
    pub busy: f64,
    /// Per candidate (fit, decode) seconds per row, measured on this chunk's
    /// sample rows (the first chunk only).
    pub costs: Option<(usize, Vec<(f64, f64)>)>,
}

/// The sweep pass's per-chunk work.
pub(super) struct SweepPass<'a> {
    pub op: &'a AlignedOperator<'a>,
    pub factors: &'a Factors,
    pub terms: &'a [usize],
    pub degrees: &'a [usize],
    /// Reconstruct and measure each candidate (else: its residual).
    pub exact: bool,
    /// The rows whose candidates are fitted (every row where `exact`).
    pub sample: RowSample,
}

impl SweepPass<'_> {
    /// One chunk of the sweep pass. (One function of ~130 lines: the
    /// per-row loop builds the mean term by term and fits, reconstructs and
    /// measures every candidate at each T from the same scratch buffers, in
    /// the order that makes each candidate bit-identical to `compress`; the
    /// per-row costs are in `row_costs`.)
    pub(super) fn chunk(
        &self,
        chunk: &AlignedChunk<'_>,
        model_terms: &Terms,
    ) -> Result<SweepChunk> {
        let (k, t_max) = (self.op.cols(), self.factors.terms);
        let rows = chunk.rows();
        let c = chunk.raw.len() / (rows * k).max(1);
        let p_max = *self.degrees.last().expect("degrees checked");
        let aligner = self.op.aligner();
        // f exactly as the fitting pass computes it: stored, or projected
        // for the whole chunk with one GEMM.
        let f_chunk: Vec<f32> = match &self.factors.coefficients {
            RowCoefficients::Stored(f) => f
                [chunk.first_row * t_max..(chunk.first_row + rows) * t_max]
                .iter()
                .map(|&x| x as f32)
                .collect(),
            RowCoefficients::Project => {
                let inv_g: Vec<f64> = self
                    .factors
                    .g
                    .iter()
                    .map(|&g| if g > 0.0 { 1.0 / g } else { 0.0 })
                    .collect();
                let mut proj = vec![0.0f64; rows * t_max];
                let a = MatRef::from_row_major_slice(&chunk.aligned, rows, k);
                let h = MatRef::from_row_major_slice(&self.factors.h, t_max, k);
                let p = MatMut::from_row_major_slice_mut(&mut proj, rows, t_max);
                faer::linalg::matmul::matmul(p, Accum::Replace, a, h.transpose(), 1.0, Par::Seq);
                proj.chunks_exact(t_max)
                    .flat_map(|r| r.iter().zip(&inv_g).map(|(p, ig)| (p * ig) as f32))
                    .collect()
            }
        };
        let ncand = self.terms.len() * self.degrees.len();
        let weights: Vec<usize> = (0..rows)
            .map(|r| self.sample.weight(chunk.first_row + r))
            .collect();
        let sized: Vec<bool> = (0..rows)
            .map(|r| self.sample.sized(chunk.first_row + r))
            .collect();
        let drawn: Vec<usize> = (0..rows)
            .filter(|&r| sized[r])
            .map(|r| chunk.first_row + r)
            .collect();
        let mut out = SweepChunk {
            f: match self.factors.coefficients {
                RowCoefficients::Stored(_) => Vec::new(),
                RowCoefficients::Project => f_chunk.clone(),
            },
            align: chunk.align.to_vec(),
            betas: self
                .terms
                .iter()
                .flat_map(|_| {
                    self.degrees
                        .iter()
                        .map(|p| vec![0.0f32; drawn.len() * c * (p + 1)])
                })
                .collect(),
            drawn,
            errors: vec![ErrorSums::default(); ncand],
            moments: vec![[0.0; 2]; ncand],
            weight_sq: 0.0,
            zero_rows: 0,
            busy: 0.0,
            costs: None,
        };
        let busy_start = Instant::now();
        let mut scratch = RowScratch::new(k, p_max);
        let mut targets = vec![0.0f64; k * c];
        let mut recon = vec![0.0f32; k * c];
        let mut fitter = RowFitter::new(k, c, p_max);
        let mut fitted = vec![0.0f64; c * (p_max + 1)];
        // where the drawn row's coefficients go in `betas`
        let mut slot = 0;
        for r in 0..rows {
            let raw = &chunk.raw[r * k * c..(r + 1) * k * c];
            let align = chunk.align[r];
            let (weight, sized) = (weights[r], sized[r]);
            let at = slot;
            slot += usize::from(sized);
            if weight > 0 {
                out.weight_sq += (weight * weight) as f64;
            }
            if align.is_zero() {
                // no coefficients, no fit: the row decodes to zeros
                out.zero_rows += 1;
                recon.fill(0.0);
                if self.sample.is_all() {
                    for e in &mut out.errors {
                        e.add_row(raw, &recon);
                    }
                    continue;
                }
                let mut row = ErrorSums::default();
                let (row_sse, _) = row.add_row(raw, &recon);
                for (e, m) in out.errors.iter_mut().zip(&mut out.moments) {
                    add_weighted(e, m, row_sse, weight, row.sumsq, row.data_max);
                }
                continue;
            }
            let f_row = &f_chunk[r * t_max..(r + 1) * t_max];
            let (row_sq, row_max) = if self.exact {
                (0.0, 0.0)
            } else {
                let mut data = ErrorSums::default();
                data.add_row(raw, raw);
                (data.sumsq, data.data_max)
            };
            if weight == 0 && !sized {
                // not drawn: the data's sums are still every row's
                for (e, m) in out.errors.iter_mut().zip(&mut out.moments) {
                    add_weighted(e, m, 0.0, 0, row_sq, row_max);
                }
                continue;
            }
            let inv = 1.0 / align.max as f64;
            aligner.gather_scaled(align.shift, raw, c, inv, &mut targets);
            // the mean built term by term: at each T, the very sums
            // `Terms::mean_row` makes with T terms
            scratch.mean.fill(0.0);
            let mut done = 0;
            let mut cand = 0;
            for &t in self.terms {
                for j in done..t {
                    let coef = model_terms.g[j] * f_row[j] as f64;
                    if coef != 0.0 {
                        let h = &model_terms.h[j * k..(j + 1) * k];
                        for (o, &hk) in scratch.mean.iter_mut().zip(h) {
                            *o += coef * hk;
                        }
                    }
                }
                done = t;
                fitter.factor(&scratch.mean, &targets);
                for &p in self.degrees {
                    let np = p + 1;
                    let b = &mut fitted[..c * np];
                    let misfit = fitter.solve(p, b)?;
                    if sized {
                        let dst = &mut out.betas[cand][at * c * np..(at + 1) * c * np];
                        for (d, s) in dst.iter_mut().zip(b.iter()) {
                            *d = *s as f32;
                        }
                    }
                    let e = &mut out.errors[cand];
                    if self.exact {
                        let dst = &out.betas[cand][at * c * np..(at + 1) * c * np];
                        colour_row(aligner, align, dst, c, &mut scratch, &mut recon);
                        e.add_row(raw, &recon);
                    } else {
                        // the residual is in units of the row maximum
                        let scale = align.max as f64;
                        let row_sse = misfit * scale * scale;
                        add_weighted(e, &mut out.moments[cand], row_sse, weight, row_sq, row_max);
                    }
                    cand += 1;
                }
            }
        }
        if chunk.first_row == 0 && self.exact {
            out.costs = Some(self.row_costs(chunk, &f_chunk, model_terms, c)?);
        }
        // candidate work, the cost measurement included: the rest of the
        // pass is what any candidate's fitting pass pays
        out.busy = busy_start.elapsed().as_secs_f64();
        Ok(out)
    }

    /// Seconds per row of each candidate's fitting work as `compress` does
    /// it (mean from scratch, a QR at degree P, reconstruction, error) and
    /// of its reconstruction as `decode` does it, on up to [`SAMPLE_ROWS`]
    /// non-zero rows of this chunk.
    fn row_costs(
        &self,
        chunk: &AlignedChunk<'_>,
        f_chunk: &[f32],
        model_terms: &Terms,
        c: usize,
    ) -> Result<(usize, Vec<(f64, f64)>)> {
        let (k, t_max) = (self.op.cols(), self.factors.terms);
        let aligner = self.op.aligner();
        let sample: Vec<usize> = (0..chunk.rows())
            .filter(|&r| !chunk.align[r].is_zero())
            .take(SAMPLE_ROWS)
            .collect();
        let mut costs = Vec::new();
        let mut targets = vec![0.0f64; k * c];
        let mut recon = vec![0.0f32; k * c];
        for &t in self.terms {
            let terms = Terms {
                terms: t,
                ..model_terms.clone()
            };
            for &p in self.degrees {
                let mut scratch = RowScratch::new(k, p);
                let mut fitter = RowFitter::new(k, c, p);
                let mut fitted = vec![0.0f64; c * (p + 1)];
                let mut beta = vec![0.0f32; c * (p + 1)];
                let mut sums = ErrorSums::default();
                // the least of a few timings: a run preempted once on a
                // shared machine (one measured 87 times another) would
                // otherwise rank the candidates by its noise
                let (mut fit, mut decode) = (f64::INFINITY, f64::INFINITY);
                for _ in 0..TIMINGS {
                    let start = Instant::now();
                    for &r in &sample {
                        let raw = &chunk.raw[r * k * c..(r + 1) * k * c];
                        let align = chunk.align[r];
                        terms.mean_row(&f_chunk[r * t_max..(r + 1) * t_max], &mut scratch.mean);
                        let inv = 1.0 / align.max as f64;
                        aligner.gather_scaled(align.shift, raw, c, inv, &mut targets);
                        fitter.fit(&scratch.mean, &targets, &mut fitted)?;
                        for (d, s) in beta.iter_mut().zip(&fitted) {
                            *d = *s as f32;
                        }
                        colour_row(aligner, align, &beta, c, &mut scratch, &mut recon);
                        sums.add_row(raw, &recon);
                    }
                    fit = fit.min(start.elapsed().as_secs_f64());
                    let start = Instant::now();
                    for &r in &sample {
                        terms.mean_row(&f_chunk[r * t_max..(r + 1) * t_max], &mut scratch.mean);
                        colour_row(aligner, chunk.align[r], &beta, c, &mut scratch, &mut recon);
                        std::hint::black_box(&recon);
                    }
                    decode = decode.min(start.elapsed().as_secs_f64());
                }
                std::hint::black_box(sums);
                let m = sample.len().max(1) as f64;
                costs.push((fit / m, decode / m));
            }
        }
        Ok((sample.len(), costs))
    }
}

/// A row's squared error `row_sse` in a candidate's sums: where it was
/// drawn, counted for its stratum's `weight` rows, with the drawn rows'
/// moments (their spread); the data's sums of squares and maximum
/// (`row_sq`, `row_max`) for every row.
fn add_weighted(
    e: &mut ErrorSums,
    m: &mut [f64; 2],
    row_sse: f64,
    weight: usize,
    row_sq: f64,
    row_max: f64,
) {
    if weight > 0 {
        e.sse += row_sse * weight as f64;
        m[0] += row_sse;
        m[1] += row_sse * row_sse;
    }
    e.sumsq += row_sq;
    e.data_max = e.data_max.max(row_max);
}
