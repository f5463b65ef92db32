//! `compress` with the paper's model (tucker); other methods and target
//! runs are handed on from here.

use std::fmt;

use serde::Serialize;

use super::capture::CaptureSummary;
use super::driver::{self, Written};
use super::job::{Job, Plan};
use super::summary::{Compressed, Cost, QuantizedLine, emit, write_report};
use super::{baseline, target};
use crate::cli::args::CompressArgs;
use sssfactor::budget::human;
use sssfactor::capture::BadImage;
use sssfactor::checkpoint::Stage;
use sssfactor::dataset::RowSource;
use sssfactor::error::Result;
use sssfactor::model::Model;
use sssfactor::model::{CorrectionInfo, Quantization};
use sssfactor::pipeline::correct::CorrectStats;
use sssfactor::pipeline::{CompressOptions, CompressStats, StageSeconds};
use sssfactor::solve::{Solver, TermReport};

/// `compress`: the command line checked into a job, run by its plan.
pub(super) fn compress(a: &CompressArgs, quiet: bool) -> Result<()> {
    let job = Job::new(a, quiet)?;
    match &job.plan {
        Plan::Target(opts) => target::compress_to_target(&job, opts),
        Plan::Baseline(opts) => baseline::compress_baseline(&job, opts),
        Plan::Tucker(opts) => compress_tucker(&job, opts),
    }
}

/// The paper's model at the job's -T and -P.
fn compress_tucker(job: &Job, opts: &CompressOptions) -> Result<()> {
    if let Some(run) = driver::run(job, opts)? {
        let summary = Summary::new(job, opts, &run);
        let h = &run.model.header;
        let label = format!(
            "T={} P={} S={}, {}",
            h.terms,
            h.degree,
            h.exit_terms,
            human(run.factored)
        );
        write_report(job, &summary, &run.data, &run.model, &label, None)?;
        emit(&summary, job.json)?;
    }
    Ok(())
}

/// What `compress` reports (docs/cli.md lists the keys).
#[derive(Serialize)]
struct Summary<'a> {
    #[serde(flatten)]
    run: Compressed<'a>,
    #[serde(rename = "P")]
    degree: usize,
    /// The solver was auto's choice.
    #[serde(skip)]
    auto: bool,
    solver_seconds: f64,
    fit_seconds: f64,
    /// Seconds by stage, the file's writing included.
    stages: Stages<'a>,
    throughput_gb_s: f64,
    /// How the sections were quantized (null: f32 sections).
    quantization: Option<&'a Quantization>,
    /// The budget quantizing was asked to keep, where it could not and
    /// the file holds f32 sections instead (a file is never written over
    /// its budget); absent otherwise.
    #[serde(skip_serializing_if = "Option::is_none")]
    quantize_unmet_budget: Option<f64>,
    /// S, the exit terms the file holds (0: the paper's model, also when
    /// the ones asked for did not lower the error).
    exit_terms: usize,
    /// The correction layer (--max-abs-error): the header's record of it
    /// and what its pass did; absent without one.
    #[serde(skip_serializing_if = "Option::is_none")]
    correction: Option<CorrectionSummary<'a>>,
    effective_terms: usize,
    all_terms_converged: bool,
    terms: &'a [TermReport],
    #[serde(skip)]
    max_iterations: usize,
    #[serde(skip)]
    tolerance: f64,
    mem_budget: u64,
    resident_bytes: u64,
    block_rows: usize,
    block_buffer_bytes: u64,
    zero_rows: u64,
    nonfinite_replaced: u64,
    resumed: bool,
    resumed_from: Option<Stage>,
    checkpoints_written: usize,
    checkpoint_seconds: f64,
    #[serde(skip_serializing_if = "Option::is_none")]
    capture: Option<CaptureSummary<'a>>,
    #[serde(skip_serializing_if = "Option::is_none")]
    bad_images: Option<Option<&'a [BadImage]>>,
}

/// A correction layer: the header's record and the pass's figures.
#[derive(Serialize)]
struct CorrectionSummary<'a> {
    #[serde(flatten)]
    info: &'a CorrectionInfo,
    #[serde(flatten)]
    pass: &'a CorrectStats,
}

/// The library's stages and the CLI's own: encoding and writing the file.
#[derive(Serialize)]
struct Stages<'a> {
    #[serde(flatten)]
    run: &'a StageSeconds,
    write: f64,
}

impl<'a> Summary<'a> {
    fn new(job: &'a Job, opts: &CompressOptions, run: &'a Written<Model, CompressStats>) -> Self {
        let (h, stats) = (&run.model.header, &run.stats);
        let original = run.data.shape().f32_bytes();
        let cost = Cost {
            passes: stats.passes,
            seconds: stats.seconds,
            bytes_read: stats.bytes_read,
        };
        let compressed = Compressed::new(
            job,
            h,
            &h.solver.name,
            (original, run.factored),
            cost,
            run.ckpt.path(),
        );
        Summary {
            throughput_gb_s: compressed.throughput_gb_s(),
            run: compressed,
            degree: h.degree,
            auto: opts.solver == Solver::Auto,
            solver_seconds: stats.solver_seconds,
            fit_seconds: stats.fit_seconds,
            stages: Stages {
                run: &stats.stages,
                write: run.write_seconds,
            },
            quantization: h.quantization.as_ref(),
            quantize_unmet_budget: opts.quantize.filter(|_| h.quantization.is_none()),
            exit_terms: h.exit_terms,
            correction: h
                .correction
                .as_ref()
                .zip(stats.correction.as_ref())
                .map(|(info, pass)| CorrectionSummary { info, pass }),
            effective_terms: h.solver.effective_terms,
            all_terms_converged: h.solver.terms.iter().all(|t| t.converged),
            terms: &h.solver.terms,
            max_iterations: h.solver.max_iterations,
            tolerance: h.solver.tolerance,
            mem_budget: opts.mem_budget,
            resident_bytes: stats.resident_bytes,
            block_rows: stats.block_rows,
            block_buffer_bytes: stats.block_buffer_bytes,
            zero_rows: h.fit.zero_rows,
            nonfinite_replaced: run.data.replaced_per_pass(),
            resumed: stats.resumed_from.is_some(),
            resumed_from: stats.resumed_from,
            checkpoints_written: stats.checkpoints_written,
            checkpoint_seconds: stats.checkpoint_seconds,
            capture: run.capture.as_ref().map(CaptureSummary::of),
            bad_images: run.capture.as_ref().map(|c| c.bad_images.as_deref()),
        }
    }
}

impl fmt::Display for Summary<'_> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let run = &self.run;
        let model = match (run.method, self.exit_terms) {
            (sssfactor::model::Method::Tucker, 0) => {
                format!("T = {}, P = {}", run.terms, self.degree)
            }
            (sssfactor::model::Method::Tucker, s) => {
                format!("T = {}, P = {}, S = {s}", run.terms, self.degree)
            }
            (m, _) => format!("{} rank K = {}", m.name(), run.terms),
        };
        writeln!(f, "{}: {model}", run.wrote())?;
        writeln!(
            f,
            "  {:.2} s, {} passes over the data ({} read, {:.2} GB/s), solver {}{}",
            run.seconds,
            run.passes,
            human(run.bytes_read),
            self.throughput_gb_s,
            run.solver,
            if self.auto { " (auto)" } else { "" }
        )?;
        write!(f, "{}", run.accuracy_line())?;
        if let Some(q) = self.quantization {
            writeln!(f, "  {}", QuantizedLine(q, self.exit_terms))?;
        }
        if let Some(budget) = self.quantize_unmet_budget {
            writeln!(
                f,
                "  not quantized: no steps kept the added error within the {}% budget, so the \
                 sections are f32 (format 1)",
                budget * 100.0
            )?;
        }
        if self.exit_terms > 0 {
            let passes = self.stages.run.exit_passes;
            writeln!(
                f,
                "  exit terms: S = {} (the error seen from the exit point; {passes} pass{} more)",
                self.exit_terms,
                if passes == 1 { "" } else { "es" }
            )?;
        }
        if let Some(c) = &self.correction {
            writeln!(
                f,
                "  correction layer: every value within {:e} (measured: {:.3e}); {} of {} \
                 blocks hold codes, {} ({} values not 0; the model alone: RMSE {:.4e}, \
                 largest error {:.3e})",
                c.info.max_abs_error,
                self.run.accuracy.max_abs_err,
                c.pass.blocks - c.pass.empty_blocks,
                c.pass.blocks,
                human(c.info.data_bytes),
                c.info.nonzero,
                c.info.model_fit.rmse,
                c.info.model_fit.max_abs_err
            )?;
        }
        let unconverged: Vec<usize> = (self.terms.iter().enumerate())
            .filter(|(_, t)| !t.converged)
            .map(|(j, _)| j + 1)
            .collect();
        if !unconverged.is_empty() {
            writeln!(
                f,
                "  note: terms {unconverged:?} stopped at --max-iterations {} before --tolerance {:e}",
                self.max_iterations, self.tolerance
            )?;
        }
        if self.effective_terms < self.run.terms {
            writeln!(
                f,
                "  note: the data's aligned mean has rank {} < T = {}; the remaining terms are zero",
                self.effective_terms, self.run.terms
            )?;
        }
        if self.nonfinite_replaced > 0 {
            writeln!(
                f,
                "  note: {} NaN or infinite input values were read as 0 (--nonfinite zero)",
                self.nonfinite_replaced
            )?;
        }
        Ok(())
    }
}
