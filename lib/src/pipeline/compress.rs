//! Compression: a row source in, a factored model out.
//!
//! Stages, in passes over the data: the solver's passes (each one aligns the
//! rows on the fly and multiplies), then one fitting pass
//! ([`super::fit_pass`]) that computes each row's colour coefficients and,
//! with them, the model's exact error (and, with exit terms, projects
//! that error onto their basis); with exit terms, one pass more that
//! measures the model with them ([`super::exit_fit`]).

use std::sync::Arc;
use std::sync::atomic::AtomicBool;
use std::time::Instant;

use crate::progress::Progress;

use super::correct::CorrectStats;
use super::identity::{BlockParams, Identity, Input, ModelParams, Reading, SolverParams};
use super::options::{CompressOptions, EXIT_U_SHARE, tucker_share};
use super::{exit_fit, fit_pass};
use crate::checkpoint::{Checkpointer, Resume};
use crate::dataset::RowSource;
use crate::error::Result;
use crate::model::Model;
use crate::preprocess::Aligner;
use crate::solve::{AlignedOperator, Factors, Solver, gram, krylov, rank1, subspace};
use crate::stream::BlockPlan;

/// How a compression ran.
#[derive(Clone, Debug, serde::Serialize)]
pub struct CompressStats {
    /// The stage a resumed run continued (`gram`, `krylov`, `rank1`, `subspace`,
    /// `fit`), or none.
    pub resumed_from: Option<crate::checkpoint::Stage>,
    /// Checkpoints this process wrote, and the seconds it took.
    pub checkpoints_written: usize,
    pub checkpoint_seconds: f64,
    /// This process's time (a resumed run's earlier time is not included).
    pub seconds: f64,
    /// Of which the solver's passes and dense work...
    pub solver_seconds: f64,
    /// ...and the fitting pass.
    pub fit_seconds: f64,
    pub passes: usize,
    pub bytes_read: u64,
    /// Bytes kept resident for the model being built.
    pub resident_bytes: u64,
    pub block_rows: usize,
    pub block_buffer_bytes: u64,
    /// Where the time went, stage by stage.
    pub stages: StageSeconds,
    /// The correction pass, where `max_abs_error` asked for one.
    pub correction: Option<super::correct::CorrectStats>,
}

/// A compression's wall seconds by stage (every fitting round's and
/// attempt's summed), and the work inside the solver's and the fitting
/// passes in thread-seconds ([`crate::timing`]). docs/benchmarks.md reads
/// them per row and per byte.
#[derive(Clone, Debug, Default, serde::Serialize)]
pub struct StageSeconds {
    /// The solver's passes and its dense work.
    pub solve: f64,
    /// Choosing the quantization steps on a sample of rows.
    pub choose_steps: f64,
    /// The fitting passes (colour regression, quantization, the error).
    pub fit: f64,
    pub fitting_passes: usize,
    /// Exit terms: the basis from a sample, the projection (made by the
    /// fitting pass) and the solve for u, the measuring pass; and the
    /// passes over the data the exit stage made of its own.
    pub exit_basis: f64,
    pub exit_projection: f64,
    pub exit_measure: f64,
    pub exit_passes: usize,
    /// The correction layer's pass ([`super::correct`]).
    pub correct: f64,
    #[serde(flatten)]
    pub passes: crate::timing::PassTimes,
}

/// What makes a compression's result: the program version, the input's
/// fingerprint and shape, and every option that can change the output (the
/// memory budget and the thread count cannot, except through the solver
/// `auto` picks, which is recorded). A checkpoint carries it; a resume must
/// match it. Keys are the CLI's option names, so a refusal can name them.
pub fn identity(source: &dyn RowSource, opts: &CompressOptions) -> Identity {
    let shape = source.shape();
    let block = || BlockParams {
        oversampling: opts.subspace.oversampling,
        seed: opts.subspace.seed,
        tolerance: opts.subspace.tolerance,
        max_passes: opts.subspace.max_passes,
    };
    let solver = match opts.resolved_solver(&shape) {
        Solver::Rank1 => SolverParams::Rank1 {
            tolerance: opts.rank1.tolerance,
            max_iterations: opts.rank1.max_iterations,
            seed: opts.rank1.seed,
        },
        Solver::Gram => SolverParams::Gram,
        Solver::Krylov => SolverParams::Krylov(block()),
        Solver::Subspace => SolverParams::Subspace(block()),
        Solver::Auto => unreachable!("auto is resolved to a solver"),
    };
    Identity {
        version: env!("CARGO_PKG_VERSION").into(),
        input: Input::of(source),
        shape: shape.as_array(),
        model: ModelParams::Tucker {
            terms: opts.terms,
            degree: opts.degree,
            shift: opts.shift,
            quantize: opts.quantize,
            exit_terms: opts.exit_terms,
            max_abs_error: opts.max_abs_error,
            shrink_model: opts.shrink_model && opts.max_abs_error.is_some(),
            solver,
        },
        reading: Reading::default(),
    }
}

/// Compresses `source` into a model.
pub fn compress(
    source: &dyn RowSource,
    opts: &CompressOptions,
    progress: &dyn Progress,
) -> Result<(Model, CompressStats)> {
    let never = Arc::new(AtomicBool::new(false));
    compress_resumable(source, opts, progress, &Checkpointer::disabled(never), None)
}

/// [`compress`] with checkpoints through `ckpt`, continuing from `resume`
/// if given (whose identity the caller has checked: see
/// [`Checkpointer::load`]).
pub fn compress_resumable(
    source: &dyn RowSource,
    opts: &CompressOptions,
    progress: &dyn Progress,
    ckpt: &Checkpointer,
    resume: Option<Resume>,
) -> Result<(Model, CompressStats)> {
    let start = Instant::now();
    let setup = Setup::new(source, opts, 0, 0)?;
    let (solver, resident, plan) = (setup.solver, setup.resident, setup.plan);
    let op = AlignedOperator::new(source, plan, setup.aligner, progress);
    let c = source.shape().c;

    let resumed_stage = resume.as_ref().map(|r| r.record.stage);
    let record = resume.map(|r| {
        op.restore_counts(r.counts);
        r.record
    });
    // the passes from here: the solver's (exact, or at most its cap), the
    // colour fit's (which projects onto the exit terms), and the exit
    // terms' measuring pass
    let exit = if opts.exit_terms > 0 { 1 } else { 0 } + opts.max_abs_error.is_some() as u64;
    let (solver_passes, at_most) = match (resumed_stage, solver) {
        (Some(crate::checkpoint::Stage::Fit), _) => (0, false),
        (_, Solver::Rank1) => ((opts.terms * opts.rank1.max_iterations) as u64, true),
        (_, Solver::Subspace) => (opts.subspace.max_passes as u64, true),
        _ => (1, false),
    };
    progress.plan(solver_passes + 1 + exit, op.rows() as u64, at_most);
    let solve_start = Instant::now();
    let (factors, fit_resume) = match record {
        Some(r) if r.stage == crate::checkpoint::Stage::Fit => {
            let (factors, rest) = fit_pass::resume_factors(r, &op, opts, c as usize)?;
            (factors, Some(rest))
        }
        Some(r) if r.stage != solver.stage() => {
            return Err(r.invalid(format!(
                "it holds the state of stage '{}', but this run uses the {} solver",
                r.stage,
                solver.name()
            )));
        }
        r => (factor(&op, opts, solver, ckpt, r)?, None),
    };
    let solver_seconds = solve_start.elapsed().as_secs_f64();
    if at_most {
        // the solver stopped where it converged: what is left is known
        progress.plan(1 + exit, op.rows() as u64, false);
    }
    let fit_start = Instant::now();
    let (model, exit, stages) =
        fit_from_factors(&op, &factors, opts, source, ckpt, fit_resume, None)?;
    let stages = StageSeconds {
        solve: solver_seconds,
        ..stages
    };
    let fit_seconds = fit_start.elapsed().as_secs_f64();
    let (model, correction) = match opts.max_abs_error {
        None => (model, None),
        Some(eps) => {
            let (model, stats) = layered(model, eps, source, opts, progress, ckpt)?;
            (model, Some(stats))
        }
    };
    let corrected = correction
        .as_ref()
        .map_or((0, 0, 0.0), |c| (c.passes, c.bytes_read, c.seconds));
    let (checkpoints_written, checkpoint_time) = ckpt.written();
    let stats = CompressStats {
        resumed_from: resumed_stage,
        checkpoints_written,
        checkpoint_seconds: checkpoint_time.as_secs_f64(),
        seconds: start.elapsed().as_secs_f64(),
        solver_seconds,
        fit_seconds,
        passes: op.passes() + exit.passes + corrected.0,
        bytes_read: op.bytes_read() + exit.bytes_read + corrected.1,
        resident_bytes: resident,
        block_rows: plan.block_rows,
        block_buffer_bytes: plan.buffer_bytes(),
        stages: StageSeconds {
            fit: stages.fit - stages.choose_steps,
            correct: corrected.2,
            passes: op.pass_times(),
            ..stages
        },
        correction,
    };
    Ok((model, stats))
}

/// A compression after its solver: the colour fit (rounds of it, with exit
/// terms, until the file keeps its budget) and the exit terms, from
/// `factors`, continuing a fitting pass from `fit_resume`. The model, the
/// exit terms' passes and the stages' seconds (the solver's left 0). A
/// target search builds its candidates with exit terms here, so that each
/// is the file `compress` writes for its (T, P, S): with `decided_near`
/// its target RMSE, the last round's measuring pass is left pending where
/// the projection's prediction decides (`exit_fit::Request::decided_near`;
/// `exit_fit::finish` makes it).
pub(crate) fn fit_from_factors(
    op: &AlignedOperator<'_>,
    factors: &Factors,
    opts: &CompressOptions,
    source: &dyn RowSource,
    ckpt: &Checkpointer,
    fit_resume: Option<fit_pass::Resumed>,
    decided_near: Option<f64>,
) -> Result<(Model, exit_fit::ExitStats, StageSeconds)> {
    let stop = || ckpt.interrupted();
    // the exit terms' basis, from the factors (so a resumed run chooses
    // the same), and the gain it predicts for the first round's share
    let early_start = Instant::now();
    if opts.exit_terms > 0 {
        op.progress().stage("exit terms: basis");
    }
    let early = exit_fit::early_basis(source, factors, opts)?;
    let early_seconds = early_start.elapsed().as_secs_f64();
    let mut round = match &fit_resume {
        Some(r) => r.round(),
        None => first_round(opts, early.as_ref().map(|e| e.gain)),
    };
    let mut fit_resume = fit_resume;
    let mut exit = exit_fit::ExitStats::default();
    let mut stages = StageSeconds {
        exit_basis: early_seconds,
        ..Default::default()
    };
    let shape = source.shape();
    let kc = shape.offsets() * shape.channels();
    let model = loop {
        let fit_start = Instant::now();
        let passes_before = op.passes();
        // every round uses the basis chosen before the fit, as the
        // round's file holds it (rounded where it is quantized); the
        // fitting pass projects its rows' errors onto it
        let v = early.as_ref().map(|e| {
            let terms = e.v.len() / kc;
            let (v, codes) = exit_fit::file_basis(&e.v, kc, terms, round.budget.is_some());
            (v, codes, terms)
        });
        let projector = v
            .as_ref()
            .map(|(v, _, terms)| exit_fit::Projector::new(&shape, v, *terms));
        let (model, projection) = fit_pass::fit_colours(
            op,
            factors,
            opts,
            round,
            source,
            ckpt,
            fit_resume.take(),
            &mut stages.choose_steps,
            projector,
        )?;
        stages.fit += fit_start.elapsed().as_secs_f64();
        stages.fitting_passes += op.passes() - passes_before;
        // a round the projection already shows over the budget is not
        // measured
        let request = exit_fit::Request {
            terms: opts.exit_terms,
            u_budget: opts.quantize.map(|b| b * EXIT_U_SHARE),
            file_budget: opts.quantize,
            basis: v.as_ref().map(|(v, _, _)| v.as_slice()),
            projected: projection.as_ref(),
            v_codes: v.as_ref().and_then(|(_, codes, _)| codes.as_ref()),
            mem_budget: opts.mem_budget,
            decided_near,
        };
        let (model, stats) = exit_fit::fit_with(model, source, &request, op.progress(), &stop)?;
        exit.passes += stats.passes;
        exit.bytes_read += stats.bytes_read;
        exit.sample_points = exit.sample_points.max(stats.sample_points);
        exit.kept = stats.kept;
        exit.pending = stats.pending.clone();
        let measured = stats.measured || stats.pending.is_some() || opts.exit_terms == 0;
        stages.exit_basis += stats.basis_seconds;
        stages.exit_projection += stats.projection_seconds;
        stages.exit_measure += stats.measure_seconds;
        match next_round(opts, round, &model, &stats) {
            None => {
                debug_assert!(
                    measured,
                    "an unmeasured round is over its budget or pending"
                );
                break model;
            }
            Some(next) => round = next,
        }
    };
    stages.exit_passes = exit.passes;
    // the budget the file keeps is the caller's (a round with exit terms
    // quantizes the Tucker terms to a share of it)
    let mut model = model;
    if let (Some(b), Some(q)) = (opts.quantize, model.header.quantization.as_mut()) {
        q.budget = b;
        if model.header.exit_terms > 0 {
            q.rounds = round.number;
        }
    }
    Ok((model, exit, stages))
}

/// How near two files' estimated bytes (a share of the smaller) are built
/// both, the smaller kept, rather than trusting the estimate: on a 180 MB
/// `generate` dataset at EPS 1e-4 the estimate from 16 of 64 blocks put
/// the small model's file 1.5% under the default's, which was 1.5% the
/// smaller.
const ESTIMATE_CLOSE: f64 = 0.03;

/// `model` with its correction layer for bound `eps`, or (where
/// `shrink_model` asks) the small models [`super::options::SMALL_BASE`]
/// and [`super::options::TINY_BASE`] without exit terms with theirs,
/// whichever file is smallest: where the layer predicts most blocks from
/// their own rows the model's bytes buy little (on chessboard8 at 1% of
/// the peak the model predicted some blocks, yet the small model's file
/// was half the size). A layer of up to 16 blocks is built over every
/// model; a larger one's bytes are first estimated from a sample of its
/// blocks over each ([`super::correct::estimate`], one block in eight),
/// and only the layers of the smallest estimate and of those within
/// [`ESTIMATE_CLOSE`] of it are built. The smaller models' compressions
/// take no checkpoint (each is a few passes of a rank-1 or rank-2 model)
/// but stop as the first does.
fn layered(
    model: Model,
    eps: f64,
    source: &dyn RowSource,
    opts: &CompressOptions,
    progress: &dyn Progress,
    ckpt: &Checkpointer,
) -> Result<(Model, CorrectStats)> {
    use super::correct::{correct, estimate};
    use crate::model::Representation;
    let stop = || ckpt.interrupted();
    let layer = |m: Model| correct(m, source, eps, opts.mem_budget, progress, &stop);
    let mut bases: Vec<CompressOptions> = Vec::new();
    for (t, p) in [super::options::SMALL_BASE, super::options::TINY_BASE] {
        let small = CompressOptions {
            terms: t.min(opts.terms),
            degree: p.min(opts.degree),
            exit_terms: 0,
            shrink_model: false,
            max_abs_error: None,
            ..opts.clone()
        };
        let key = |o: &CompressOptions| (o.terms, o.degree, o.exit_terms);
        if key(&small) != key(opts) && bases.iter().all(|b| key(b) != key(&small)) {
            bases.push(small);
        }
    }
    if !opts.shrink_model || bases.is_empty() {
        return layer(model);
    }
    let start = Instant::now();
    // what the choice cost beside the kept layer's own pass
    let mut spent = CorrectStats::default();
    let mut candidates = vec![model];
    for small in &bases {
        progress.stage("correction: a smaller model beneath");
        let quiet = Checkpointer::disabled(ckpt.stop_flag());
        let (other, other_stats) = match compress_resumable(source, small, progress, &quiet, None) {
            // a stop here is the run's: its own checkpoint (if any) resumes it
            Err(e @ crate::Error::Interrupted { .. }) => {
                return Err(ckpt.interrupted().err().unwrap_or(e));
            }
            other => other?,
        };
        spent.passes += other_stats.passes;
        spent.bytes_read += other_stats.bytes_read;
        spent.rebuilt_passes += other_stats.passes;
        candidates.push(other);
    }
    let len = |m: &Model| m.encoded_len().unwrap_or(u64::MAX);
    // the files' estimated bytes where a sample of blocks decides: the
    // layers built are the smallest estimate's and those near it
    let build: Vec<bool> = match estimate::samples_a_part(&source.shape()) {
        true => {
            progress.stage("correction: each model's layer from a sample of blocks");
            let models: Vec<&Model> = candidates.iter().collect();
            let each = estimate::estimate_each(&models, source, eps, opts.mem_budget, &stop)?;
            if let Some(e) = each.first() {
                spent.bytes_read += 4 * e.values;
                spent.estimated_blocks = e.blocks;
            }
            let files: Vec<f64> = candidates
                .iter()
                .zip(&each)
                .map(|(m, e)| len(m) as f64 + e.bytes)
                .collect();
            let least = files.iter().copied().fold(f64::INFINITY, f64::min);
            files
                .iter()
                .map(|&f| f - least <= ESTIMATE_CLOSE * least)
                .collect()
        }
        // a few blocks: every layer built
        false => vec![true; candidates.len()],
    };
    // every model's passes count in the kept file's header
    let fitted: usize = candidates.iter().map(|m| m.header.passes).sum();
    let mut kept: Option<(Model, CorrectStats)> = None;
    for (m, built) in candidates.into_iter().zip(build) {
        if !built {
            continue;
        }
        let (layered, s) = layer(m)?;
        let better = kept.as_ref().is_none_or(|(k, _)| len(&layered) < len(k));
        let beaten = match better {
            true => kept.replace((layered, s)),
            false => Some((layered, s)),
        };
        if let Some((_, lost)) = beaten {
            spent.passes += lost.passes;
            spent.bytes_read += lost.bytes_read;
        }
    }
    let (mut kept, mut stats) = kept.expect("the smallest estimate's layer is built");
    // every model's fit, the kept layer's pass and the layers not kept
    kept.header.passes = fitted + stats.passes + (spent.passes - spent.rebuilt_passes);
    stats.passes += spent.passes;
    stats.bytes_read += spent.bytes_read;
    stats.rebuilt_passes = spent.rebuilt_passes;
    stats.estimated_blocks = spent.estimated_blocks;
    stats.seconds = start.elapsed().as_secs_f64();
    Ok((kept, stats))
}

/// What the first fitting pass of a compression quantizes to: the file's
/// budget, or with exit terms the Tucker terms' share of it measured
/// against the *final* error, which the exit terms lower by `gain` (as
/// the early basis predicts it, [`exit_fit::early_basis`], at least
/// [`LEAST_GAIN`]; the prediction runs low, so it is taken as it is,
/// where a second round takes 90% of the measured gain), else as
/// [`tucker_share`] guesses it.
pub(crate) fn first_round(opts: &CompressOptions, gain: Option<f64>) -> fit_pass::Round {
    let budget = opts.quantize.map(|b| {
        if opts.exit_terms > 0 {
            match gain {
                Some(gain) => b * (1.0 - EXIT_U_SHARE) * gain.max(LEAST_GAIN),
                None => tucker_share(b),
            }
        } else {
            b
        }
    });
    fit_pass::Round { number: 1, budget }
}

/// The least gain a first round assumes: a sample whose errors the exit
/// terms almost remove would otherwise leave the Tucker terms no budget.
const LEAST_GAIN: f64 = 0.05;

/// After a round with exit terms: whether the file kept its budget (the
/// quantized Tucker terms' added error plus the exit terms' rounding,
/// against the final error without them: `exit_fit::fit` measures it), and
/// if not, the next round: the Tucker terms' share from the gain the exit
/// terms showed (10% under it), then f32 sections; f32 sections at once
/// where the error is too concentrated to measure the budget
/// ([`exit_fit::MIN_SPREAD_ROWS`]). A file is never written over its
/// budget.
fn next_round(
    opts: &CompressOptions,
    round: fit_pass::Round,
    model: &Model,
    stats: &exit_fit::ExitStats,
) -> Option<fit_pass::Round> {
    let budget = opts.quantize?;
    let q = model.header.quantization.as_ref()?;
    if stats.kept && stats.concentrated {
        // its budget cannot be measured: f32 sections
        return Some(fit_pass::Round {
            number: round.number + 1,
            budget: None,
        });
    }
    if !stats.kept || q.added_mse_fraction <= budget {
        return None;
    }
    let next = match round.number {
        1 => stats
            .gain
            .map(|gain| budget * (1.0 - EXIT_U_SHARE) * gain * 0.9),
        _ => None,
    };
    Some(fit_pass::Round {
        number: round.number + 1,
        budget: next,
    })
}

/// How a run is laid out: the solver `auto` picks, the bytes kept resident
/// for the model and the solver, and the row blocks the rest of the budget
/// allows.
pub(super) struct Setup {
    pub solver: Solver,
    pub resident: u64,
    pub plan: BlockPlan,
    pub aligner: Aligner,
}

impl Setup {
    /// The layout of a compression of `source` with `opts`, for a caller
    /// that keeps `extra_resident` bytes more and needs `extra_per_row`
    /// bytes of scratch per row of a block (a sweep's candidates).
    pub fn new(
        source: &dyn RowSource,
        opts: &CompressOptions,
        extra_resident: u64,
        extra_per_row: u64,
    ) -> Result<Setup> {
        opts.check()?;
        let shape = source.shape();
        let (n, k, c) = (shape.rows() as u64, shape.offsets() as u64, shape.c);
        let np = opts.degree as u64 + 1;
        let solver = opts.resolved_solver(&shape);
        // with exit terms, the fitting pass projects onto them
        let exit_terms = opts.exit_terms.min(shape.row_len());
        let (projection, projection_per_row) = match exit_terms {
            0 => (0, 0),
            s => exit_fit::Projector::bytes(&shape, s, BlockPlan::chunk_rows_for(shape.row_len())),
        };
        // the model being built, plus what the solver keeps
        let resident = opts.model_bytes(&shape)
            + solver.state_bytes(n as usize, k as usize, opts.terms, &opts.subspace)
            + projection
            + extra_resident;
        let plan = BlockPlan::within(
            &shape,
            opts.mem_budget,
            resident,
            &format!(
                "the model being built and the {} solver's state",
                solver.name()
            ),
            AlignedOperator::scratch_per_row(k as usize)
                + c * np * 4
                + 64
                + projection_per_row
                + extra_per_row,
        )?;
        Ok(Setup {
            solver,
            resident,
            plan,
            aligner: Aligner::new(&shape, opts.shift),
        })
    }
}

/// Runs `solver` (resumed from `record` if given): the T terms.
pub(super) fn factor(
    op: &AlignedOperator<'_>,
    opts: &CompressOptions,
    solver: Solver,
    ckpt: &Checkpointer,
    record: Option<crate::checkpoint::Loaded>,
) -> Result<Factors> {
    match solver {
        Solver::Rank1 => rank1::solve(op, opts.terms, &opts.rank1, ckpt, record),
        Solver::Gram => gram::solve(op, opts.terms, ckpt, record),
        Solver::Krylov => krylov::solve(op, opts.terms, &opts.subspace, ckpt, record),
        _ => subspace::solve(op, opts.terms, &opts.subspace, ckpt, record),
    }
}
