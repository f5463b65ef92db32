//! A sweep: the model's accuracy, size and cost for many (T, P) at once.
//!
//! The terms are nested (the first T terms of a T_max factorization are a
//! T-term factorization: gram and rank1 give them exactly, krylov and
//! subspace nearly, so auto takes gram here),
//! and the colour polynomials of every degree come from one QR per row and T
//! ([`crate::fit::RowFitter::solve`]). So a sweep is the solver's passes at the largest T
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
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};
use std::sync::OnceLock;
use std::time::Instant;

use serde::Serialize;

use super::CompressOptions;
use super::compress::{Setup, factor};
use crate::checkpoint::Checkpointer;
use crate::dataset::RowSource;
use crate::error::{Error, Result, Setting};
use crate::metrics::ErrorSums;
use crate::model::reconstruct::Terms;
use crate::model::{Header, Method};
use crate::progress::Progress;
use crate::solve::{AlignedOperator, RowCoefficients, SolverReport};
use crate::stream::Step;
use pass::{SweepChunk, SweepPass};

mod candidates;
pub use candidates::ExitCandidate;
mod pass;
mod sample;

pub use sample::{RowSample, SAMPLE_ROWS, SampleRows};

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
    /// The rows whose residuals estimate each candidate's error and whose
    /// coefficients its size ([`SampleRows::Every`] where `exact`; a
    /// sample's candidates have no whole model: see [`Sweep::model`]).
    pub rows: SampleRows,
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
    /// PSNR (dB) of the file's render under the built-in `spot` scene
    /// against the same render of the data (the CLI's sweep measures it;
    /// absent when not measured).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub spot_psnr: Option<f64>,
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
    /// The drawn rows' squared errors: their sum and the sum of their
    /// squares (a sample's spread; unused where every row is measured).
    moments: [f64; 2],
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
    /// The stop request the candidates' fits watch (see
    /// [`sweep_stopped_by`]).
    stop: std::sync::Arc<std::sync::atomic::AtomicBool>,
    /// The rows the candidates were measured on, and (for a sample) the
    /// drawn rows in order with the sum of their squared weights.
    sample: RowSample,
    drawn: Vec<usize>,
    weight_sq: f64,
    /// For a sample's size estimates, the exact stored bytes of every
    /// row's maxima and shifts, and of every row's f at each T.
    exact_rows: OnceLock<u64>,
    exact_f: Vec<OnceLock<u64>>,
}

/// Sorted, without repeats.
fn normalized(mut v: Vec<usize>) -> Vec<usize> {
    v.sort_unstable();
    v.dedup();
    v
}

/// Candidates a sweep may hold: every block in flight holds every
/// candidate's coefficients for its rows.
pub const MAX_CANDIDATES: usize = 512;
const SPILL_BUFFER: usize = 1 << 20;

/// A temporary folder for a sweep's spilled coefficients beside `near` (on
/// the disk of the output), named after it (`.NAME.sweep-XXXXXX`) and
/// locked while it lives; removed when dropped (and by a signal handler's
/// [`crate::output::remove_in_flight`]), or, after a SIGKILL, by the next
/// run of the same output ([`remove_stale_spill_dirs`]).
pub fn spill_dir(near: &Path) -> Result<SpillDir> {
    let dir = crate::output::parent_dir(near);
    let tmp = tempfile::Builder::new()
        .prefix(&spill_prefix(near))
        .tempdir_in(&dir)
        .map_err(|e| Error::io(&dir, e))?;
    let lock_path = tmp.path().join(SPILL_LOCK);
    let lock = File::create(&lock_path).map_err(|e| Error::io(&lock_path, e))?;
    lock.lock().map_err(|e| Error::io(&lock_path, e))?;
    let in_flight = crate::output::InFlight::new(tmp.path());
    Ok(SpillDir {
        _lock: lock,
        _in_flight: in_flight,
        dir: tmp,
    })
}

/// The lock file of a live spill folder.
const SPILL_LOCK: &str = "lock";

fn spill_prefix(near: &Path) -> String {
    let name = near.file_name().unwrap_or_default().to_string_lossy();
    format!(".{name}.sweep-")
}

/// Removes the spill folders a killed run of the output `near` left beside
/// it (those whose lock no live run holds).
pub fn remove_stale_spill_dirs(near: &Path) -> Result<()> {
    let dir = crate::output::parent_dir(near);
    let prefix = spill_prefix(near);
    let Ok(entries) = std::fs::read_dir(&dir) else {
        return Ok(());
    };
    for entry in entries.flatten() {
        let name = entry.file_name();
        let name = name.to_string_lossy();
        // tempfile's default: six random characters after the prefix
        if name.len() != prefix.len() + 6
            || !name.starts_with(&prefix)
            || !entry.file_type().is_ok_and(|t| t.is_dir())
        {
            continue;
        }
        let live = File::open(entry.path().join(SPILL_LOCK))
            .is_ok_and(|f| matches!(f.try_lock(), Err(std::fs::TryLockError::WouldBlock)));
        if live {
            continue;
        }
        match std::fs::remove_dir_all(entry.path()) {
            Err(e) if e.kind() != std::io::ErrorKind::NotFound => {
                return Err(Error::io(entry.path(), e));
            }
            _ => {}
        }
    }
    Ok(())
}

/// See [`spill_dir`].
pub struct SpillDir {
    // dropped before the folder goes
    _lock: File,
    _in_flight: crate::output::InFlight,
    dir: tempfile::TempDir,
}

impl SpillDir {
    pub fn path(&self) -> &Path {
        self.dir.path()
    }
}

/// Runs the sweep: the solver at the largest T, then one pass evaluating
/// every (T, P). Candidates' colour coefficients go to files in `spill_dir`
/// (removed with the directory by the caller).
pub fn sweep(
    source: &dyn RowSource,
    opts: &SweepOptions,
    progress: &dyn Progress,
    spill_dir: &Path,
) -> Result<Sweep> {
    let never = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    sweep_stopped_by(
        source,
        opts,
        progress,
        spill_dir,
        &Checkpointer::disabled(never),
    )
}

/// [`sweep`], ended with [`Error::Interrupted`] at the next unit of work
/// (of the solver's passes, of the sweep pass, and of the fits of the
/// candidates it makes later) once `stop` asks for a stop; `stop` writes
/// no checkpoint (a sweep is done again from its start).
pub fn sweep_stopped_by(
    source: &dyn RowSource,
    opts: &SweepOptions,
    progress: &dyn Progress,
    spill_dir: &Path,
    stop: &Checkpointer,
) -> Result<Sweep> {
    let (terms, degrees) = grid(opts)?;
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
    let factors = factor(&op, &copts, solver, stop, None)?;
    let solver_seconds = solve_start.elapsed().as_secs_f64();

    let pass_start = Instant::now();
    let sample = match opts.exact {
        true => RowSample::all(n),
        false => opts.rows.of(n),
    };
    match sample.is_all() {
        true => progress.stage(&format!("sweep: {ncand} candidates")),
        false => progress.stage(&format!(
            "sweep: {ncand} candidates, measured on {} sample rows",
            sample.len()
        )),
    }
    let run = SweepPass {
        op: &op,
        factors: &factors,
        terms: &terms,
        degrees: &degrees,
        exact: opts.exact,
        sample,
    };
    let mut kept = Kept::new(&terms, &degrees, n, spill_dir)?;
    let h32: Vec<f32> = factors.h.iter().map(|&x| x as f32).collect();
    let model_terms = Terms::new(t_max, k, &h32, &factors.g);
    op.pass_from(
        0,
        |chunk| run.chunk(&chunk, &model_terms),
        |step| match step {
            Step::Chunk(ch) => {
                kept.take(ch)?;
                crate::pause::at("sweep", "chunk");
                stop.interrupted()
            }
            _ => Ok(()),
        },
    )?;
    kept.spill
        .into_inner()
        .map_err(|e| Error::io(&kept.spill_path, e.into_error()))?;
    let pass_seconds = pass_start.elapsed().as_secs_f64();
    let f = match factors.coefficients {
        RowCoefficients::Stored(ref f) => f.iter().map(|&x| x as f32).collect(),
        RowCoefficients::Project => kept.f,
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
        row_max: kept.row_max,
        row_shift: kept.row_shift,
        f,
        g: factors.g.clone(),
        h: h32,
        t_max,
        candidates: kept.candidates,
        spill: kept.spill_path,
        spill_chunks: kept.spill_chunks,
        zero_rows: kept.zero_rows,
        entries: shape.element_count().unwrap_or(1),
        report: factors.report,
        passes: op.passes(),
        bytes_read: op.bytes_read(),
        solver_seconds,
        pass_seconds,
        timing: Timing {
            threads,
            solver_seconds,
            pass_base_seconds: (pass_seconds - kept.busy / threads as f64).max(0.0),
            sample_rows: kept.sample_rows,
            model: "compress_seconds = solver seconds up to T (rank1: its share of the \
                    solver's passes) + pass_base_seconds + rows x the candidate's measured \
                    per-row fitting cost / threads; decode_seconds = rows x the measured \
                    per-row reconstruction cost / threads (writing the decoded data not \
                    included)",
        },
        original_bytes: shape.f32_bytes(),
        stop: stop.stop_flag(),
        sample,
        drawn: kept.drawn,
        weight_sq: kept.weight_sq,
        exact_rows: OnceLock::new(),
        exact_f: (0..=t_max).map(|_| OnceLock::new()).collect(),
    })
}

/// The swept T and P, sorted without repeats, checked.
fn grid(opts: &SweepOptions) -> Result<(Vec<usize>, Vec<usize>)> {
    let terms = normalized(opts.terms.clone());
    let degrees = normalized(opts.degrees.clone());
    if terms.is_empty() || terms[0] == 0 {
        return Err(Error::Option {
            option: Setting::Terms,
            reason: "give one or more numbers of terms, each at least 1 (e.g. -T 1,2,4,8)".into(),
        });
    }
    if degrees.is_empty() {
        return Err(Error::Option {
            option: Setting::Degree,
            reason: "give one or more polynomial degrees (e.g. -P 0,1,2,4)".into(),
        });
    }
    let ncand = terms.len() * degrees.len();
    if ncand > MAX_CANDIDATES {
        return Err(Error::Option {
            option: Setting::Terms,
            reason: format!(
                "{} T x {} P = {ncand} candidates; a sweep takes at most {MAX_CANDIDATES}: \
                 give fewer -T or -P values",
                terms.len(),
                degrees.len()
            ),
        });
    }
    Ok((terms, degrees))
}

/// What the sweep pass keeps as its chunks arrive in row order: the rows'
/// f, maxima and shifts, every candidate's error sums and costs, and their
/// coefficients spilled to one file (per chunk, each candidate in turn).
struct Kept {
    candidates: Vec<Candidate>,
    spill_path: PathBuf,
    spill: BufWriter<File>,
    /// (offset in the spill, rows) of each chunk.
    spill_chunks: Vec<(u64, usize)>,
    spill_len: u64,
    f: Vec<f32>,
    row_max: Vec<f32>,
    row_shift: Vec<[u32; 2]>,
    zero_rows: u64,
    /// Seconds of candidate work, summed over chunks.
    busy: f64,
    sample_rows: usize,
    /// The drawn rows, and the sum of their squared weights.
    drawn: Vec<usize>,
    weight_sq: f64,
}

impl Kept {
    fn new(terms: &[usize], degrees: &[usize], rows: usize, spill_dir: &Path) -> Result<Kept> {
        let mut candidates = Vec::with_capacity(terms.len() * degrees.len());
        for &t in terms {
            for &p in degrees {
                candidates.push(Candidate {
                    terms: t,
                    degree: p,
                    errors: ErrorSums::default(),
                    moments: [0.0; 2],
                    fit_cost: 0.0,
                    decode_cost: 0.0,
                    bytes: OnceLock::new(),
                });
            }
        }
        let spill_path = spill_dir.join("betas.spill");
        let file = File::create(&spill_path).map_err(|e| Error::io(&spill_path, e))?;
        Ok(Kept {
            candidates,
            spill: BufWriter::with_capacity(SPILL_BUFFER, file),
            spill_path,
            spill_chunks: Vec::new(),
            spill_len: 0,
            f: Vec::new(),
            row_max: Vec::with_capacity(rows),
            row_shift: Vec::with_capacity(rows),
            zero_rows: 0,
            busy: 0.0,
            sample_rows: 0,
            drawn: Vec::new(),
            weight_sq: 0.0,
        })
    }

    fn take(&mut self, ch: SweepChunk) -> Result<()> {
        self.f.extend_from_slice(&ch.f);
        for a in &ch.align {
            self.row_max.push(a.max);
            self.row_shift.push(a.shift);
        }
        self.spill_chunks.push((self.spill_len, ch.drawn.len()));
        self.drawn.extend_from_slice(&ch.drawn);
        self.weight_sq += ch.weight_sq;
        for ((cand, (e, b)), m) in self
            .candidates
            .iter_mut()
            .zip(ch.errors.iter().zip(&ch.betas))
            .zip(&ch.moments)
        {
            cand.errors.merge(e);
            cand.moments[0] += m[0];
            cand.moments[1] += m[1];
            // straight into the writer's buffer: no copy of the chunk
            for x in b {
                self.spill
                    .write_all(&x.to_le_bytes())
                    .map_err(|e| Error::io(&self.spill_path, e))?;
            }
            self.spill_len += b.len() as u64 * 4;
        }
        if let Some((rows, costs)) = ch.costs {
            self.sample_rows = rows;
            for (cand, (fit, decode)) in self.candidates.iter_mut().zip(costs) {
                cand.fit_cost = fit;
                cand.decode_cost = decode;
            }
        }
        self.zero_rows += ch.zero_rows;
        self.busy += ch.busy;
        Ok(())
    }
}
