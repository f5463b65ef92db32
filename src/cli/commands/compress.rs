//! `compress` with the paper's model (tucker); other methods and target
//! runs are handed on from here.

use std::fmt;
use std::path::Path;

use serde::Serialize;

use super::capture::Converted;
use super::driver::{self, Fit, Written};
use super::{
    Accuracy, DEFAULT_DEGREE, DEFAULT_TERMS, Wrote, baseline, compress_options, emit, target,
};
use crate::cli::args::CompressArgs;
use crate::cli::values::Quantize;
use sssfactor::budget::human;
use sssfactor::capture::BadImage;
use sssfactor::checkpoint::Stage;
use sssfactor::dataset::RowSource;
use sssfactor::error::{Error, Result};
use sssfactor::model::{Method, Model};
use sssfactor::pipeline::{self, CompressOptions, CompressStats};
use sssfactor::quant::Quantization;
use sssfactor::render::image::FloatImage;
use sssfactor::render::measure::{self, RenderError};
use sssfactor::solve::{Solver, TermReport};

pub(super) fn compress(a: &CompressArgs, quiet: bool) -> Result<()> {
    if let Some(path) = &a.report {
        sssfactor::output::check_destination(path, a.force)?;
    }
    let exit_terms = a.exit_terms.unwrap_or(0);
    let method = a.method.unwrap_or(Method::Tucker);
    if exit_terms > 0 && (method != Method::Tucker || a.target.is_set()) {
        return Err(Error::Option {
            option: "--exit-terms",
            reason: "exit terms extend the tucker model at a given -T, -P (not --method \
                     peers/nmf); with a --target-* the run chooses them (0 keeps the paper's model)"
                .into(),
        });
    }
    if a.target.is_set() {
        if method != Method::Tucker && a.degree.is_some() {
            return Err(Error::Option {
                option: "-P",
                reason: format!("--method {} has no colour polynomial", method.name()),
            });
        }
        return target::compress_to_target(a, quiet);
    }
    if method != Method::Tucker {
        return baseline::compress_baseline(a, method, quiet);
    }
    let opts = CompressOptions {
        quantize: a
            .quantize
            .unwrap_or(Quantize::Budget(sssfactor::quant::DEFAULT_BUDGET))
            .budget(),
        exit_terms,
        ..compress_options(
            a.terms.unwrap_or(DEFAULT_TERMS),
            a.degree.unwrap_or(DEFAULT_DEGREE),
            a.budget.mem_budget,
            &a.solver,
        )?
    };
    let fit = Fit {
        identity: &|data| pipeline::identity(data, &opts),
        fit: &|data, progress, ckpt, resume| {
            pipeline::compress_resumable(data, &opts, progress, ckpt, resume)
        },
    };
    if let Some(run) = driver::run(a, quiet, fit)? {
        let summary = Summary::new(a, &opts, &run);
        let h = &run.model.header;
        let label = format!(
            "T={} P={} S={}, {}",
            h.terms,
            h.degree,
            h.exit_terms,
            human(run.factored)
        );
        write_report(a, &summary, &run.data, &run.model, &label, None)?;
        emit(&summary, a.json)?;
    }
    Ok(())
}

/// `--report`: the page of a compression, its summary and the file's
/// spot render beside the data's; `rendered` holds both where the run
/// made them already (a target run measures its choice's render error).
pub(super) fn write_report<M: sssfactor::model::Representation>(
    a: &CompressArgs,
    summary: &dyn fmt::Display,
    data: &dyn RowSource,
    model: &M,
    label: &str,
    rendered: Option<(&measure::Reference, RenderError, FloatImage)>,
) -> Result<()> {
    let Some(path) = &a.report else { return Ok(()) };
    let made;
    let (reference, error, image) = match rendered {
        Some(r) => r,
        None => {
            let spot = measure::builtin("spot").expect("a built-in scene");
            made = measure::Reference::new(data, "spot", &spot)?;
            let (error, image) = made.render(model)?;
            (&made, error, image)
        }
    };
    let shown = super::report::Shown {
        label: label.to_string(),
        image,
        psnr: error.psnr,
    };
    let title = format!("sssfactor compress: {}", a.output.display());
    super::report::compressed(&title, summary, &a.input, data.shape(), reference, shown)?
        .write(path, a.force)
}

/// What `compress` reports (docs/cli.md lists the keys).
#[derive(Serialize)]
struct Summary<'a> {
    input: &'a Path,
    output: &'a Path,
    shape: [u64; 5],
    #[serde(rename = "T")]
    terms_count: usize,
    #[serde(rename = "P")]
    degree: usize,
    method: Method,
    solver: &'a str,
    /// The solver was auto's choice.
    #[serde(skip)]
    auto: bool,
    passes: usize,
    seconds: f64,
    solver_seconds: f64,
    fit_seconds: f64,
    bytes_read: u64,
    throughput_gb_s: f64,
    #[serde(flatten)]
    accuracy: Accuracy,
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
    checkpoint: Option<&'a Path>,
    checkpoints_written: usize,
    checkpoint_seconds: f64,
    #[serde(skip_serializing_if = "Option::is_none")]
    capture: Option<CaptureSummary<'a>>,
    #[serde(skip_serializing_if = "Option::is_none")]
    bad_images: Option<Option<&'a [BadImage]>>,
}

/// How a capture folder given to `compress` was converted.
#[derive(Serialize)]
pub(super) struct CaptureSummary<'a> {
    images: usize,
    bad_images: Option<&'a [BadImage]>,
    convert_seconds: f64,
    dataset: &'a Path,
    dataset_kept: bool,
    reused_dataset: bool,
}

impl<'a> CaptureSummary<'a> {
    pub(super) fn of(c: &'a Converted) -> Self {
        CaptureSummary {
            images: c.images,
            bad_images: c.bad_images.as_deref(),
            convert_seconds: c.seconds,
            dataset: &c.dataset,
            dataset_kept: c.keep,
            reused_dataset: c.reused,
        }
    }
}

impl<'a> Summary<'a> {
    fn new(
        a: &'a CompressArgs,
        opts: &CompressOptions,
        run: &'a Written<Model, CompressStats>,
    ) -> Self {
        let (h, stats) = (&run.model.header, &run.stats);
        let original = run.data.shape().f32_bytes();
        Summary {
            input: &a.input,
            output: &a.output,
            shape: h.shape,
            terms_count: h.terms,
            degree: h.degree,
            method: h.method,
            solver: &h.solver.name,
            auto: opts.solver == Solver::Auto,
            passes: stats.passes,
            seconds: stats.seconds,
            solver_seconds: stats.solver_seconds,
            fit_seconds: stats.fit_seconds,
            bytes_read: stats.bytes_read,
            throughput_gb_s: stats.bytes_read as f64 / stats.seconds.max(1e-9) / 1e9,
            accuracy: Accuracy::of(h, original, run.factored),
            quantization: h.quantization.as_ref(),
            quantize_unmet_budget: opts.quantize.filter(|_| h.quantization.is_none()),
            exit_terms: h.exit_terms,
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
            checkpoint: run.ckpt.path(),
            checkpoints_written: stats.checkpoints_written,
            checkpoint_seconds: stats.checkpoint_seconds,
            capture: run.capture.as_ref().map(CaptureSummary::of),
            bad_images: run.capture.as_ref().map(|c| c.bad_images.as_deref()),
        }
    }
}

impl fmt::Display for Summary<'_> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let wrote = Wrote {
            path: self.output,
            bytes: self.accuracy.factored_bytes,
            shape: None,
        };
        writeln!(f, "{wrote}")?;
        writeln!(
            f,
            "  {:.2} s, {} passes over the data ({} read, {:.2} GB/s), solver {}{}",
            self.seconds,
            self.passes,
            human(self.bytes_read),
            self.throughput_gb_s,
            self.solver,
            if self.auto { " (auto)" } else { "" }
        )?;
        write!(f, "{}", self.accuracy)?;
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
            writeln!(
                f,
                "  exit terms: S = {} (the error seen from the exit point; 2 passes)",
                self.exit_terms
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
        if self.effective_terms < self.terms_count {
            writeln!(
                f,
                "  note: the data's aligned mean has rank {} < T = {}; the remaining terms are zero",
                self.effective_terms, self.terms_count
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

/// One line on what quantizing cost: "quantized: +0.9% MSE (budget 2%),
/// unquantized RMSE 3.8479e-4" (of the Tucker terms, before any exit
/// terms).
/// A file's quantization in one line; with the number of exit terms the
/// file holds (the unquantized error is measured before them).
pub(super) struct QuantizedLine<'a>(pub &'a Quantization, pub usize);

impl fmt::Display for QuantizedLine<'_> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let q = self.0;
        write!(
            f,
            "quantized: {:+.2}% MSE (budget {}%), unquantized RMSE {:.4e}",
            q.added_mse_fraction * 100.0,
            q.budget * 100.0,
            q.unquantized.rmse,
        )?;
        match q.tucker_added_mse_fraction {
            // a file of this build: the whole model's figures
            Some(tucker) => write!(
                f,
                " (the whole model; the Tucker terms alone {:+.2}%)",
                tucker * 100.0
            )?,
            None if self.1 > 0 => f.write_str(" (the Tucker terms, before exit terms)")?,
            None => {}
        }
        if q.limited_by == sssfactor::quant::LimitedBy::Precision {
            f.write_str(", steps at f32 precision (the model is exact to rounding)")?;
        }
        if q.attempts > 1 {
            write!(f, ", {} fitting passes", q.attempts)?;
        }
        if q.rounds > 1 {
            write!(f, ", {} rounds (the exit terms' gain measured)", q.rounds)?;
        }
        if q.refined_rows > 0 {
            write!(f, ", {} rows with finer steps of their own", q.refined_rows)?;
        }
        Ok(())
    }
}
