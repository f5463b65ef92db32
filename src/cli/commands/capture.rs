//! `convert`, and the conversion `compress CAPTURE_DIR` makes first.

use std::path::{Path, PathBuf};
use std::time::Instant;

use serde_json::json;

use super::driver::checkpoint_path;
use super::print_json;
use crate::cli::args::{CompressArgs, ConvertArgs, InputLayout, NonFinite};
use sssfactor::budget::human;
use sssfactor::capture::{BadImage, Capture, OnBadImage};
use sssfactor::dataset::{Fingerprint, Layout, RowSource};
use sssfactor::error::{Error, Result};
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
            option: "--layout",
            reason: "a capture folder is cropped around each light: leave --layout out".into(),
        });
    }
    let kernel = layout.kernel.ok_or_else(|| Error::Option {
        option: "--kernel",
        reason: "a capture folder needs the window to crop around each light, e.g. --kernel 31"
            .into(),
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
    sssfactor::output::remove_stale_temps(output)?;
    let bytes = write_npy(output, capture, overwrite, budget, 0, &bar)?;
    bar.finish_and_clear();
    Ok((bytes, start.elapsed().as_secs_f64()))
}

/// `compress CAPTURE_DIR`: the folder is converted once into a working
/// dataset (OUTPUT.dataset.npy, or --keep-dataset PATH), which the passes
/// then read; a resumed run reuses the dataset its first run made.
pub(super) fn convert_for_compress(a: &CompressArgs, quiet: bool) -> Result<Converted> {
    let capture = open_capture(&a.input, &a.input_layout, a.capture.on_bad_image)?;
    let (dataset, keep) = match &a.keep_dataset {
        Some(p) => (p.clone(), true),
        None => {
            let mut name = a.output.as_os_str().to_owned();
            name.push(".dataset.npy");
            (PathBuf::from(name), false)
        }
    };
    let checkpoint = checkpoint_path(a);
    if dataset == a.output || (!a.no_checkpoint && dataset == checkpoint) {
        return Err(Error::Option {
            option: "--keep-dataset",
            reason: format!(
                "{} is the output or the checkpoint; choose another path",
                dataset.display()
            ),
        });
    }
    let fingerprint = capture.fingerprint().expect("captures have fingerprints");
    let images = capture.manifest().images.len();
    let ckpt_exists = !a.no_checkpoint && checkpoint.exists();
    if a.resume && ckpt_exists && dataset.is_file() {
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
    let (_, seconds) = convert_into(
        &capture,
        &dataset,
        !keep || a.force,
        a.budget.mem_budget,
        quiet || a.json,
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
    let read = capture.fingerprint().map(|f| f.bytes).unwrap_or(0);
    let bad = capture.bad_images();
    let shape = capture.shape();
    let summary = json!({
        "input": a.input, "output": a.output, "shape": shape.as_array(), "images": images,
        "bad_images": bad, "seconds": seconds,
        "images_per_second": images as f64 / seconds.max(1e-9),
        "image_bytes": read, "mb_per_second": read as f64 / seconds.max(1e-9) / 1e6,
        "bytes_written": bytes,
    });
    if a.json {
        print_json(&summary);
    } else {
        println!(
            "wrote {} ({}, shape {}) from {images} images in {seconds:.2} s ({:.0} images/s, {:.1} MB/s of EXR)",
            a.output.display(),
            human(bytes),
            shape,
            images as f64 / seconds.max(1e-9),
            read as f64 / seconds.max(1e-9) / 1e6
        );
        for b in &bad {
            println!(
                "  zero row for light [{}, {}]: {}: {}",
                b.index[0],
                b.index[1],
                b.file.display(),
                b.reason
            );
        }
    }
    Ok(())
}
