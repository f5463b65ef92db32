//! A sweep: the model's accuracy, size and cost for many (T, P) at once.
//!
//! The terms are nested (the first T terms of a T_max factorization are a
//! T-term factorization: gram and rank1 give them exactly, krylov and
//! subspace nearly, so auto takes gram here),
//! and the colour polynomials of every degree come from one QR per row and T
//! ([`RowFitter::solve`]). So a sweep is the solver's passes at the largest T
//! and one more pass that, for every row, builds the reconstructed mean term
//! by term and, at each swept T, fits every swept P, reconstructs the row
//! exactly as the file would decode it and accumulates its error (or, for
//! a target run, takes the fit's least-squares residual). Each
//! candidate's colour coefficients are spilled, chunk by chunk, to one file, so a
//! candidate can afterwards be assembled into the very model `compress`
//! would have written (its size measured by encoding it, or saved).
//!
//! Times are a model, stated in [`Sweep::timing`]: the solver's time up to T
//! (rank1's share of its passes), the sweep pass's time outside candidate
//! work, and per-row costs of compress's and decode's row work for each
//! candidate, measured on sample rows of the first chunk.

use std::fs::File;
use std::io::{BufWriter, Read, Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};
use std::sync::OnceLock;
use std::time::Instant;

use crate::progress::Progress;
use faer::{Accum, MatMut, MatRef, Par};
use rayon::prelude::*;
use serde::Serialize;

use super::CompressOptions;
use super::compress::{Setup, factor};
use crate::checkpoint::Checkpointer;
use crate::dataset::RowSource;
use crate::error::{Error, Result};
use crate::fit::RowFitter;
use crate::metrics::ErrorSums;
use crate::model::reconstruct::{RowScratch, Terms, colour_row};
use crate::model::{Header, Method, Model, Parts, Representation};
use crate::preprocess::RowAlign;
use crate::solve::{AlignedOperator, Factors, RowCoefficients, SolverReport};
use crate::stream::Step;

/// What to sweep: every T of `terms` with every P of `degrees`; the rest
/// of the options as for `compress` (their `terms` and `degree` are
/// ignored).
#[derive(Clone, Debug)]
pub struct SweepOptions {
    pub terms: Vec<usize>,
    pub degrees: Vec<usize>,
    pub compress: CompressOptions,
    /// Measure each candidate by reconstructing every row as its file
    /// decodes (the numbers `eval` gives, to the bit), or, when false, by
    /// the fit's least-squares residual (the same up to the rounding of
    /// decoded values to f32, and no `max_abs_err`): the reconstruction is
    /// most of a candidate's cost, and a target run re-measures its choice.
    pub exact: bool,
}

/// One (T, P) of a sweep: the keys of `sweep.csv` and `sweep.json`.
#[derive(Clone, Debug, Serialize)]
pub struct SweepPoint {
    #[serde(rename = "T")]
    pub terms: usize,
    #[serde(rename = "P")]
    pub degree: usize,
    pub rmse: f64,
    pub psnr: f64,
    pub relative_rmse: f64,
    pub max_abs_err: f64,
    /// Size of the `.sssf` file `compress -T T -P P` writes.
    pub bytes: u64,
    /// Data as float32 / file bytes.
    pub compression_ratio: f64,
    /// Modelled (see [`Timing`]).
    pub compress_seconds: f64,
    pub decode_seconds: f64,
}

/// How the sweep's times are modelled, with the measurements they use.
#[derive(Clone, Debug, Serialize)]
pub struct Timing {
    /// Rayon threads the per-row costs are divided by.
    pub threads: usize,
    /// The solver's seconds for the largest T.
    pub solver_seconds: f64,
    /// Seconds of the sweep pass spent outside candidate work (reading,
    /// aligning, projecting): the fitting pass of any candidate pays them.
    pub pass_base_seconds: f64,
    /// Rows of the first chunk the per-row costs were measured on.
    pub sample_rows: usize,
    pub model: &'static str,
}

/// Fit statistics and row costs of one candidate.
struct Candidate {
    terms: usize,
    degree: usize,
    errors: ErrorSums,
    /// Seconds per row of compress's fitting work, and of decode's.
    fit_cost: f64,
    decode_cost: f64,
    bytes: OnceLock<u64>,
}

/// A finished sweep: every candidate's error, and what it takes to build
/// each candidate's model.
pub struct Sweep {
    header: Header,
    row_max: Vec<f32>,
    row_shift: Vec<[u32; 2]>,
    /// rows x T_max.
    f: Vec<f32>,
    g: Vec<f64>,
    /// T_max x K, as the file stores it.
    h: Vec<f32>,
    t_max: usize,
    candidates: Vec<Candidate>,
    /// The spill file, and where each chunk's record starts and its rows.
    spill: PathBuf,
    spill_chunks: Vec<(u64, usize)>,
    zero_rows: u64,
    entries: u64,
    /// The solver's report at T_max.
    report: SolverReport,
    pub passes: usize,
    pub bytes_read: u64,
    /// Wall seconds of the solver and of the sweep pass.
    pub solver_seconds: f64,
    pub pass_seconds: f64,
    pub timing: Timing,
    /// Bytes of the data as float32.
    pub original_bytes: u64,
}

/// Sorted, without repeats.
fn normalized(mut v: Vec<usize>) -> Vec<usize> {
    v.sort_unstable();
    v.dedup();
    v
}

/// What one chunk contributes, per candidate in (T, P) order.
struct SweepChunk {
    f: Vec<f32>,
    align: Vec<RowAlign>,
    betas: Vec<Vec<f32>>,
    errors: Vec<ErrorSums>,
    zero_rows: u64,
    /// Seconds spent on candidate work (fits, reconstructions, errors).
    busy: f64,
    /// Per candidate (fit, decode) seconds per row, measured on this chunk's
    /// sample rows (the first chunk only).
    costs: Option<(usize, Vec<(f64, f64)>)>,
}

/// The first T terms of a solver report.
fn truncated(report: &SolverReport, t: usize) -> SolverReport {
    let mut r = report.clone();
    r.terms.truncate(t);
    r.effective_terms = r.terms.iter().filter(|x| x.sigma > 0.0).count();
    r
}

/// Candidates a sweep may hold: every block in flight holds every
/// candidate's coefficients for its rows.
pub const MAX_CANDIDATES: usize = 512;
const SPILL_BUFFER: usize = 1 << 20;

/// Sample rows per candidate for the per-row costs.
const SAMPLE_ROWS: usize = 64;

/// Runs the sweep: the solver at the largest T, then one pass evaluating
/// every (T, P). Candidates' colour coefficients go to files in `spill_dir`
/// (removed with the directory by the caller).
pub fn sweep(
    source: &dyn RowSource,
    opts: &SweepOptions,
    progress: &dyn Progress,
    spill_dir: &Path,
) -> Result<Sweep> {
    let terms = normalized(opts.terms.clone());
    let degrees = normalized(opts.degrees.clone());
    if terms.is_empty() || terms[0] == 0 {
        return Err(Error::Option {
            option: "-T",
            reason: "give one or more numbers of terms, each at least 1 (e.g. -T 1,2,4,8)".into(),
        });
    }
    if degrees.is_empty() {
        return Err(Error::Option {
            option: "-P",
            reason: "give one or more polynomial degrees (e.g. -P 0,1,2,4)".into(),
        });
    }
    let (t_max, p_max) = (*terms.last().unwrap(), *degrees.last().unwrap());
    let mut copts = opts.compress.clone();
    copts.terms = t_max;
    copts.degree = p_max;
    let shape = source.shape();
    // Only the Gram matrix's eigenvectors are exactly nested (its top T are
    // the first T of its top T_max), so every candidate is bit for bit what
    // `compress -T T --solver gram` gives (a plain compress takes krylov
    // where it fits).
    copts.solver = copts
        .solver
        .for_nested_terms(shape.offsets(), copts.mem_budget);
    let (n, k, c) = (shape.rows(), shape.offsets(), shape.channels());
    let ncand = terms.len() * degrees.len();
    if ncand > MAX_CANDIDATES {
        return Err(Error::Option {
            option: "-T",
            reason: format!(
                "{} T x {} P = {ncand} candidates; a sweep takes at most {MAX_CANDIDATES}: \
                 give fewer -T or -P values",
                terms.len(),
                degrees.len()
            ),
        });
    }
    let sum_np: usize = degrees.iter().map(|p| p + 1).sum::<usize>() * terms.len();
    let per_row = (c * sum_np * 4 + ncand * 8 + k * (c * 8 + 16)) as u64;
    // the spill writer buffers SPILL_BUFFER bytes
    let setup = Setup::new(
        source,
        &copts,
        SPILL_BUFFER as u64 + ncand as u64 * 256,
        per_row,
    )?;
    let solver = setup.solver;
    let op = AlignedOperator::new(source, setup.plan, setup.aligner, progress);

    let solve_start = Instant::now();
    let never = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    let factors = factor(&op, &copts, solver, &Checkpointer::disabled(never), None)?;
    let solver_seconds = solve_start.elapsed().as_secs_f64();

    let pass_start = Instant::now();
    progress.stage(&format!("sweep: {ncand} candidates"));
    let mut candidates = Vec::with_capacity(ncand);
    for &t in &terms {
        for &p in &degrees {
            candidates.push(Candidate {
                terms: t,
                degree: p,
                errors: ErrorSums::default(),
                fit_cost: 0.0,
                decode_cost: 0.0,
                bytes: OnceLock::new(),
            });
        }
    }
    // one spill file: per chunk, every candidate's coefficients in turn
    let spill_path = spill_dir.join("betas.spill");
    let file = File::create(&spill_path).map_err(|e| Error::io(&spill_path, e))?;
    let mut spill = BufWriter::with_capacity(SPILL_BUFFER, file);
    let mut spill_chunks: Vec<(u64, usize)> = Vec::new();
    let mut spill_len = 0u64;
    let run = SweepPass {
        op: &op,
        factors: &factors,
        terms: &terms,
        degrees: &degrees,
        exact: opts.exact,
    };
    let mut f_all: Vec<f32> = Vec::new();
    let mut row_max = Vec::with_capacity(n);
    let mut row_shift = Vec::with_capacity(n);
    let (mut zero_rows, mut busy, mut sample_rows) = (0u64, 0.0f64, 0usize);
    let h32: Vec<f32> = factors.h.iter().map(|&x| x as f32).collect();
    let model_terms = Terms::new(t_max, k, &h32, &factors.g);
    op.pass_from(
        0,
        |chunk| run.chunk(&chunk, &model_terms),
        |step| {
            let Step::Chunk(ch) = step else {
                return Ok(());
            };
            f_all.extend_from_slice(&ch.f);
            for a in &ch.align {
                row_max.push(a.max);
                row_shift.push(a.shift);
            }
            spill_chunks.push((spill_len, ch.align.len()));
            for (cand, (e, b)) in candidates.iter_mut().zip(ch.errors.iter().zip(&ch.betas)) {
                cand.errors.merge(e);
                // straight into the writer's buffer: no copy of the chunk
                for x in b {
                    spill
                        .write_all(&x.to_le_bytes())
                        .map_err(|e| Error::io(&spill_path, e))?;
                }
                spill_len += b.len() as u64 * 4;
            }
            if let Some((rows, costs)) = ch.costs {
                sample_rows = rows;
                for (cand, (fit, decode)) in candidates.iter_mut().zip(costs) {
                    cand.fit_cost = fit;
                    cand.decode_cost = decode;
                }
            }
            zero_rows += ch.zero_rows;
            busy += ch.busy;
            Ok(())
        },
    )?;
    spill
        .into_inner()
        .map_err(|e| Error::io(&spill_path, e.into_error()))?;
    let pass_seconds = pass_start.elapsed().as_secs_f64();
    let f = match factors.coefficients {
        RowCoefficients::Stored(ref f) => f.iter().map(|&x| x as f32).collect(),
        RowCoefficients::Project => f_all,
    };
    let threads = rayon::current_num_threads();
    let header = Header {
        terms: t_max,
        degree: p_max,
        shift: copts.shift,
        ..Header::new(
            Method::Tucker,
            shape,
            source.fingerprint(),
            factors.report.clone(),
            op.passes(),
            Default::default(),
        )
    };
    Ok(Sweep {
        header,
        row_max,
        row_shift,
        f,
        g: factors.g.clone(),
        h: h32,
        t_max,
        candidates,
        spill: spill_path,
        spill_chunks,
        zero_rows,
        entries: shape.element_count().unwrap_or(1),
        report: factors.report,
        passes: op.passes(),
        bytes_read: op.bytes_read(),
        solver_seconds,
        pass_seconds,
        timing: Timing {
            threads,
            solver_seconds,
            pass_base_seconds: (pass_seconds - busy / threads as f64).max(0.0),
            sample_rows,
            model: "compress_seconds = solver seconds up to T (rank1: its share of the \
                    solver's passes) + pass_base_seconds + rows x the candidate's measured \
                    per-row fitting cost / threads; decode_seconds = rows x the measured \
                    per-row reconstruction cost / threads (writing the decoded data not \
                    included)",
        },
        original_bytes: shape.f32_bytes(),
    })
}

/// The sweep pass's per-chunk work.
struct SweepPass<'a> {
    op: &'a AlignedOperator<'a>,
    factors: &'a Factors,
    terms: &'a [usize],
    degrees: &'a [usize],
    exact: bool,
}

impl SweepPass<'_> {
    fn chunk(
        &self,
        chunk: &crate::solve::AlignedChunk<'_>,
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
                        .map(|p| vec![0.0f32; rows * c * (p + 1)])
                })
                .collect(),
            errors: vec![ErrorSums::default(); ncand],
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
        for r in 0..rows {
            let raw = &chunk.raw[r * k * c..(r + 1) * k * c];
            let align = chunk.align[r];
            if align.is_zero() {
                out.zero_rows += 1;
                recon.fill(0.0);
                for e in &mut out.errors {
                    e.add_row(raw, &recon);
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
                    let dst = &mut out.betas[cand][r * c * np..(r + 1) * c * np];
                    for (d, s) in dst.iter_mut().zip(b.iter()) {
                        *d = *s as f32;
                    }
                    let e = &mut out.errors[cand];
                    if self.exact {
                        colour_row(aligner, align, dst, c, &mut scratch, &mut recon);
                        e.add_row(raw, &recon);
                    } else {
                        // the residual is in units of the row maximum
                        let scale = align.max as f64;
                        e.sse += misfit * scale * scale;
                        e.sumsq += row_sq;
                        e.data_max = e.data_max.max(row_max);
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
        chunk: &crate::solve::AlignedChunk<'_>,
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
                let fit = start.elapsed().as_secs_f64();
                let start = Instant::now();
                for &r in &sample {
                    terms.mean_row(&f_chunk[r * t_max..(r + 1) * t_max], &mut scratch.mean);
                    colour_row(aligner, chunk.align[r], &beta, c, &mut scratch, &mut recon);
                    std::hint::black_box(&recon);
                }
                let decode = start.elapsed().as_secs_f64();
                std::hint::black_box(sums);
                let m = sample.len().max(1) as f64;
                costs.push((fit / m, decode / m));
            }
        }
        Ok((sample.len(), costs))
    }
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
    /// them (exact sweeps; otherwise up to rounding, and `max_abs_err` is 0).
    pub fn fit(&self, i: usize) -> crate::model::FitStats {
        self.candidates[i]
            .errors
            .stats(self.entries, self.zero_rows)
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
    /// (its header's `passes` are this sweep's).
    pub fn model(&self, i: usize) -> Result<Model> {
        let cand = &self.candidates[i];
        let (t, np) = (cand.terms, cand.degree + 1);
        let shape = self.header.shape();
        let (n, k, c) = (shape.rows(), shape.offsets(), shape.channels());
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
        let beta: Vec<f32> = beta_bytes
            .chunks_exact(4)
            .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
            .collect();
        drop(beta_bytes);
        let f: Vec<f32> = self
            .f
            .chunks_exact(self.t_max)
            .flat_map(|row| row[..t].iter().copied())
            .collect();
        let header = Header {
            terms: t,
            degree: cand.degree,
            fit: self.fit(i),
            solver: truncated(&self.report, t),
            ..self.header.clone()
        };
        Model::from_parts(
            header,
            Parts {
                row_max: self.row_max.clone(),
                row_shift: self.row_shift.clone(),
                f,
                g: self.g[..t].to_vec(),
                h: self.h[..t * k].to_vec(),
                beta,
            },
        )
    }

    /// The size of candidate `i`'s file (encoded once, then remembered).
    pub fn bytes(&self, i: usize) -> Result<u64> {
        if let Some(&b) = self.candidates[i].bytes.get() {
            return Ok(b);
        }
        let b = self
            .model(i)?
            .encoded_len()
            .map_err(|e| Error::io(&self.spill, e))?;
        let _ = self.candidates[i].bytes.set(b);
        Ok(b)
    }

    /// Measures the sizes of `which` candidates, `parallel` at a time at
    /// most (each holds one model while it is encoded).
    pub fn measure_bytes(&self, which: &[usize], parallel: usize) -> Result<()> {
        which
            .par_chunks(which.len().div_ceil(parallel.max(1)).max(1))
            .try_for_each(|part| part.iter().try_for_each(|&i| self.bytes(i).map(|_| ())))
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
        })
    }

    /// The solver that ran (`auto` resolved).
    pub fn solver(&self) -> &str {
        &self.report.name
    }
}
