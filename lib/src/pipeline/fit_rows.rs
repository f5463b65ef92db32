//! The fitting pass's work on rows: per row, the mean from the terms, the
//! colour fit, the row reconstructed exactly as the file decodes it and
//! its error; quantized, each row's codes, held to its own bound with
//! finer steps of its own where the file's would cost it more. The pass
//! ([`super::fit_pass`]) runs it over every chunk; the step chooser
//! ([`super::quantize`]) over a sample of rows.

use faer::{Accum, MatMut, MatRef, Par};

use super::exit_fit::{Band, Projector};
use super::steps::Quantizer;
use crate::dataset::RowSource;
use crate::error::Result;
use crate::fit::RowFitter;
use crate::metrics::ErrorSums;
use crate::model::reconstruct::{RowScratch, Terms, colour_row};
use crate::preprocess::{Aligner, RowAlign};
use crate::quant::{Codes, dequant};
use crate::solve::AlignedChunk;

/// What the rows of one chunk (or sample piece) give.
pub(super) struct FitChunk {
    /// f rows computed in this pass (projected coefficients, or the
    /// quantized values of every row's).
    pub f: Vec<f32>,
    pub beta: Vec<f32>,
    /// Each row's maximum (as quantized) and shift.
    pub align: Vec<RowAlign>,
    /// The error of what the file holds...
    pub errors: ErrorSums,
    /// ...and, quantizing, of the same fit unquantized.
    pub errors0: ErrorSums,
    pub zero_rows: u64,
    /// Quantizing: the codes of `align`'s maxima, of f and of beta...
    pub codes: Codes,
    /// ...and the largest magnitudes of f and beta in Rd units (the values
    /// the codes round), to notice a code saturating.
    pub extremes: [f64; 2],
    /// Quantizing: rows given finer steps than the file's, and rows whose
    /// error no step of theirs brought within the budget.
    pub refined: u64,
    pub unmet: u64,
    /// Unquantized, with [`FitPass::per_row`]: each row's (squared error,
    /// sum of squares) and the mean square slope of its colours in x
    /// ([`crate::fit::poly::mean_square_slope`]), for the choice of steps
    /// on a sample.
    pub row_errors: Vec<(f64, f64)>,
    pub row_slopes: Vec<f64>,
    /// With [`FitPass::keep_recon`]: every row as the file decodes it
    /// (rows x K·C).
    pub recon: Vec<f32>,
    /// With [`FitPass::exit`]: the rows' errors scattered onto the exit
    /// points their windows reach.
    pub exit: Option<Band>,
}

/// The fitting pass's per-chunk work, with what every chunk shares.
#[derive(Clone, Copy)]
pub(super) struct FitPass<'a> {
    pub terms: &'a Terms,
    /// 1 / g_j (0 for a zero term), to turn projections into f.
    pub inv_g: &'a [f64],
    pub h: MatRef<'a, f64>,
    pub aligner: Aligner,
    /// f as the solver left it, or None: projected here.
    pub stored: Option<&'a [f32]>,
    /// (offsets, channels, terms)
    pub dims: (usize, usize, usize),
    pub degree: usize,
    /// Quantizing: the steps and the quantized terms...
    pub quant: Option<&'a Quantizer>,
    /// ...and the fraction of each row's unquantized error its
    /// quantization may add.
    pub budget: f64,
    /// Unquantized: whether to keep each row's figures (`row_errors`,
    /// `row_slopes`: the step chooser's sample wants them, the pass not).
    pub per_row: bool,
    /// Whether to keep every row's reconstruction (`recon`: the exit
    /// terms' early basis wants it).
    pub keep_recon: bool,
    /// With exit terms: v, onto which the pass projects every row's error
    /// as the exit terms' projection pass would (so that pass is not
    /// made); only for a pass's chunks of consecutive rows.
    pub exit: Option<Projector<'a>>,
}

/// Per-row work space of the fitting pass.
struct Work {
    scratch: RowScratch,
    targets: Vec<f64>,
    recon: Vec<f32>,
    fitter: RowFitter,
    fitted: Vec<f64>,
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

    /// The rows `rows` of `source`, whose values are `raw` (in that
    /// order), aligned and fitted: a sample's rows, outside a pass.
    pub(super) fn fit_raw(
        &self,
        source: &dyn RowSource,
        rows: &[usize],
        raw: &[f32],
    ) -> Result<FitChunk> {
        let shape = source.shape();
        let (k, len) = (shape.offsets(), shape.row_len());
        let mut aligned = vec![0.0f64; rows.len() * k];
        let mut align = Vec::with_capacity(rows.len());
        let mut mean = vec![0.0f64; k];
        let name = || source.name();
        for (i, &row) in rows.iter().enumerate() {
            align.push(self.aligner.align(
                &name,
                shape.row_coords(row),
                &raw[i * len..(i + 1) * len],
                &mut mean,
                &mut aligned[i * k..(i + 1) * k],
            )?);
        }
        let chunk = AlignedChunk {
            first_row: 0,
            aligned,
            align: &align,
            raw,
        };
        // a sample's rows are not a pass's: nothing is projected
        let pass = FitPass {
            exit: None,
            ..*self
        };
        pass.rows(&chunk, &|r| rows[r])
    }

    /// The rows `rows` of `source` read one by one, then [`FitPass::fit_raw`];
    /// returns their values too.
    pub(super) fn fit_read(
        &self,
        source: &dyn RowSource,
        rows: &[usize],
    ) -> Result<(Vec<f32>, FitChunk)> {
        let len = source.shape().row_len();
        let mut raw = vec![0.0f32; rows.len() * len];
        for (i, &row) in rows.iter().enumerate() {
            source.read_rows(row, &mut raw[i * len..(i + 1) * len])?;
        }
        let fitted = self.fit_raw(source, rows, &raw)?;
        Ok((raw, fitted))
    }

    /// Every row of a chunk of consecutive rows.
    pub(super) fn chunk(&self, chunk: &AlignedChunk<'_>) -> Result<FitChunk> {
        let first = chunk.first_row;
        self.rows(chunk, &|r| first + r)
    }

    /// Every row of `chunk` (whose row `r` is the dataset's row `row_of(r)`):
    /// its mean from the terms, the colour fit, the row reconstructed as
    /// the file decodes it and its error; quantized, if quantizing.
    pub(super) fn rows(
        &self,
        chunk: &AlignedChunk<'_>,
        row_of: &dyn Fn(usize) -> usize,
    ) -> Result<FitChunk> {
        let (k, c, t) = self.dims;
        let np = self.degree + 1;
        let rows = chunk.rows();
        let projected = self.projected(chunk);
        let mut out = FitChunk {
            f: Vec::new(),
            beta: vec![0.0; rows * c * np],
            align: chunk.align.to_vec(),
            errors: ErrorSums::default(),
            errors0: ErrorSums::default(),
            zero_rows: 0,
            codes: Codes::default(),
            extremes: [0.0; 2],
            refined: 0,
            unmet: 0,
            row_errors: Vec::new(),
            row_slopes: Vec::new(),
            recon: Vec::new(),
            exit: None,
        };
        let mut scatter = self.exit.as_ref().map(|p| p.chunk(row_of(0), chunk.raw));
        let mut w = Work {
            scratch: RowScratch::new(k, self.degree),
            targets: vec![0.0f64; k * c],
            recon: vec![0.0f32; k * c],
            fitter: RowFitter::new(k, c, self.degree),
            fitted: vec![0.0f64; c * np],
        };
        if self.quant.is_some() {
            out.f = vec![0.0; rows * t];
            out.codes.f = vec![0; rows * t];
            out.codes.beta = vec![0; rows * c * np];
            out.codes.row_max = vec![0; rows];
            out.codes.row_exp = vec![0; rows];
        }
        for r in 0..rows {
            let raw = &chunk.raw[r * k * c..(r + 1) * k * c];
            let align = chunk.align[r];
            if align.is_zero() {
                out.zero_rows += 1;
            }
            let f_row: &[f32] = match (&self.stored, align.is_zero()) {
                (_, true) => &[],
                (Some(f), false) => &f[row_of(r) * t..(row_of(r) + 1) * t],
                (None, false) => &projected[r * t..(r + 1) * t],
            };
            match self.quant {
                None => {
                    let b = &mut out.beta[r * c * np..(r + 1) * c * np];
                    self.fit_row(raw, align, f_row, &mut w, b)?;
                    let sums = out.errors.add_row(raw, &w.recon);
                    if let Some(scatter) = scatter.as_mut() {
                        scatter.push(row_of(r), &w.recon, sums.0);
                    }
                    if self.keep_recon {
                        out.recon.extend_from_slice(&w.recon);
                    }
                    if self.per_row {
                        out.row_errors.push(sums);
                        let slope = if align.is_zero() {
                            0.0
                        } else {
                            crate::fit::poly::mean_square_slope(&w.scratch.mean, b, c)
                        };
                        out.row_slopes.push(slope);
                    }
                }
                Some(q) => {
                    let rc = r * c * np..(r + 1) * c * np;
                    let row = RowOut {
                        max_code: &mut out.codes.row_max[r],
                        exponent: &mut out.codes.row_exp[r],
                        f_codes: &mut out.codes.f[r * t..(r + 1) * t],
                        beta_codes: &mut out.codes.beta[rc.clone()],
                        f: &mut out.f[r * t..(r + 1) * t],
                        beta: &mut out.beta[rc],
                        extremes: &mut out.extremes,
                    };
                    let fitted = self.fit_row_quantized(raw, align, f_row, q, &mut w, row)?;
                    out.align[r] = fitted.align;
                    out.errors0.sse += fitted.sse0;
                    out.refined += (out.codes.row_exp[r] > 0) as u64;
                    out.unmet += (!fitted.met) as u64;
                    let (sse, _) = out.errors.add_row(raw, &w.recon);
                    if let Some(scatter) = scatter.as_mut() {
                        scatter.push(row_of(r), &w.recon, sse);
                    }
                    if self.keep_recon {
                        out.recon.extend_from_slice(&w.recon);
                    }
                }
            }
        }
        out.exit = scatter.map(|s| s.finish());
        if self.quant.is_some() {
            out.errors0.sumsq = out.errors.sumsq;
            out.errors0.data_max = out.errors.data_max;
        }
        if self.quant.is_none() && self.stored.is_none() {
            out.f = projected;
            for (r, a) in chunk.align.iter().enumerate() {
                if a.is_zero() {
                    out.f[r * t..(r + 1) * t].fill(0.0);
                }
            }
        }
        Ok(out)
    }

    /// One row, unquantized: the colour coefficients into `beta`, the
    /// reconstruction into `w.recon`.
    fn fit_row(
        &self,
        raw: &[f32],
        align: RowAlign,
        f_row: &[f32],
        w: &mut Work,
        beta: &mut [f32],
    ) -> Result<()> {
        let c = self.dims.1;
        if !align.is_zero() {
            self.terms.mean_row(f_row, &mut w.scratch.mean);
            let inv = 1.0 / align.max as f64;
            self.aligner
                .gather_scaled(align.shift, raw, c, inv, &mut w.targets);
            w.fitter.fit(&w.scratch.mean, &w.targets, &mut w.fitted)?;
            for (dst, src) in beta.iter_mut().zip(&w.fitted) {
                *dst = *src as f32;
            }
        } else {
            beta.fill(0.0);
        }
        colour_row(&self.aligner, align, beta, c, &mut w.scratch, &mut w.recon);
        Ok(())
    }

    /// One row, quantized: the maximum rounded to its code, f to its codes,
    /// the colours fitted against the mean those reconstruct and rounded
    /// to theirs; codes and values into `out`, the reconstruction into
    /// `w.recon`.
    ///
    /// The row keeps a promise of its own: the same row fitted
    /// unquantized has squared error sse0 (from that fit's least-squares
    /// residual, [`RowFitter::fit`]: the error of its f32 coefficients,
    /// exactly, so the unquantized row is never reconstructed), and the
    /// quantized row may add at most `Steps::row_slack` ([`ROW_SLACK`](super::steps::ROW_SLACK) in
    /// a first pass) × `budget` × (sse0 +
    /// the f32 rounding floor of its values, [`FLOOR`]; and at least a
    /// sixteenth of the sample's median relative error,
    /// `Steps::row_relative_floor`). Where the
    /// file's steps add more, the row's steps are made finer by a power
    /// of two, 2^-e (its exponent e, the file's `row_exp`), with the
    /// smallest e that meets the bound: e = 1, 2, 4, ... then bisection,
    /// up to the e at which its codes hold 2^-24 of its largest value
    /// (finer keeps no more than f32 has). A row that no e brings within
    /// its bound (the shared h costs it) is counted as unmet. The file's
    /// total is the pass's business ([`fit_colours`]).
    fn fit_row_quantized(
        &self,
        raw: &[f32],
        align: RowAlign,
        f_row: &[f32],
        q: &Quantizer,
        w: &mut Work,
        out: RowOut<'_>,
    ) -> Result<RowFitted> {
        let c = self.dims.1;
        *out.max_code = dequant::row_max_code(align.max);
        let m = dequant::row_max_value(*out.max_code);
        let qa = RowAlign {
            max: m,
            shift: align.shift,
        };
        *out.exponent = 0;
        if align.is_zero() {
            out.f_codes.fill(0);
            out.beta_codes.fill(0);
            out.f.fill(0.0);
            out.beta.fill(0.0);
            colour_row(&self.aligner, qa, out.beta, c, &mut w.scratch, &mut w.recon);
            let sse0 = crate::metrics::sum_of_squares(raw);
            return Ok(RowFitted {
                align: qa,
                sse0,
                met: true,
            });
        }
        // the f32 file's fit of this row, exactly: its mean, its targets,
        // so its f32 coefficients
        let max = align.max as f64;
        self.terms.mean_row(f_row, &mut w.scratch.mean);
        self.aligner
            .gather_scaled(align.shift, raw, c, 1.0 / max, &mut w.targets);
        let misfit = w.fitter.fit(&w.scratch.mean, &w.targets, &mut w.fitted)?;
        let sse0 = misfit * max * max;
        let sumsq = crate::metrics::sum_of_squares(raw);
        let own = sse0.max(q.steps.row_relative_floor * sumsq) + sumsq * FLOOR;
        let bound = sse0 + q.steps.row_slack * self.budget * own;
        let mut row = out;
        let sse = self.quantize_row_at(0, raw, align, f_row, m, q, w, &mut row, true)?;
        if sse <= bound {
            return Ok(RowFitted {
                align: qa,
                sse0,
                met: true,
            });
        }
        // finer steps for this row alone
        let top = self.finest_exponent(f_row, align, m, q, &w.fitted);
        let mut best = (sse, 0u32);
        let mut failed = 0u32;
        let mut passed: Option<u32> = None;
        let mut e = 1u32;
        while e <= top {
            let sse = self.quantize_row_at(e, raw, align, f_row, m, q, w, &mut row, false)?;
            if sse < best.0 {
                best = (sse, e);
            }
            if sse <= bound {
                passed = Some(e);
                break;
            }
            failed = e;
            e = if e == top { top + 1 } else { (e * 2).min(top) };
        }
        if let Some(mut hi) = passed {
            // the smallest passing exponent between the last failing one
            // and the first passing one
            let mut lo = failed;
            while hi - lo > 1 {
                let mid = lo + (hi - lo) / 2;
                let sse = self.quantize_row_at(mid, raw, align, f_row, m, q, w, &mut row, false)?;
                if sse <= bound {
                    hi = mid;
                } else {
                    lo = mid;
                }
            }
            best = (0.0, hi);
        }
        // the chosen exponent's codes and reconstruction (the last one
        // computed may be another)
        self.quantize_row_at(best.1, raw, align, f_row, m, q, w, &mut row, false)?;
        Ok(RowFitted {
            align: qa,
            sse0,
            met: passed.is_some(),
        })
    }

    /// The exponent beyond which a row's finer steps keep nothing f32
    /// does not: its f and beta codes then hold 2^-24 of the row's largest
    /// f and beta (in Rd units; `beta` the row's last fit).
    fn finest_exponent(
        &self,
        f_row: &[f32],
        align: RowAlign,
        m: f32,
        q: &Quantizer,
        beta: &[f64],
    ) -> u32 {
        let f_max = f_row
            .iter()
            .zip(&q.terms.g)
            .map(|(&f, g)| (g * f as f64 * align.max as f64).abs())
            .fold(0.0, f64::max);
        let b_max = beta
            .iter()
            .map(|b| (b * m as f64).abs())
            .fold(0.0, f64::max);
        let exponent = |step: f64, max: f64| {
            let floor = max * super::steps::PRECISION;
            if floor > 0.0 && step > floor {
                (step / floor).log2().ceil() as u32
            } else {
                0
            }
        };
        exponent(q.steps.f, f_max)
            .max(exponent(q.steps.beta, b_max))
            .clamp(1, crate::quant::ROW_EXP_LIMIT)
    }

    /// Quantizes one row with its f and beta steps 2^-e of the file's:
    /// f to its codes, the colours fitted against the mean they
    /// reconstruct (judged after rounding to beta's codes:
    /// [`RowFitter::fit_rounded`]) and rounded; codes and values into
    /// `row`, the reconstruction into `w.recon`. Returns the row's squared
    /// error. `record` notes the magnitudes the codes round (at the file's
    /// own steps, e = 0).
    #[allow(clippy::too_many_arguments)]
    fn quantize_row_at(
        &self,
        e: u32,
        raw: &[f32],
        align: RowAlign,
        f_row: &[f32],
        m: f32,
        q: &Quantizer,
        w: &mut Work,
        row: &mut RowOut<'_>,
        record: bool,
    ) -> Result<f64> {
        let c = self.dims.1;
        let f_step = dequant::refined(q.steps.f, e);
        let beta_step = dequant::refined(q.steps.beta, e);
        *row.exponent = e;
        for (j, (&f, g)) in f_row.iter().zip(&q.terms.g).enumerate() {
            let v = g * f as f64 * align.max as f64;
            if record {
                row.extremes[0] = row.extremes[0].max(v.abs());
            }
            row.f_codes[j] = dequant::code(v, f_step);
            row.f[j] = dequant::f_value(row.f_codes[j], f_step, m, *g);
        }
        q.terms.mean_row(row.f, &mut w.scratch.mean);
        self.aligner
            .gather_scaled(align.shift, raw, c, 1.0 / m as f64, &mut w.targets);
        let mf = m as f64;
        let round =
            |b: f64| dequant::beta_value(dequant::code(b * mf, beta_step), beta_step, m) as f64;
        w.fitter.fit_rounded(
            &w.scratch.mean,
            &w.targets,
            &mut w.fitted,
            &round,
            self.budget,
        )?;
        let coded = row.beta_codes.iter_mut().zip(row.beta.iter_mut());
        for ((code, b), &v) in coded.zip(&w.fitted) {
            if record {
                row.extremes[1] = row.extremes[1].max((v * mf).abs());
            }
            *code = dequant::code(v * mf, beta_step);
            *b = dequant::beta_value(*code, beta_step, m);
        }
        let qa = RowAlign {
            max: m,
            shift: align.shift,
        };
        colour_row(&self.aligner, qa, row.beta, c, &mut w.scratch, &mut w.recon);
        Ok(crate::metrics::squared_error(raw, &w.recon))
    }
}

/// The f32 rounding floor of a row's values, as a fraction of their sum
/// of squares: 2^-46 (each f32 value is within 2^-24 of its own
/// magnitude; twice that, squared). A row fitted exactly is held to this,
/// not to 0.
pub(super) const FLOOR: f64 = 1.0 / (1u64 << 46) as f64;

/// What one quantized row's fit reports.
struct RowFitted {
    /// Its alignment with the quantized maximum.
    align: RowAlign,
    /// The squared error of the same row fitted unquantized.
    sse0: f64,
    /// Whether its error met the budget.
    met: bool,
}

/// Where one quantized row's codes and values go, and the largest
/// magnitudes seen so far.
struct RowOut<'a> {
    max_code: &'a mut u32,
    exponent: &'a mut u32,
    f_codes: &'a mut [i32],
    beta_codes: &'a mut [i32],
    f: &'a mut [f32],
    beta: &'a mut [f32],
    extremes: &'a mut [f64; 2],
}
