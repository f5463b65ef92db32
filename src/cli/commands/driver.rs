//! The one driver of every checkpointed compression (tucker, peers, nmf):
//! what happens around the fit is the same for each method, so it is
//! written once.
//!
//! In order: a `--resume` of a run that had already written its output
//! finishes at once; the output and an earlier run's checkpoint are checked
//! before any work; a capture folder is converted into a working dataset;
//! the run's identity (the library's, completed with how the input was
//! read) goes into a checkpointer that SIGINT/SIGTERM stop at the next unit
//! of work; the checkpoint is resumed or discarded and stale temporary
//! files removed; the fit runs; the output is written and what only the run
//! needed (checkpoint, working dataset) is removed.

use std::path::Path;
use std::sync::Arc;
use std::sync::atomic::AtomicBool;

use serde_json::json;
use signal_hook::consts::{SIGINT, SIGTERM};

use super::capture::{Converted, convert_for_compress};
use super::files::{file_len, open_input};
use super::job::Job;
use super::summary::{outln, print_json};
use crate::cli::args::{InputLayout, NonFinite};
use crate::cli::bars::{Bar, rows_bar};
use sssfactor::checkpoint::{Checkpointer, Resume};
use sssfactor::dataset::{NpyDataset, RowSource, ZeroNonFinite};
use sssfactor::error::{Error, Result, Setting};
use sssfactor::model::{AnyModel, Representation};
use sssfactor::model::{Model, NmfModel};
use sssfactor::pipeline::identity::{CaptureReading, Reading};
use sssfactor::pipeline::nmf_fit::{self, NmfOptions, NmfStats};
use sssfactor::pipeline::{self, CompressOptions, CompressStats, Identity};
use sssfactor::progress::Progress;

/// A checkpointed fit: what differs between the methods (the library's
/// two calls for each), the rest of a run being the driver's.
pub(super) trait CheckpointedFit {
    type Model: Representation;
    type Stats;
    /// The identity of this fit of `data` (the library's part).
    fn identity(&self, data: &dyn RowSource) -> Identity;
    /// Fits `data`, checkpointing through `ckpt`, continuing from `resume`.
    fn fit(
        &self,
        data: &dyn RowSource,
        progress: &dyn Progress,
        ckpt: &Checkpointer,
        resume: Option<Resume>,
    ) -> Result<(Self::Model, Self::Stats)>;
}

/// The tucker model.
impl CheckpointedFit for CompressOptions {
    type Model = Model;
    type Stats = CompressStats;
    fn identity(&self, data: &dyn RowSource) -> Identity {
        pipeline::identity(data, self)
    }
    fn fit(
        &self,
        data: &dyn RowSource,
        progress: &dyn Progress,
        ckpt: &Checkpointer,
        resume: Option<Resume>,
    ) -> Result<(Model, CompressStats)> {
        pipeline::compress_resumable(data, self, progress, ckpt, resume)
    }
}

/// The baselines, peers and nmf.
impl CheckpointedFit for NmfOptions {
    type Model = NmfModel;
    type Stats = NmfStats;
    fn identity(&self, data: &dyn RowSource) -> Identity {
        nmf_fit::identity(data, self)
    }
    fn fit(
        &self,
        data: &dyn RowSource,
        progress: &dyn Progress,
        ckpt: &Checkpointer,
        resume: Option<Resume>,
    ) -> Result<(NmfModel, NmfStats)> {
        nmf_fit::fit_resumable(data, self, progress, ckpt, resume)
    }
}

/// A run that wrote its output.
pub(super) struct Written<M, S> {
    pub model: M,
    pub stats: S,
    /// What the fit read (a capture folder's working dataset, or the input).
    pub data: ZeroNonFinite<'static>,
    /// Bytes of the file written, and the seconds writing it took.
    pub factored: u64,
    pub write_seconds: f64,
    pub capture: Option<Converted>,
    pub ckpt: Checkpointer,
    /// The run continued from a checkpoint.
    pub resumed: bool,
}

/// Runs `fit` as `compress` does. `None`: an interrupted run had already
/// written this output, and only its checkpoint was left to remove.
pub(super) fn run<F: CheckpointedFit>(
    job: &Job,
    fit: &F,
) -> Result<Option<Written<F::Model, F::Stats>>> {
    let paths = &job.paths;
    let early = paths.checkpoint.clone();
    checkpoint_is_ours(job)?;
    if job.resume && !job.force && paths.output.exists() && early.exists() {
        finish_completed(job, fit, &early)?;
        return Ok(None);
    }
    sssfactor::output::check_destination(&paths.output, job.force)?;
    // before any work (a capture's conversion can be long): an earlier run's
    // checkpoint is resumed or discarded, never silently overwritten
    if paths.checkpointing && !job.resume && !job.force && early.exists() {
        return Err(Error::CheckpointExists { path: early });
    }
    let capture = if job.is_capture() {
        Some(convert_for_compress(job)?)
    } else {
        None
    };
    match fit_and_write(job, fit, capture.as_ref()) {
        Ok((model, stats, data, (factored, write_seconds), ckpt, resumed)) => Ok(Some(Written {
            model,
            stats,
            data,
            factored,
            write_seconds,
            capture,
            ckpt,
            resumed,
        })),
        Err(e) => {
            // a failed run's working dataset goes, unless a checkpoint will
            // resume it (or it was asked to be kept)
            let resumable = matches!(
                e,
                Error::Interrupted {
                    checkpoint: Some(_)
                }
            );
            if let Some(c) = capture.filter(|c| !c.keep && !resumable) {
                let _ = std::fs::remove_file(&c.dataset);
            }
            Err(e)
        }
    }
}

/// Refuses a file at the checkpoint's path that is not a checkpoint (the
/// user's: never resumed, replaced or removed) and a checkpoint a live run
/// is writing.
pub(super) fn checkpoint_is_ours(job: &Job) -> Result<()> {
    let paths = &job.paths;
    let early = &paths.checkpoint;
    if paths.checkpointing && early.exists() && !sssfactor::checkpoint::is_checkpoint(early) {
        return Err(Error::Option {
            option: Setting::Caller("--checkpoint"),
            reason: format!(
                "{} exists and is not a checkpoint; it is never resumed, \
                 replaced or removed, --force or not: choose another --checkpoint path",
                early.display()
            ),
        });
    }
    // a live run's checkpoint is neither resumed, removed nor replaced
    if paths.checkpointing && sssfactor::checkpoint::in_use(early) {
        return Err(Error::CheckpointInUse {
            path: early.clone(),
        });
    }
    Ok(())
}

/// The part of [`run`] after the capture's conversion.
#[allow(clippy::type_complexity)]
fn fit_and_write<F: CheckpointedFit>(
    job: &Job,
    fit: &F,
    capture: Option<&Converted>,
) -> Result<(
    F::Model,
    F::Stats,
    ZeroNonFinite<'static>,
    (u64, f64),
    Checkpointer,
    bool,
)> {
    let data = compress_input(job, capture)?;
    let identity = completed_identity(job, fit.identity(&data), capture)?;
    let ckpt = checkpointer(job, identity.to_json())?.reading(data.read_digest());
    let resume = start_point(job, &ckpt)?;
    if let (Some(r), Some(path)) = (&resume, ckpt.path()) {
        same_content(&data, r, path)?;
    }
    let resumed = resume.is_some();
    if let (Some(r), Some(path), false) = (&resume, ckpt.path(), job.quiet) {
        eprintln!("resuming from {}: {}", path.display(), r.position());
    }
    let bar = rows_bar(job.silent());
    let result = fit.fit(&data, &bar, &ckpt, resume);
    let (model, stats) = reported(result, &bar, job.json)?;
    let factored = write_output(job, &model, &ckpt, capture, &bar)?;
    Ok((model, stats, data, factored, ckpt, resumed))
}

/// Refuses to resume from a checkpoint whose run read other bytes of the
/// input than the input holds now (an edit in place, its modification
/// time put back): the first rows the interrupted run read in order are
/// read and hashed again, and the run's digest goes on from there.
pub(super) fn same_content(data: &dyn RowSource, resume: &Resume, checkpoint: &Path) -> Result<()> {
    let (Some(saved), Some(digest)) = (resume.content, data.read_digest()) else {
        return Ok(());
    };
    let mismatch = |now: String| Error::CheckpointMismatch {
        path: checkpoint.into(),
        differences: format!(
            "input content: rows 0..{} as the interrupted run read them had xxh3 {:016x}, {now} \
             (the input was changed since)",
            saved.rows, saved.xxh3
        ),
    };
    if saved.rows > data.shape().rows() {
        return Err(mismatch(format!(
            "but the input has {} rows",
            data.shape().rows()
        )));
    }
    let bytes = data.rows_bytes(saved.rows).unwrap_or_default();
    let now = digest.restart_at(saved.rows, bytes);
    if now != saved {
        return Err(mismatch(format!("now {:016x}", now.xxh3)));
    }
    Ok(())
}

/// `--resume` of a run killed after its output was renamed into place but
/// before its checkpoint was removed: outputs appear only complete, so if
/// the output is what this run makes (its header names the same program
/// version, input, shape, method and parameters: results are
/// deterministic) and the checkpoint is this run's, the run is done and
/// the stale checkpoint goes. Otherwise the output is another run's, not
/// overwritten without --force.
fn finish_completed(job: &Job, fit: &impl CheckpointedFit, checkpoint: &Path) -> Result<()> {
    finish_completed_if(job, checkpoint, |model, saved, data| {
        let now = completed_identity(job, fit.identity(data), None)?;
        Ok(now.made(model.header()) && now.same_run_but_mtime(saved))
    })
}

/// [`finish_completed`]'s mechanism, for any run that checkpoints: the
/// output, the checkpoint's saved identity and the input opened, `is_ours`
/// says whether the output is this run's; if so the checkpoint goes and
/// the run is said complete, else the output is another run's.
pub(super) fn finish_completed_if(
    job: &Job,
    checkpoint: &Path,
    is_ours: impl FnOnce(&AnyModel, &serde_json::Value, &ZeroNonFinite<'static>) -> Result<bool>,
) -> Result<()> {
    let output = &job.paths.output;
    let exists = || {
        Error::io(
            output,
            std::io::Error::new(
                std::io::ErrorKind::AlreadyExists,
                "already exists (pass --force to overwrite)",
            ),
        )
    };
    // a capture folder's run read a working dataset this run has not made
    if job.is_capture() {
        return Err(exists());
    }
    let (Ok(model), Ok(saved), Ok(data)) = (
        AnyModel::open(output),
        sssfactor::checkpoint::read_header(checkpoint),
        open_input(&job.input, &job.layout),
    ) else {
        return Err(exists());
    };
    if !is_ours(&model, &saved["identity"], &data)? {
        return Err(exists());
    }
    sssfactor::output::remove_stale_temps(checkpoint)?;
    std::fs::remove_file(checkpoint).map_err(|e| Error::io(checkpoint, e))?;
    outln!(
        "{} is complete: the interrupted run finished writing it; removed its checkpoint {}",
        output.display(),
        checkpoint.display()
    )?;
    Ok(())
}

/// `identity` with how this command line read its input: layout, window,
/// non-finite values, the capture folder, the input's modification time.
pub(super) fn completed_identity(
    job: &Job,
    mut identity: Identity,
    capture: Option<&Converted>,
) -> Result<Identity> {
    let capture = capture.map(|c| CaptureReading {
        fingerprint: c.fingerprint.clone(),
        on_bad_image: job.on_bad_image,
    });
    identity.reading = reading(&job.input, &job.layout, capture)?;
    Ok(identity)
}

/// How `input` was read with `layout` (and, for a capture folder, as
/// `capture` says), its modification time included.
pub(super) fn reading(
    input: &Path,
    layout: &InputLayout,
    capture: Option<CaptureReading>,
) -> Result<Reading> {
    // a capture folder changes when its manifest does
    let stamped = match capture {
        Some(_) => input.join("capture.json"),
        None => input.to_path_buf(),
    };
    let modified = std::fs::metadata(&stamped)
        .and_then(|m| m.modified())
        .map_err(|e| Error::io(&stamped, e))?;
    let mtime_ns = modified
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_nanos() as u64)
        .unwrap_or(0);
    Ok(Reading {
        layout: layout.layout,
        kernel: layout.kernel,
        nonfinite_as_zero: layout.nonfinite == NonFinite::Zero,
        capture,
        mtime_ns,
    })
}

/// A flag SIGINT and SIGTERM set from now on, for a checkpointed run to
/// stop at the end of its unit of work (a second signal exits at once,
/// 130 or 143).
pub(super) fn stop_on_signals() -> Arc<AtomicBool> {
    let stop = Arc::new(AtomicBool::new(false));
    SIGNALS_HELD.store(true, std::sync::atomic::Ordering::SeqCst);
    for (signal, status) in [(SIGINT, 130), (SIGTERM, 143)] {
        let registered =
            signal_hook::flag::register_conditional_shutdown(signal, status, stop.clone())
                .and_then(|_| signal_hook::flag::register(signal, stop.clone()));
        if let Err(e) = registered {
            eprintln!("warning: cannot handle signal {signal}: {e}");
        }
    }
    stop
}

/// Whether a checkpointed run holds SIGINT and SIGTERM (it stops at the
/// end of a unit of work; main's handler then leaves them to it).
static SIGNALS_HELD: AtomicBool = AtomicBool::new(false);

/// Whether the signals are a checkpointed run's now.
pub fn signals_held() -> bool {
    SIGNALS_HELD.load(std::sync::atomic::Ordering::SeqCst)
}

/// The run's checkpointer, with SIGINT and SIGTERM turned into a stop at
/// the end of the current unit of work (a second signal exits at once).
pub(super) fn checkpointer(job: &Job, identity: serde_json::Value) -> Result<Checkpointer> {
    let stop = stop_on_signals();
    let Some(path) = job.paths.checkpoint() else {
        return Ok(Checkpointer::disabled(stop));
    };
    // the checkpoint must not overwrite the input or the output
    let same = |other: &Path| {
        path == other
            || matches!(
                (std::fs::canonicalize(path), std::fs::canonicalize(other)),
                (Ok(p), Ok(o)) if p == o
            )
    };
    if same(&job.input) || same(&job.paths.output) {
        return Err(Error::Option {
            option: Setting::Caller("--checkpoint"),
            reason: format!(
                "{} is the input or the output; choose another path",
                path.display()
            ),
        });
    }
    sssfactor::output::check_destination(path, true)?;
    Ok(Checkpointer::new(
        path.to_path_buf(),
        identity,
        job.checkpoint_every,
        stop,
    ))
}

/// The dataset a compression reads: a capture folder's working dataset, or
/// the input itself.
pub(super) fn compress_input(
    job: &Job,
    capture: Option<&Converted>,
) -> Result<ZeroNonFinite<'static>> {
    match capture {
        Some(c) => Ok(ZeroNonFinite::new(
            Box::new(NpyDataset::open(&c.dataset)?),
            job.layout.nonfinite == NonFinite::Zero,
        )),
        None => open_input(&job.input, &job.layout),
    }
}

/// Where a checkpointed run starts: its checkpoint loaded (`--resume`) or
/// discarded (`--force`), or the beginning; the temporary files of writes
/// a killed run left are removed (this run owns their names).
pub(super) fn start_point(job: &Job, ckpt: &Checkpointer) -> Result<Option<Resume>> {
    let resume = match ckpt.path() {
        Some(path) if path.exists() => {
            if job.resume {
                Some(ckpt.load()?)
            } else if job.force {
                ckpt.remove()?;
                None
            } else {
                return Err(Error::CheckpointExists { path: path.into() });
            }
        }
        Some(path) if job.resume => {
            eprintln!(
                "note: no checkpoint at {}: starting from the beginning",
                path.display()
            );
            None
        }
        _ => None,
    };
    sssfactor::output::remove_stale_temps(&job.paths.output)?;
    if let Some(path) = ckpt.path() {
        sssfactor::output::remove_stale_temps(path)?;
    }
    Ok(resume)
}

/// A run's result; an interruption is first reported on stdout with `--json`.
pub(super) fn reported<T>(result: Result<T>, bar: &Bar, json: bool) -> Result<T> {
    if let Err(Error::Interrupted { checkpoint }) = &result {
        bar.finish_and_clear();
        if json {
            // two keys and no text twin: the message is the error's, on stderr
            print_json(&json!({"interrupted": true, "checkpoint": checkpoint}))?;
        }
    }
    result
}

/// Writes a compressed model, then removes what only the run needed: its
/// checkpoint and the working dataset of a converted capture folder (unless
/// kept). Returns the file's size and the seconds encoding and writing
/// it took.
fn write_output(
    job: &Job,
    model: &impl Representation,
    ckpt: &Checkpointer,
    capture: Option<&Converted>,
    bar: &Bar,
) -> Result<(u64, f64)> {
    let output = &job.paths.output;
    bar.set_message("writing");
    let start = std::time::Instant::now();
    model.save(output, job.force)?;
    let seconds = start.elapsed().as_secs_f64();
    ckpt.remove()?;
    if let Some(c) = capture.filter(|c| !c.keep) {
        // unlinking a mapped file is safe: the mapping keeps its pages
        std::fs::remove_file(&c.dataset).map_err(|e| Error::io(&c.dataset, e))?;
    }
    bar.finish_and_clear();
    Ok((file_len(output)?, seconds))
}
