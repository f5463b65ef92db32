//! `convert`, and the conversion `compress CAPTURE_DIR` makes first.

use std::fmt;
use std::path::{Path, PathBuf};
use std::time::Instant;

use serde::Serialize;

use super::job::Job;
use super::summary::{Wrote, emit};
use crate::cli::args::{ConvertArgs, InputLayout, NonFinite};
use sssfactor::capture::{BadImage, Capture, OnBadImage};
use sssfactor::dataset::{Fingerprint, Layout, RowSource, Shape};
use sssfactor::error::{Error, Result, Setting};
use sssfactor::npy_out::write_npy;

/// A capture folder converted for `compress`.
pub(super) struct Converted {
    pub dataset: PathBuf,
    pub keep: bool,
    /// The dataset of an interrupted run was there already.
    pub reused: bool,
    pub images: usize,
    /// None when the dataset was reused (the conversion that made it knew).
    pub bad_images: Option<Vec<BadImage>>,
    pub seconds: f64,
    pub fingerprint: Fingerprint,
}

/// Opens a capture folder as `convert` and `compress` read it.
pub(super) fn open_capture(
    dir: &Path,
    layout: &InputLayout,
    on_bad: OnBadImage,
) -> Result<Capture> {
    if layout.layout != Layout::Offset {
        return Err(Error::Option {
            option: Setting::Caller("--layout"),
            reason: "a capture folder is cropped around each light: leave --layout out".into(),
        });
    }
    let kernel = layout.kernel.ok_or_else(|| Error::Missing {
        option: Setting::Kernel,
        reason: format!(
            "{} is a capture folder, whose images are cropped to a window around each \
             light: give its size in pixels, odd, e.g. --kernel 31 (wide enough to hold \
             the light's spread; docs/capture.md)",
            dir.display()
        ),
    })?;
    Capture::open(dir, kernel, on_bad)
}

/// Decodes every image of `capture` once into the dataset `output`.
fn convert_into(
    capture: &Capture,
    output: &Path,
    overwrite: bool,
    budget: u64,
    quiet: bool,
) -> Result<(u64, f64)> {
    let bar = crate::cli::bars::counting_bar(quiet, "images");
    bar.set_message("decoding images");
    let start = Instant::now();
    capture.check_budget(budget, rayon::current_num_threads())?;
    let bytes = write_npy(output, capture, overwrite, budget, 0, &bar)?;
    bar.finish_and_clear();
    Ok((bytes, start.elapsed().as_secs_f64()))
}

/// `compress CAPTURE_DIR`: the folder is converted once into a working
/// dataset (OUTPUT.dataset.npy, or --keep-dataset PATH), which the passes
/// then read; a resumed run reuses the dataset its first run made.
pub(super) fn convert_for_compress(job: &Job) -> Result<Converted> {
    let capture = open_capture(&job.input, &job.layout, job.on_bad_image)?;
    let paths = &job.paths;
    let (dataset, keep) = (paths.dataset.clone(), paths.keep_dataset);
    let checkpoint = &paths.checkpoint;
    if dataset == paths.output || (paths.checkpointing && dataset == *checkpoint) {
        return Err(Error::Option {
            option: Setting::Caller("--keep-dataset"),
            reason: format!(
                "{} is the output or the checkpoint; choose another path",
                dataset.display()
            ),
        });
    }
    let fingerprint = capture.fingerprint().expect("captures have fingerprints");
    let images = capture.manifest().images.len();
    let ckpt_exists = paths.checkpointing && checkpoint.exists();
    if job.resume && ckpt_exists && dataset.is_file() {
        // the checkpoint's identity holds the capture's fingerprint: a
        // changed folder is refused when the checkpoint is loaded
        return Ok(Converted {
            dataset,
            keep,
            reused: true,
            images,
            bad_images: None,
            seconds: 0.0,
            fingerprint,
        });
    }
    // the working dataset's name is the run's only while its checkpoint
    // says an earlier run of this output made it: any other file there is
    // the user's, never overwritten (and then removed) as a working file
    let ours = paths.checkpointing && sssfactor::checkpoint::is_checkpoint(checkpoint);
    if !keep && dataset.exists() && !ours && !job.force {
        return Err(Error::Option {
            option: Setting::Caller("--keep-dataset"),
            reason: format!(
                "{} exists: compress would use that name for its working dataset \
                 (converted from the capture, removed when done); move the file, \
                 name another path with --keep-dataset, or pass --force to replace it",
                dataset.display()
            ),
        });
    }
    let (_, seconds) = convert_into(
        &capture,
        &dataset,
        !keep || job.force,
        job.mem_budget,
        job.silent(),
    )?;
    Ok(Converted {
        dataset,
        keep,
        reused: false,
        images,
        bad_images: Some(capture.bad_images()),
        seconds,
        fingerprint,
    })
}

pub(super) fn convert(a: &ConvertArgs, quiet: bool) -> Result<()> {
    let layout = InputLayout {
        layout: Layout::Offset,
        kernel: Some(a.kernel),
        nonfinite: NonFinite::Error,
    };
    sssfactor::output::check_destination(&a.output, a.force)?;
    let capture = open_capture(&a.input, &layout, a.capture.on_bad_image)?;
    let (bytes, seconds) = convert_into(
        &capture,
        &a.output,
        a.force,
        a.budget.mem_budget,
        quiet || a.json,
    )?;
    let images = capture.manifest().images.len();
    let image_bytes = capture.fingerprint().map(|f| f.bytes).unwrap_or(0);
    let per_second = |n: f64| n / seconds.max(1e-9);
    let summary = ConvertSummary {
        input: &a.input,
        output: &a.output,
        shape: capture.shape(),
        images,
        bad_images: capture.bad_images(),
        seconds,
        images_per_second: per_second(images as f64),
        image_bytes,
        mb_per_second: per_second(image_bytes as f64) / 1e6,
        bytes_written: bytes,
    };
    emit(&summary, a.json)?;
    Ok(())
}

/// What `convert` reports.
#[derive(Serialize)]
struct ConvertSummary<'a> {
    input: &'a Path,
    output: &'a Path,
    #[serde(serialize_with = "super::summary::shape_array")]
    shape: Shape,
    images: usize,
    bad_images: Vec<BadImage>,
    seconds: f64,
    images_per_second: f64,
    /// Bytes of EXR read.
    image_bytes: u64,
    mb_per_second: f64,
    bytes_written: u64,
}

impl fmt::Display for ConvertSummary<'_> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(
            f,
            "{} from {} images in {:.2} s ({:.0} images/s, {:.1} MB/s of EXR)",
            Wrote {
                path: self.output,
                bytes: self.bytes_written,
                shape: Some(self.shape),
            },
            self.images,
            self.seconds,
            self.images_per_second,
            self.mb_per_second
        )?;
        for b in &self.bad_images {
            writeln!(
                f,
                "  zero row for light [{}, {}]: {}: {}",
                b.index[0],
                b.index[1],
                b.file.display(),
                b.reason
            )?;
        }
        Ok(())
    }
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
