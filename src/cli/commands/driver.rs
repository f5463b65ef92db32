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

use super::outln;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::AtomicBool;

use serde_json::json;
use signal_hook::consts::{SIGINT, SIGTERM};

use super::capture::{Converted, convert_for_compress};
use super::{file_len, open_input, print_json};
use crate::cli::args::{CompressArgs, NonFinite};
use crate::cli::bars::{Bar, rows_bar};
use sssfactor::checkpoint::{Checkpointer, Resume};
use sssfactor::dataset::{NpyDataset, RowSource, ZeroNonFinite};
use sssfactor::error::{Error, Result};
use sssfactor::model::{AnyModel, Representation};
use sssfactor::pipeline::Identity;
use sssfactor::pipeline::identity::{CaptureReading, Reading};
use sssfactor::progress::Progress;

/// What differs between the methods: the identity of their result and the
/// fit itself (the library's two calls for the method).
pub(super) struct Fit<'a, M, S> {
    /// The identity of this fit of `data` (the library's part).
    pub identity: &'a dyn Fn(&dyn RowSource) -> Identity,
    /// Fits `data`, checkpointing through `ckpt`, continuing from `resume`.
    #[allow(clippy::type_complexity)]
    pub fit:
        &'a dyn Fn(&dyn RowSource, &dyn Progress, &Checkpointer, Option<Resume>) -> Result<(M, S)>,
}

/// A run that wrote its output.
pub(super) struct Written<M, S> {
    pub model: M,
    pub stats: S,
    /// What the fit read (a capture folder's working dataset, or the input).
    pub data: ZeroNonFinite<'static>,
    /// Bytes of the file written.
    pub factored: u64,
    pub capture: Option<Converted>,
    pub ckpt: Checkpointer,
    /// The run continued from a checkpoint.
    pub resumed: bool,
}

/// Runs `fit` as `compress` does. `None`: an interrupted run had already
/// written this output, and only its checkpoint was left to remove.
pub(super) fn run<M: Representation, S>(
    a: &CompressArgs,
    quiet: bool,
    fit: Fit<'_, M, S>,
) -> Result<Option<Written<M, S>>> {
    let early = checkpoint_path(a);
    if !a.no_checkpoint && early.exists() && !sssfactor::checkpoint::is_checkpoint(&early) {
        return Err(Error::Option {
            option: "--checkpoint",
            reason: format!(
                "{} exists and is not a checkpoint; it is never resumed, \
                 replaced or removed, --force or not: choose another --checkpoint path",
                early.display()
            ),
        });
    }
    if a.resume && !a.force && a.output.exists() && early.exists() {
        finish_completed(a, fit.identity, &early)?;
        return Ok(None);
    }
    sssfactor::output::check_destination(&a.output, a.force)?;
    // before any work (a capture's conversion can be long): an earlier run's
    // checkpoint is resumed or discarded, never silently overwritten
    if !a.no_checkpoint && !a.resume && !a.force && early.exists() {
        return Err(Error::CheckpointExists { path: early });
    }
    let capture = if a.input.is_dir() {
        Some(convert_for_compress(a, quiet)?)
    } else {
        None
    };
    match fit_and_write(a, quiet, &fit, capture.as_ref()) {
        Ok((model, stats, data, factored, ckpt, resumed)) => Ok(Some(Written {
            model,
            stats,
            data,
            factored,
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

/// The part of [`run`] after the capture's conversion.
#[allow(clippy::type_complexity)]
fn fit_and_write<M: Representation, S>(
    a: &CompressArgs,
    quiet: bool,
    fit: &Fit<'_, M, S>,
    capture: Option<&Converted>,
) -> Result<(M, S, ZeroNonFinite<'static>, u64, Checkpointer, bool)> {
    let data = compress_input(a, capture)?;
    let identity = completed_identity(a, (fit.identity)(&data), capture)?;
    let ckpt = checkpointer(a, identity)?;
    let resume = start_point(a, &ckpt)?;
    let resumed = resume.is_some();
    if let (Some(r), Some(path), false) = (&resume, ckpt.path(), quiet) {
        eprintln!("resuming from {}: {}", path.display(), r.position());
    }
    let bar = rows_bar(quiet || a.json);
    let result = (fit.fit)(&data, &bar, &ckpt, resume);
    let (model, stats) = reported(result, &bar, a.json)?;
    let factored = write_output(a, &model, &ckpt, capture, &bar)?;
    Ok((model, stats, data, factored, ckpt, resumed))
}

/// `--resume` of a run killed after its output was renamed into place but
/// before its checkpoint was removed: outputs appear only complete, so if
/// the output is what this run makes (its header names the same program
/// version, input, shape, method and parameters: results are
/// deterministic) and the checkpoint is this run's, the run is done and
/// the stale checkpoint goes. Otherwise the output is another run's, not
/// overwritten without --force.
fn finish_completed(
    a: &CompressArgs,
    identity: &dyn Fn(&dyn RowSource) -> Identity,
    checkpoint: &Path,
) -> Result<()> {
    let exists = || {
        Error::io(
            &a.output,
            std::io::Error::new(
                std::io::ErrorKind::AlreadyExists,
                "already exists (pass --force to overwrite)",
            ),
        )
    };
    // a capture folder's run read a working dataset this run has not made
    if a.input.is_dir() {
        return Err(exists());
    }
    let (Ok(model), Ok(saved), Ok(data)) = (
        AnyModel::open(&a.output),
        sssfactor::checkpoint::read_header(checkpoint),
        open_input(&a.input, &a.input_layout),
    ) else {
        return Err(exists());
    };
    let now = completed_identity(a, identity(&data), None)?;
    if !(now.made(model.header()) && now.same_run_but_mtime(&saved["identity"])) {
        return Err(exists());
    }
    sssfactor::output::remove_stale_temps(checkpoint)?;
    std::fs::remove_file(checkpoint).map_err(|e| Error::io(checkpoint, e))?;
    outln!(
        "{} is complete: the interrupted run finished writing it; removed its checkpoint {}",
        a.output.display(),
        checkpoint.display()
    )?;
    Ok(())
}

/// The run's checkpoint: --checkpoint, or OUTPUT.ckpt.
pub(super) fn checkpoint_path(a: &CompressArgs) -> PathBuf {
    a.checkpoint.clone().unwrap_or_else(|| {
        let mut name = a.output.as_os_str().to_owned();
        name.push(".ckpt");
        PathBuf::from(name)
    })
}

/// `identity` with how this command line read its input: layout, window,
/// non-finite values, the capture folder, the input's modification time.
fn completed_identity(
    a: &CompressArgs,
    mut identity: Identity,
    capture: Option<&Converted>,
) -> Result<Identity> {
    // a capture folder changes when its manifest does
    let stamped = match capture {
        Some(_) => a.input.join("capture.json"),
        None => a.input.clone(),
    };
    let modified = std::fs::metadata(&stamped)
        .and_then(|m| m.modified())
        .map_err(|e| Error::io(&stamped, e))?;
    let mtime_ns = modified
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_nanos() as u64)
        .unwrap_or(0);
    identity.reading = Reading {
        layout: a.input_layout.layout,
        kernel: a.input_layout.kernel,
        nonfinite_as_zero: a.input_layout.nonfinite == NonFinite::Zero,
        capture: capture.map(|c| CaptureReading {
            fingerprint: c.fingerprint.clone(),
            on_bad_image: a.capture.on_bad_image,
        }),
        mtime_ns,
    };
    Ok(identity)
}

/// The run's checkpointer, with SIGINT and SIGTERM turned into a stop at
/// the end of the current unit of work (a second signal exits at once).
fn checkpointer(a: &CompressArgs, identity: Identity) -> Result<Checkpointer> {
    let stop = Arc::new(AtomicBool::new(false));
    for (signal, status) in [(SIGINT, 130), (SIGTERM, 143)] {
        let registered =
            signal_hook::flag::register_conditional_shutdown(signal, status, stop.clone())
                .and_then(|_| signal_hook::flag::register(signal, stop.clone()));
        if let Err(e) = registered {
            eprintln!("warning: cannot handle signal {signal}: {e}");
        }
    }
    if a.no_checkpoint {
        return Ok(Checkpointer::disabled(stop));
    }
    let path = checkpoint_path(a);
    // the checkpoint must not overwrite the input or the output
    let same = |other: &Path| {
        path == other
            || matches!(
                (std::fs::canonicalize(&path), std::fs::canonicalize(other)),
                (Ok(p), Ok(o)) if p == o
            )
    };
    if same(&a.input) || same(&a.output) {
        return Err(Error::Option {
            option: "--checkpoint",
            reason: format!(
                "{} is the input or the output; choose another path",
                path.display()
            ),
        });
    }
    sssfactor::output::check_destination(&path, true)?;
    Ok(Checkpointer::new(
        path,
        identity.to_json(),
        a.checkpoint_every,
        stop,
    ))
}

/// The dataset a compression reads: a capture folder's working dataset, or
/// the input itself.
pub(super) fn compress_input(
    a: &CompressArgs,
    capture: Option<&Converted>,
) -> Result<ZeroNonFinite<'static>> {
    match capture {
        Some(c) => Ok(ZeroNonFinite::new(
            Box::new(NpyDataset::open(&c.dataset)?),
            a.input_layout.nonfinite == NonFinite::Zero,
        )),
        None => open_input(&a.input, &a.input_layout),
    }
}

/// Where a checkpointed run starts: its checkpoint loaded (`--resume`) or
/// discarded (`--force`), or the beginning; the temporary files of writes
/// a killed run left are removed (this run owns their names).
fn start_point(a: &CompressArgs, ckpt: &Checkpointer) -> Result<Option<Resume>> {
    let resume = match ckpt.path() {
        Some(path) if path.exists() => {
            if a.resume {
                Some(ckpt.load()?)
            } else if a.force {
                ckpt.remove()?;
                None
            } else {
                return Err(Error::CheckpointExists { path: path.into() });
            }
        }
        Some(path) if a.resume => {
            eprintln!(
                "note: no checkpoint at {}: starting from the beginning",
                path.display()
            );
            None
        }
        _ => None,
    };
    sssfactor::output::remove_stale_temps(&a.output)?;
    if let Some(path) = ckpt.path() {
        sssfactor::output::remove_stale_temps(path)?;
    }
    Ok(resume)
}

/// A run's result; an interruption is first reported on stdout with `--json`.
fn reported<T>(result: Result<T>, bar: &Bar, json: bool) -> Result<T> {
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
/// kept). Returns the file's size.
fn write_output(
    a: &CompressArgs,
    model: &impl Representation,
    ckpt: &Checkpointer,
    capture: Option<&Converted>,
    bar: &Bar,
) -> Result<u64> {
    bar.set_message("writing");
    model.save(&a.output, a.force)?;
    ckpt.remove()?;
    if let Some(c) = capture.filter(|c| !c.keep) {
        // unlinking a mapped file is safe: the mapping keeps its pages
        std::fs::remove_file(&c.dataset).map_err(|e| Error::io(&c.dataset, e))?;
    }
    bar.finish_and_clear();
    file_len(&a.output)
}
