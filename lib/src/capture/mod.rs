//! Raw capture folders (the input spec, §1): a manifest and one OpenEXR
//! image per illuminated point, seen as a [`RowSource`] of Rd rows.
//!
//! Row (iy, ix) is the image at that light-grid place, cropped to a KH x KW
//! window centred on its light position rounded to the nearest pixel (ties
//! to even, as numpy's `round`): offset (dy, dx) is pixel
//! round(light) + (dx - KW/2, dy - KH/2), and pixels outside the image are
//! 0. Reading rows decodes their images in parallel (rayon, one image per
//! task), so a pass over a capture costs one decode per image: `convert`
//! makes that pass once, into a `.npy` dataset.

mod image;
mod manifest;

use std::path::{Path, PathBuf};
use std::sync::Mutex;

use rayon::prelude::*;
use serde::Serialize;

pub use image::{EXTRA_CHANNELS, Expect, MAX_IMAGE_BYTES, read_exr, read_first_layer};
pub use manifest::{ImageEntry, Manifest};

use crate::dataset::{Fingerprint, RowSource, Shape};
use crate::error::{Error, Result, Setting};

/// What an image that cannot be used does.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum OnBadImage {
    /// Stop with an error naming the file.
    Error,
    /// Record the light as a zero row, and list it (`bad_images`).
    Zero,
}

/// An image recorded as a zero row under [`OnBadImage::Zero`].
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct BadImage {
    pub file: PathBuf,
    /// [ix, iy]
    pub index: [usize; 2],
    pub reason: String,
}

/// A capture folder as rows of an Rd dataset.
pub struct Capture {
    dir: PathBuf,
    /// `dir` with every symlink resolved: images must resolve inside it.
    real_dir: PathBuf,
    manifest: Manifest,
    shape: Shape,
    on_bad: OnBadImage,
    bad: Mutex<Vec<(usize, BadImage)>>,
    fingerprint: Fingerprint,
}

impl Capture {
    /// Opens `dir` with a `kernel` = (KH, KW) window (odd sizes).
    pub fn open(dir: &Path, kernel: (usize, usize), on_bad: OnBadImage) -> Result<Self> {
        let manifest = Manifest::read(dir)?;
        let (kh, kw) = kernel;
        let shape = Shape::new(
            manifest.lights[1],
            manifest.lights[0],
            kh,
            kw,
            manifest.channels.len(),
        );
        shape.validate().map_err(|reason| Error::Option {
            option: Setting::Kernel,
            reason,
        })?;
        // the manifest's bytes and every image's size (a missing image
        // counts as size 0: it is reported when read)
        let manifest_bytes = crate::input::read(
            &dir.join("capture.json"),
            crate::input::TEXT_LIMIT,
            "a capture manifest",
        )?;
        let mut sizes = xxhash_rust::xxh3::Xxh3::new();
        let mut total = manifest_bytes.len() as u64;
        for entry in &manifest.images {
            // inputs from now on: no output may replace one
            crate::input::record(&dir.join(&entry.file));
            let len = std::fs::metadata(dir.join(&entry.file))
                .map(|m| m.len())
                .unwrap_or(0);
            total += len;
            sizes.update(&len.to_le_bytes());
        }
        let fingerprint = Fingerprint {
            bytes: total,
            header_xxh3: format!("{:016x}", xxhash_rust::xxh3::xxh3_64(&manifest_bytes)),
            sample_xxh3: format!("{:016x}", sizes.digest()),
        };
        Ok(Capture {
            dir: dir.to_path_buf(),
            real_dir: std::fs::canonicalize(dir).map_err(|e| Error::io(dir, e))?,
            manifest,
            shape,
            on_bad,
            bad: Mutex::new(Vec::new()),
            fingerprint,
        })
    }

    pub fn manifest(&self) -> &Manifest {
        &self.manifest
    }

    /// The memory decoding one image takes (its f32 samples as decoded,
    /// and interleaved): what a conversion holds per image in flight.
    pub fn image_bytes(&self) -> u64 {
        let m = &self.manifest;
        let channels = (m.channels.len() + image::EXTRA_CHANNELS) as u64;
        // as decoded (every channel of the file) and interleaved (those named)
        (m.width as u64)
            .saturating_mul(m.height as u64)
            .saturating_mul(channels + m.channels.len() as u64)
            .saturating_mul(4)
    }

    /// Refuses a conversion whose `threads` images decoded at once (each
    /// as large as the manifest says) would not fit `budget`: checked
    /// before a pixel is read, so a manifest claiming 20000 x 20000
    /// images is an error, not a 9 GB allocation.
    pub fn check_budget(&self, budget: u64, threads: usize) -> Result<()> {
        let needed = self.image_bytes().saturating_mul(threads.max(1) as u64);
        if needed > budget {
            let m = &self.manifest;
            return Err(Error::Budget {
                budget,
                needed,
                what: format!(
                    "decoding {threads} images of {} x {} pixels, {} channels, at once; \
                     raise --mem-budget or lower --threads",
                    m.width,
                    m.height,
                    m.channels.len()
                ),
            });
        }
        Ok(())
    }

    /// The image of light `row`, which must resolve inside the folder (a
    /// symlink out of it is refused, whatever the manifest's text says).
    fn image_path(&self, row: usize) -> std::result::Result<PathBuf, String> {
        let path = self.dir.join(&self.manifest.images[row].file);
        match std::fs::canonicalize(&path) {
            Err(_) => Err("missing (no such file)".into()),
            Ok(real) if !real.starts_with(&self.real_dir) => Err(format!(
                "resolves to {}, outside the capture folder (through a symlink): \
                 images must lie inside the folder",
                real.display()
            )),
            Ok(_) => Ok(path),
        }
    }

    /// Images recorded as zero rows so far, in light-grid order.
    pub fn bad_images(&self) -> Vec<BadImage> {
        let mut bad = self.bad.lock().expect("no panics hold the lock").clone();
        bad.sort_by_key(|(row, _)| *row);
        bad.dedup_by_key(|(row, _)| *row);
        bad.into_iter().map(|(_, b)| b).collect()
    }

    /// Fills `out` (one row) from image `row` of the grid.
    fn fill_row(&self, row: usize, out: &mut [f32]) -> Result<()> {
        let m = &self.manifest;
        let entry = &m.images[row];
        let path = self.dir.join(&entry.file);
        let read = self
            .image_path(row)
            .and_then(|p| read_exr(&p, &m.channels, m.width, m.height));
        let pixels = match read {
            Ok(p) => p,
            Err(reason) => {
                if self.on_bad == OnBadImage::Zero {
                    out.fill(0.0);
                    self.bad.lock().expect("no panics hold the lock").push((
                        row,
                        BadImage {
                            file: entry.file.clone(),
                            index: entry.index,
                            reason,
                        },
                    ));
                    return Ok(());
                }
                return Err(Error::Capture { path, reason });
            }
        };
        crop(&pixels, (m.width, m.height), entry.light, &self.shape, out);
        Ok(())
    }
}

/// Crops the window of `shape` centred on `light` out of `pixels`
/// (`size` = (width, height), channels interleaved) into `out`.
pub fn crop(pixels: &[f32], size: (usize, usize), light: [f64; 2], shape: &Shape, out: &mut [f32]) {
    let (kh, kw, c) = (shape.kh as i64, shape.kw as i64, shape.c as usize);
    let (w, h) = (size.0 as i64, size.1 as i64);
    let cx = light[0].round_ties_even() as i64;
    let cy = light[1].round_ties_even() as i64;
    for dy in 0..kh {
        for dx in 0..kw {
            let (x, y) = (cx + dx - kw / 2, cy + dy - kh / 2);
            let dst = &mut out[((dy * kw + dx) as usize) * c..][..c];
            if (0..w).contains(&x) && (0..h).contains(&y) {
                dst.copy_from_slice(&pixels[((y * w + x) as usize) * c..][..c]);
            } else {
                dst.fill(0.0);
            }
        }
    }
}

impl RowSource for Capture {
    fn shape(&self) -> Shape {
        self.shape
    }
    fn name(&self) -> String {
        self.dir.display().to_string()
    }
    fn read_rows(&self, first: usize, out: &mut [f32]) -> Result<()> {
        let len = self.shape.row_len();
        let results: Vec<Result<()>> = out
            .par_chunks_mut(len)
            .enumerate()
            .map(|(i, row)| self.fill_row(first + i, row))
            .collect();
        // the first failing image in grid order, whatever the scheduling
        results.into_iter().collect()
    }
    fn fingerprint(&self) -> Option<Fingerprint> {
        Some(self.fingerprint.clone())
    }
}
