//! What a finished sweep answers about each candidate: its fit, its model
//! (assembled from the spilled coefficients), its bytes (encoded once) and
//! its point on the fronts.

use std::fs::File;
use std::io::{Read, Seek, SeekFrom};

use rayon::prelude::*;

use super::super::CompressOptions;
use super::super::compress::Setup;
use super::super::fit_pass::fit_colours;
use super::{Sweep, SweepPoint};
use crate::checkpoint::Checkpointer;
use crate::dataset::RowSource;
use crate::error::{Error, Result};
use crate::model::{Header, Model, Parts, Representation};
use crate::progress::Progress;
use crate::solve::{AlignedOperator, Factors, RowCoefficients, Solver, SolverReport};

/// The first T terms of a solver report.
fn truncated(report: &SolverReport, t: usize) -> SolverReport {
    let mut r = report.clone();
    r.terms.truncate(t);
    r.effective_terms = r.terms.iter().filter(|x| x.sigma > 0.0).count();
    r
}

/// What [`Sweep::with_exit_terms`] fits on a candidate: its quantization
/// budget (None: f32), S, and a search's target RMSE that lets the
/// prediction decide (`exit_fit::Request::decided_near`).
#[derive(Clone, Copy, Debug)]
pub struct ExitCandidate {
    pub budget: Option<f64>,
    pub terms: usize,
    pub decided_near: Option<f64>,
}

impl Sweep {
    /// Candidates, in (T, P) order.
    pub fn len(&self) -> usize {
        self.candidates.len()
    }
    pub fn is_empty(&self) -> bool {
        self.candidates.is_empty()
    }

    /// (T, P) of candidate `i`.
    pub fn params(&self, i: usize) -> (usize, usize) {
        (self.candidates[i].terms, self.candidates[i].degree)
    }

    /// The fit statistics of candidate `i`, as `eval` of its file reports
    /// them (exact sweeps; otherwise up to rounding, and `max_abs_err` is 0;
    /// for a sample of rows, estimated: see [`Self::rmse_within`]).
    pub fn fit(&self, i: usize) -> crate::model::FitStats {
        self.candidates[i]
            .errors
            .stats(self.entries, self.zero_rows)
    }

    /// The rows the candidates were measured on.
    pub fn sample(&self) -> super::RowSample {
        self.sample
    }

    /// Candidate `i`'s RMSE, `z` standard errors of its estimate below and
    /// above it (the RMSE itself twice where every row was measured). The
    /// standard error is that of a simple random sample of the drawn rows,
    /// sqrt(Σ w² × their errors' variance), which a stratified sample's
    /// does not exceed where neighbouring rows' errors are alike.
    pub fn rmse_within(&self, i: usize, z: f64) -> (f64, f64) {
        let cand = &self.candidates[i];
        let sse = cand.errors.sse;
        let spread = match self.sample.is_all() {
            true => 0.0,
            false => {
                let n = self.sample.len().max(2) as f64;
                let [s1, s2] = cand.moments;
                let variance = ((s2 - s1 * s1 / n) / (n - 1.0)).max(0.0);
                (self.weight_sq * variance).sqrt()
            }
        };
        let entries = self.entries.max(1) as f64;
        let rmse = |x: f64| (x.max(0.0) / entries).sqrt();
        (rmse(sse - z * spread), rmse(sse + z * spread))
    }

    /// The solver's seconds a `compress -T T` would spend.
    fn solver_seconds_at(&self, t: usize) -> f64 {
        if self.report.name != "rank1" {
            return self.solver_seconds;
        }
        let total: usize = self.report.terms.iter().map(|x| x.iterations).sum();
        let upto: usize = self.report.terms.iter().take(t).map(|x| x.iterations).sum();
        self.solver_seconds * upto as f64 / total.max(1) as f64
    }

    /// Candidate `i`'s model: the file `compress -T T -P P` would write
    /// (its header's `passes` are this sweep's). A sweep of a sample of
    /// rows has none (its candidates hold the drawn rows' coefficients).
    pub fn model(&self, i: usize) -> Result<Model> {
        if !self.sample.is_all() {
            return Err(Error::Mismatch {
                what: "sweep",
                left: format!("candidates measured on {} sample rows", self.sample.len()),
                right: "a whole model needs every row's coefficients".into(),
            });
        }
        self.assemble(i, None)
    }

    /// Candidate `i`'s model of the sweep's rows (every row), or for a
    /// sample the first `first` rows of its size sample, as a dataset of
    /// one row of lights.
    fn assemble(&self, i: usize, first: Option<usize>) -> Result<Model> {
        let cand = &self.candidates[i];
        let (t, np) = (cand.terms, cand.degree + 1);
        let shape = self.header.shape();
        let (k, c) = (shape.offsets(), shape.channels());
        let n = match self.sample.is_all() {
            true => shape.rows(),
            false => self.drawn.len(),
        };
        // candidate i's part of each chunk's record follows the parts of
        // the candidates before it
        let before: usize = self.candidates[..i].iter().map(|c| c.degree + 1).sum();
        let mut beta_bytes = vec![0u8; n * c * np * 4];
        let mut file = File::open(&self.spill).map_err(|e| Error::io(&self.spill, e))?;
        let mut at = 0;
        for &(offset, rows) in &self.spill_chunks {
            let len = rows * c * np * 4;
            file.seek(SeekFrom::Start(offset + (rows * c * before * 4) as u64))
                .and_then(|_| file.read_exact(&mut beta_bytes[at..at + len]))
                .map_err(|e| Error::io(&self.spill, e))?;
            at += len;
        }
        if at != beta_bytes.len() {
            return Err(Error::Mismatch {
                what: "sweep spill file",
                left: format!("{at} bytes of rows in {}", self.spill.display()),
                right: format!("{} expected", beta_bytes.len()),
            });
        }
        let rows = first.unwrap_or(n).min(n);
        let beta: Vec<f32> = beta_bytes[..rows * c * np * 4]
            .chunks_exact(4)
            .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
            .collect();
        drop(beta_bytes);
        let kept: Vec<usize> = match self.sample.is_all() {
            true => (0..rows).collect(),
            false => self.drawn[..rows].to_vec(),
        };
        let f: Vec<f32> = kept
            .iter()
            .flat_map(|&r| self.f[r * self.t_max..r * self.t_max + t].iter().copied())
            .collect();
        let mut header = Header {
            terms: t,
            degree: cand.degree,
            fit: self.fit(i),
            solver: truncated(&self.report, t),
            ..self.header.clone()
        };
        if !self.sample.is_all() {
            header.shape = [1, rows as u64, shape.kh, shape.kw, shape.c];
        }
        Model::from_parts(
            header,
            Parts {
                row_max: kept.iter().map(|&r| self.row_max[r]).collect(),
                row_shift: kept.iter().map(|&r| self.row_shift[r]).collect(),
                f,
                g: self.g[..t].to_vec(),
                h: self.h[..t * k].to_vec(),
                beta,
                codes: None,
                ..Default::default()
            },
        )
    }

    /// Candidate `i` quantized within `budget` (a fraction of its MSE, as
    /// `compress --quantize`): one fitting pass over `source` from the
    /// sweep's terms, so the header's errors are measured. Blocks are
    /// planned within `mem_budget`; the result does not depend on it.
    pub fn quantized(
        &self,
        i: usize,
        source: &dyn RowSource,
        mem_budget: u64,
        budget: f64,
        progress: &dyn Progress,
    ) -> Result<Model> {
        let (opts, factors) = self.refit(i, mem_budget, Some(budget), 0);
        let setup = Setup::new(source, &opts, 0, 0)?;
        let op = AlignedOperator::new(source, setup.plan, setup.aligner, progress);
        let (mut model, _) = fit_colours(
            &op,
            &factors,
            &opts,
            crate::pipeline::compress::first_round(&opts, None),
            source,
            &Checkpointer::disabled(self.stop.clone()),
            None,
            &mut 0.0,
            None,
        )?;
        model.header.passes = self.passes + 1;
        Ok(model)
    }

    /// Candidate `i` with `exit_terms` exit terms, quantized within
    /// `budget` (None: f32): what `compress -T T -P P --exit-terms S`
    /// makes from the sweep's terms (the colour fit in as many rounds as the
    /// budget needs, projecting onto the exit terms, and their measuring
    /// pass), and the passes it
    /// took. Blocks are planned within `mem_budget`; the result does not
    /// depend on it. With `decided_near` (a search's target RMSE) the
    /// measuring pass may be left pending (`exit_fit::Pending`: the
    /// model's figures are then the prediction's, and
    /// `exit_fit::finish` makes the file `compress` writes).
    pub fn with_exit_terms(
        &self,
        i: usize,
        source: &dyn RowSource,
        mem_budget: u64,
        fit: ExitCandidate,
        progress: &dyn Progress,
    ) -> Result<(Model, usize, Option<crate::pipeline::exit_fit::Pending>)> {
        let ExitCandidate {
            budget,
            terms: exit_terms,
            decided_near,
        } = fit;
        let (opts, factors) = self.refit(i, mem_budget, budget, exit_terms);
        let setup = Setup::new(source, &opts, 0, 0)?;
        let op = AlignedOperator::new(source, setup.plan, setup.aligner, progress);
        let (mut model, exit, _) = crate::pipeline::compress::fit_from_factors(
            &op,
            &factors,
            &opts,
            source,
            &Checkpointer::disabled(self.stop.clone()),
            None,
            decided_near,
        )?;
        let passes = op.passes() + exit.passes;
        model.header.passes = self.passes + passes;
        Ok((model, passes, exit.pending))
    }

    /// What `terms` exit terms would leave of candidate `i`'s error, for
    /// every S up to `terms`: the early basis's prediction for the
    /// sample's exit points ([`crate::pipeline::exit_fit::EarlyBasis`]'s
    /// `gains`, S = s + 1 at s), from the rows around them fitted as
    /// `compress` fits them; no pass over the data.
    pub fn exit_gains(
        &self,
        i: usize,
        source: &dyn RowSource,
        mem_budget: u64,
        terms: usize,
    ) -> Result<Vec<f64>> {
        let (opts, factors) = self.refit(i, mem_budget, None, terms);
        let early = crate::pipeline::exit_fit::early_basis(source, &factors, &opts)?;
        Ok(early.map_or_else(Vec::new, |e| e.gains))
    }

    /// The options and factors that refit candidate `i` as a compression
    /// of its (T, P) would, from the sweep's terms.
    fn refit(
        &self,
        i: usize,
        mem_budget: u64,
        quantize: Option<f64>,
        exit_terms: usize,
    ) -> (CompressOptions, Factors) {
        let cand = &self.candidates[i];
        let (t, t_max) = (cand.terms, self.t_max);
        let k = self.header.shape().offsets();
        let opts = CompressOptions {
            terms: t,
            degree: cand.degree,
            mem_budget,
            shift: self.header.shift,
            // the solver has run: gram only sizes the blocks (its K x K
            // state is the smallest a plan reserves)
            solver: Solver::Gram,
            quantize,
            exit_terms,
            ..CompressOptions::default()
        };
        // the sweep's f (f32, as its candidates store it), first t columns
        let f: Vec<f64> = self
            .f
            .chunks_exact(t_max)
            .flat_map(|row| row[..t].iter().map(|&x| x as f64))
            .collect();
        let factors = Factors {
            terms: t,
            rows: self.row_max.len(),
            offsets: k,
            coefficients: RowCoefficients::Stored(f),
            g: self.g[..t].to_vec(),
            h: self.h[..t * k].iter().map(|&x| x as f64).collect(),
            report: truncated(&self.report, t),
        };
        (opts, factors)
    }

    /// The size of candidate `i`'s file (encoded once, then remembered).
    /// For a sample of rows, estimated (`estimated_bytes`).
    pub fn bytes(&self, i: usize) -> Result<u64> {
        if let Some(&b) = self.candidates[i].bytes.get() {
            return Ok(b);
        }
        let encoded = |first: Option<usize>| -> Result<u64> {
            self.assemble(i, first)?
                .encoded_len()
                .map_err(|e| Error::io(&self.spill, e))
        };
        let b = match self.sample.is_all() {
            true => encoded(None)?,
            false => self.estimated_bytes(i)?,
        };
        let _ = self.candidates[i].bytes.set(b);
        Ok(b)
    }

    /// Candidate `i`'s size from a sample of rows: the file of the size
    /// sample's rows (runs of consecutive rows), with its row maxima,
    /// shifts and f replaced by every row's (known exactly), and its colour
    /// coefficients by an estimate of every row's: the sample's, and their
    /// first half's, extrapolated along the line through the two to every
    /// row, then scaled by how far that same extrapolation of f is from f's
    /// exact size (a sample sees less of what neighbouring rows share: on
    /// the benchmark, twice the bytes per row in runs of 1024 rows and four
    /// times in runs of 32, alike for f and the colour coefficients; so
    /// scaled, the estimates of its 128 candidates are 0.89 to 1.04 times
    /// their files).
    fn estimated_bytes(&self, i: usize) -> Result<u64> {
        let io = |e| Error::io(&self.spill, e);
        let (t, np) = (self.candidates[i].terms, self.candidates[i].degree + 1);
        let c = self.header.shape().channels();
        let m = self.drawn.len();
        let half = m / 2;
        let sample = self.assemble(i, Some(m))?;
        let file = sample.encoded_len().map_err(io)?;
        let parts = sample.parts();
        use crate::model::{f32_bytes as f32s, shift_bytes as shifts};
        let len = |elem, raw: &[u8]| crate::container::stored_len(elem, raw).map_err(io);
        use crate::container::ElemType::{F32, U32};
        // the line through the sample's first half and the whole sample
        let rest = self.row_max.len().saturating_sub(m) as f64;
        let extrapolated = |whole: u64, first: u64| {
            whole as f64 + whole.saturating_sub(first) as f64 / (m - half).max(1) as f64 * rest
        };
        let f_sample = len(F32, &f32s(&parts.f))?;
        let f_half = len(F32, &f32s(&parts.f[..half * t]))?;
        let beta_sample = len(F32, &f32s(&parts.beta))?;
        let beta_half = len(F32, &f32s(&parts.beta[..half * c * np]))?;
        let rows_sample = len(F32, &f32s(&parts.row_max))? + len(U32, &shifts(&parts.row_shift))?;
        let rows_exact = match self.exact_rows.get() {
            Some(&b) => b,
            None => {
                let b = len(F32, &f32s(&self.row_max))? + len(U32, &shifts(&self.row_shift))?;
                *self.exact_rows.get_or_init(|| b)
            }
        };
        let f_exact = match self.exact_f[t].get() {
            Some(&b) => b,
            None => {
                let f: Vec<f32> = self
                    .f
                    .chunks_exact(self.t_max)
                    .flat_map(|row| row[..t].iter().copied())
                    .collect();
                let b = len(F32, &f32s(&f))?;
                *self.exact_f[t].get_or_init(|| b)
            }
        };
        let f_guess = extrapolated(f_sample, f_half);
        let bias = match f_guess > 0.0 {
            true => f_exact as f64 / f_guess,
            false => 1.0,
        };
        let beta = extrapolated(beta_sample, beta_half) * bias;
        let sample_rows = rows_sample + f_sample + beta_sample;
        let whole = file.saturating_sub(sample_rows) as f64 + (rows_exact + f_exact) as f64 + beta;
        Ok(whole.round() as u64)
    }

    /// Measures the sizes of `which` candidates, `parallel` at a time at
    /// most (each holds one model while it is encoded).
    pub fn measure_bytes(&self, which: &[usize], parallel: usize) -> Result<()> {
        which
            .par_chunks(which.len().div_ceil(parallel.max(1)).max(1))
            .try_for_each(|part| part.iter().try_for_each(|&i| self.bytes(i).map(|_| ())))
    }

    /// How many candidates' files may be encoded at once within
    /// `mem_budget` (half of it; each holds [`Self::model_bytes`]).
    pub fn encode_parallelism(&self, mem_budget: u64) -> usize {
        let largest = (0..self.len())
            .map(|i| self.model_bytes(i))
            .max()
            .unwrap_or(1);
        ((mem_budget / 2 / largest.max(1)) as usize).clamp(1, rayon::current_num_threads())
    }

    /// Bytes one candidate's model holds while it is assembled and encoded.
    pub fn model_bytes(&self, i: usize) -> u64 {
        let (t, np) = self.params(i);
        let shape = self.header.shape();
        let n = shape.rows() as u64;
        // the model, the raw section being compressed and its output
        n * (t as u64 * 4 + shape.c * (np as u64 + 1) * 4 + 12) * 3
    }

    /// Candidate `i` as a point (its bytes must have been measured).
    pub fn point(&self, i: usize) -> Result<SweepPoint> {
        let cand = &self.candidates[i];
        let fit = self.fit(i);
        let bytes = self.bytes(i)?;
        let rows = self.row_max.len() as f64;
        let threads = self.timing.threads as f64;
        Ok(SweepPoint {
            terms: cand.terms,
            degree: cand.degree,
            rmse: fit.rmse,
            psnr: fit.psnr,
            relative_rmse: fit.relative_rmse,
            max_abs_err: fit.max_abs_err,
            bytes,
            compression_ratio: self.original_bytes as f64 / bytes.max(1) as f64,
            compress_seconds: self.solver_seconds_at(cand.terms)
                + self.timing.pass_base_seconds
                + rows * cand.fit_cost / threads,
            decode_seconds: rows * cand.decode_cost / threads,
            spot_psnr: None,
        })
    }

    /// The file the candidates' coefficients spill to (errors name it).
    pub fn spill(&self) -> &std::path::Path {
        &self.spill
    }

    /// The solver that ran (`auto` resolved).
    pub fn solver(&self) -> &str {
        &self.report.name
    }
}
