//! `compress --target-rmse | --target-psnr | --max-bytes`: the smallest
//! file meeting an error, or the most accurate within a size, chosen among
//! the tucker model's (T, P) (run as a [`pipeline::sweep`]), its exit terms,
//! and plain NMF's ranks, and said what was chosen and why.

use std::fmt;
use std::time::Instant;

use serde::Serialize;

use super::capture::{Converted, convert_for_compress};
use super::driver;
use super::files::file_len;
use super::job::Job;
use super::summary::{Compressed, Cost, emit, write_report};
use crate::cli::bars::rows_bar;
use sssfactor::budget::human;
use sssfactor::checkpoint::journal::Journal;
use sssfactor::dataset::RowSource;
use sssfactor::error::{Error, Result};
use sssfactor::model::{Method, Representation};
use sssfactor::pipeline::target::{
    self, RankRuledOut, RankSampled, RankTried, Target, TargetOptions,
};
use sssfactor::render::measure;

/// `compress --target-*`: the candidates in one sweep pass after the
/// solver's, the choice measured exactly in one more, then its model
/// (built from the sweep's spill) written: one pass more than a plain
/// compress. Checkpointed as a journal of its fits (OUTPUT.ckpt, after
/// each one): SIGINT or SIGTERM stop it at the next unit of work, and
/// `--resume` reads the finished fits back and writes the bytes an
/// uninterrupted run writes.
pub(super) fn compress_to_target(job: &Job, opts: &TargetOptions) -> Result<()> {
    let start = Instant::now();
    let paths = &job.paths;
    let early = &paths.checkpoint;
    driver::checkpoint_is_ours(job)?;
    if job.resume && !job.force && paths.output.exists() && early.exists() {
        return finish_completed(job, opts);
    }
    sssfactor::output::check_destination(&paths.output, job.force)?;
    if paths.checkpointing && !job.resume && !job.force && early.exists() {
        return Err(Error::CheckpointExists {
            path: early.clone(),
        });
    }
    // a capture folder is converted once into a working dataset, removed
    // again unless --keep-dataset or a checkpoint will resume it
    let capture = if job.is_capture() {
        Some(convert_for_compress(job)?)
    } else {
        None
    };
    let result = target_run(job, opts, capture.as_ref(), start);
    let resumable = matches!(
        result,
        Err(Error::Interrupted {
            checkpoint: Some(_)
        })
    );
    if let Some(c) = capture.as_ref().filter(|c| !c.keep && !resumable) {
        let _ = std::fs::remove_file(&c.dataset);
    }
    result
}

/// A target run's identity: the tucker options' (the largest T and P),
/// how the input was read, and what the search chooses among.
fn identity(
    job: &Job,
    opts: &TargetOptions,
    data: &dyn RowSource,
    capture: Option<&Converted>,
) -> Result<serde_json::Value> {
    let tucker = sssfactor::pipeline::identity(data, &opts.compress);
    let mut json = driver::completed_identity(job, tucker, capture)?.to_json();
    json["search"] = opts.identity();
    Ok(json)
}

/// `--resume` of a target run killed after its output was renamed into
/// place but before its checkpoint was removed: the checkpoint is this
/// run's (the same identity, but for the input's modification time), so
/// the run is done and the checkpoint goes; otherwise the output is
/// another run's, not overwritten without --force.
fn finish_completed(job: &Job, opts: &TargetOptions) -> Result<()> {
    driver::finish_completed_if(job, &job.paths.checkpoint, |_, saved, data| {
        let mut now = identity(job, opts, data, None)?;
        now["reading"]["mtime_ns"] = saved["reading"]["mtime_ns"].clone();
        Ok(now == *saved)
    })
}

/// The body of [`compress_to_target`], on an opened input.
fn target_run(
    job: &Job,
    opts: &TargetOptions,
    capture: Option<&Converted>,
    start: Instant,
) -> Result<()> {
    let data = driver::compress_input(job, capture)?;
    let ckpt = driver::checkpointer(job, identity(job, opts, &data, capture)?)?
        .reading(data.read_digest());
    let resume = driver::start_point(job, &ckpt)?;
    sssfactor::pipeline::sweep::remove_stale_spill_dirs(&job.paths.output)?;
    if let (Some(r), Some(path)) = (&resume, ckpt.path()) {
        driver::same_content(&data, r, path)?;
    }
    let journal = Journal::new(ckpt, resume)?;
    if let (Some((steps, last)), Some(path), false) =
        (journal.position(), job.paths.checkpoint(), job.quiet)
    {
        eprintln!(
            "resuming from {}: {steps} fit{} done, the last {last}",
            path.display(),
            if steps == 1 { "" } else { "s" }
        );
    }
    let bar = rows_bar(job.silent());
    let output = &job.paths.output;
    let spill = sssfactor::pipeline::sweep::spill_dir(output)?;
    let found = target::search_journaled(&data, opts, spill.path(), &bar, &journal);
    drop(spill);
    // a search that failed (a target no file meets) would fail again: its
    // journal goes; an interrupted one's stays for --resume
    if let Err(e) = &found
        && !matches!(e, Error::Interrupted { .. })
    {
        journal.remove()?;
    }
    let found = driver::reported(found, &bar, job.json)?;
    let (model, stats, render) = (found.model, found.stats, found.render);
    bar.set_message("writing");
    model.save(output, job.force)?;
    journal.remove()?;
    bar.finish_and_clear();
    let factored = file_len(output)?;
    // the chosen file's spot render against the data's, as eval reports it
    let spot = measure::builtin("spot").expect("a built-in scene");
    let reference = measure::Reference::new(&data, "spot", &spot)?;
    let (spot_error, spot_image) = reference.render(&model)?;
    let spot_psnr = spot_error.psnr;
    let goal = opts.target;
    let h = model.header();
    let original = data.shape().f32_bytes();
    let seconds = start.elapsed().as_secs_f64();
    let cost = Cost {
        passes: h.passes,
        seconds,
        bytes_read: stats.bytes_read,
    };
    let run = Compressed::new(job, h, &h.solver.name, (original, factored), cost, None);
    let summary = TargetSummary {
        throughput_gb_s: run.throughput_gb_s(),
        run,
        degree: h.degree,
        exit_terms: h.exit_terms,
        solver_seconds: stats.solver_seconds,
        sweep_seconds: stats.sweep_seconds,
        sweep_rows: stats.sweep_rows,
        choice_seconds: stats.choice_seconds,
        exit_seconds: stats.exit_seconds,
        baseline_seconds: stats.baseline_seconds,
        correction_seconds: stats.correction_seconds,
        correction_passes: stats.correction_passes,
        correction_sample_rows: stats.correction_sample_rows,
        correction: h.correction.as_ref(),
        spot_psnr,
        render,
        target: TargetValue {
            option: crate::cli::words::flag(goal.setting()),
            value: match goal {
                Target::Rmse(x) | Target::Psnr(x) | Target::RenderPsnr(x) => TargetNumber::Error(x),
                Target::MaxBytes(b) => TargetNumber::Bytes(b),
            },
        },
        candidates: stats.candidates,
        candidates_encoded: stats.encoded,
        candidates_measured_exactly: stats.measured,
        exit_term_fits: stats.exit_fits,
        exit_fits_measured: stats.exit_measured,
        methods_tried: opts.methods.names(),
        ranks_tried: stats.ranks_tried,
        ranks_ruled_out: stats.ranks_ruled_out,
        ranks_sampled: stats.ranks_sampled,
        why_method: found.why.to_string(),
        max_terms: opts.compress.terms,
        max_degree: opts.compress.degree,
    };
    let label = match h.method {
        Method::Tucker => format!(
            "T={} P={} S={}, {}",
            h.terms,
            h.degree,
            h.exit_terms,
            human(factored)
        ),
        m => format!("{} K={}, {}", m.name(), h.terms, human(factored)),
    };
    write_report(
        job,
        &summary,
        &data,
        &model,
        &label,
        Some((&reference, spot_error, spot_image)),
    )?;
    emit(&summary, job.json)?;
    Ok(())
}

/// What `compress --target-*` reports.
#[derive(Serialize)]
struct TargetSummary<'a> {
    #[serde(flatten)]
    run: Compressed<'a>,
    #[serde(rename = "P")]
    degree: usize,
    /// S, exit terms the choice holds (0 unless the paper's model could
    /// not meet an error target).
    exit_terms: usize,
    solver_seconds: f64,
    sweep_seconds: f64,
    /// Rows the sweep measured each candidate on (`--sweep-rows`).
    sweep_rows: usize,
    /// Seconds of the tucker choice's own fits, of the fits with exit
    /// terms, and of the baseline's ranks.
    choice_seconds: f64,
    exit_seconds: f64,
    baseline_seconds: f64,
    /// Seconds of the correction layer's candidate (an RMSE or PSNR
    /// target): its small model and layers; and its passes (the small
    /// model's and one per layer built: a layer that a sample of its
    /// blocks shows larger than the search's file is not built).
    correction_seconds: f64,
    correction_passes: usize,
    /// Where the correction layer was judged on a sample of its blocks
    /// before its model was built, the sample's rows (a layer judged
    /// unable to beat the search's file there is not built); else null.
    correction_sample_rows: Option<usize>,
    /// The chosen file's correction layer (the header's object), or null.
    correction: Option<&'a sssfactor::model::CorrectionInfo>,
    throughput_gb_s: f64,
    target: TargetValue,
    candidates: usize,
    candidates_encoded: usize,
    candidates_measured_exactly: usize,
    /// Files with exit terms the search fitted (quantized candidates with
    /// 4 to 64 exit terms, docs/guarantees.md).
    exit_term_fits: usize,
    /// Those of them judged by measured figures (the rest by the
    /// projection's prediction alone): an RMSE or PSNR search measures
    /// only the file it chooses and those its prediction leaves in doubt
    /// (within 0.1% of the target); a candidate the prediction puts over
    /// its budget is counted here though it makes no measuring pass.
    exit_fits_measured: usize,
    /// The methods chosen among: tucker (its T, P and exit terms) and nmf
    /// (its ranks), or the one `--method` names.
    methods_tried: Vec<&'static str>,
    /// The baseline's ranks fitted, with their RMSE and bytes.
    ranks_tried: Vec<RankTried>,
    /// The baseline's ranks not fitted: no file of that rank can meet the
    /// target (its RMSE at least, its PSNR at most, from the data's
    /// spectrum).
    ranks_ruled_out: Vec<RankRuledOut>,
    /// The baseline's ranks fitted to a sample of rows first (the sweep's
    /// drawn rows), with their sample files' RMSE: only the lowest rank
    /// within 3% of an RMSE or PSNR target is then fitted to every row.
    ranks_sampled: Vec<RankSampled>,
    /// Why this method (empty when only one was tried).
    why_method: String,
    /// PSNR (dB) of the chosen file's render under the built-in spot scene
    /// against the data's (as `eval` reports it).
    spot_psnr: f64,
    /// For --target-render-psnr, the chosen file's render error under the
    /// target's scene (as `eval --render SCENE` reports it).
    #[serde(skip_serializing_if = "Option::is_none")]
    render: Option<measure::RenderError>,
    #[serde(rename = "max_T")]
    max_terms: usize,
    #[serde(rename = "max_P")]
    max_degree: usize,
}

/// The target given: its option and value.
#[derive(Serialize)]
struct TargetValue {
    option: &'static str,
    value: TargetNumber,
}

/// A target's value: an RMSE or PSNR, or bytes.
#[derive(Clone, Copy, Serialize)]
#[serde(untagged)]
enum TargetNumber {
    Error(f64),
    Bytes(u64),
}

/// As JSON writes it (46.0, 0.002, 12288), in the text as in `--json`.
impl fmt::Display for TargetNumber {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&serde_json::to_string(self).map_err(|_| fmt::Error)?)
    }
}

impl fmt::Display for TargetSummary<'_> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let exit = match self.exit_terms {
            0 => String::new(),
            s => format!(", S = {s} exit terms"),
        };
        let chose = match self.run.method {
            Method::Tucker => format!("T = {}, P = {}{exit}", self.run.terms, self.degree),
            m => format!("{}, rank K = {}", m.name(), self.run.terms),
        };
        writeln!(
            f,
            "chose {chose} for {} {}: wrote {} ({})",
            self.target.option,
            self.target.value,
            self.run.output.display(),
            human(self.run.size.factored_bytes)
        )?;
        let mut tried = Vec::new();
        if self.candidates > 0 {
            tried.push(format!(
                "{} tucker candidates (T up to {}, P up to {})",
                self.candidates, self.max_terms, self.max_degree
            ));
        }
        if self.exit_term_fits > 0 {
            tried.push(format!("{} with exit terms", self.exit_term_fits));
        }
        if !self.ranks_tried.is_empty() {
            let ranks: Vec<String> = self
                .ranks_tried
                .iter()
                .map(|r| r.rank.to_string())
                .collect();
            let name = self.methods_tried.last().copied().unwrap_or("nmf");
            tried.push(format!("{name} ranks {}", ranks.join(", ")));
        }
        if !self.ranks_ruled_out.is_empty() {
            let ranks: Vec<String> = self
                .ranks_ruled_out
                .iter()
                .map(|r| r.rank.to_string())
                .collect();
            let name = self.methods_tried.last().copied().unwrap_or("nmf");
            tried.push(format!(
                "{name} ranks {} ruled out by the data's spectrum",
                ranks.join(", ")
            ));
        }
        writeln!(
            f,
            "  {} in {} passes over the data, {:.2} s",
            tried.join(" and "),
            self.run.passes,
            self.run.seconds
        )?;
        if !self.why_method.is_empty() {
            writeln!(f, "  method: {}", self.why_method)?;
        }
        let why = if self.target.option == "--max-bytes" {
            "the most accurate file within the size"
        } else {
            "the smallest file meeting the target"
        };
        if self.run.method == Method::Tucker {
            writeln!(
                f,
                "  why: {why}; {} candidates encoded for their size, {} measured exactly \
                 (the choice's error is measured, not estimated)",
                self.candidates_encoded, self.candidates_measured_exactly
            )?;
        } else {
            writeln!(
                f,
                "  why: {why}; {} ranks fitted, each measured exactly",
                self.ranks_tried.len()
            )?;
        }
        write!(f, "{}", self.run.accuracy_line())?;
        if let Some(r) = self.render.as_ref().filter(|r| r.scene != "spot") {
            writeln!(
                f,
                "  render of {}: PSNR {:.2} dB against the data's",
                r.scene, r.psnr
            )?;
        }
        writeln!(
            f,
            "  spot render: PSNR {:.2} dB against the data's",
            self.spot_psnr
        )
    }
}
