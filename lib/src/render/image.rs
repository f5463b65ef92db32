//! Images in and out: linear EXR, tone-mapped PNG, and the comparison of
//! two renders with its false-colour difference image.
//!
//! Tone mapping (PNG only): v' = v * 2^exposure / white, clamped to [0, 1],
//! then the sRGB transfer curve, 8 bits. `white` defaults to the image's
//! largest value (so nothing clips); renders to be compared should share
//! one `white` (`render --white`).

use std::path::{Path, PathBuf};

use plotters::prelude::*;
use serde::Serialize;

use crate::error::{Error, Result};
use crate::simulate::capture_out::{channel_names, encode_exr};

/// An image of linear float pixels, channels interleaved.
#[derive(Clone, Debug)]
pub struct FloatImage {
    pub width: usize,
    pub height: usize,
    pub channels: Vec<String>,
    pub pixels: Vec<f32>,
}

impl FloatImage {
    pub fn new(width: usize, height: usize, c: usize, pixels: Vec<f32>) -> Self {
        FloatImage {
            width,
            height,
            channels: channel_names(c),
            pixels,
        }
    }

    /// Writes a ZIP-compressed float OpenEXR file, atomically (through
    /// [`crate::output`], as every output).
    pub fn write_exr(&self, path: &Path, overwrite: bool) -> Result<()> {
        crate::output::check_destination(path, overwrite)?;
        let bytes = encode_exr(&self.pixels, self.width, self.height, &self.channels)
            .map_err(|e| Error::io(path, std::io::Error::other(e)))?;
        crate::output::write_file_atomic(path, overwrite, &bytes)
    }

    /// Reads the first layer of an OpenEXR file, every channel.
    pub fn read_exr(path: &Path) -> Result<Self> {
        let bad = |reason: String| Error::Capture {
            path: path.into(),
            reason,
        };
        let layer = crate::capture::read_first_layer(
            path,
            crate::capture::Expect::AtMost(crate::capture::MAX_IMAGE_BYTES),
        )
        .map_err(bad)?;
        let (w, h) = (layer.size.width(), layer.size.height());
        // EXR lists channels by name (B, G, R); every output of the
        // program orders them R, G, B, then the rest by name
        let mut list: Vec<_> = layer.channel_data.list.iter().collect();
        let rank = |name: &str| ["R", "G", "B"].iter().position(|&x| x == name).unwrap_or(3);
        list.sort_by_key(|ch| rank(&ch.name.to_string()));
        let c = list.len();
        let mut pixels = vec![0.0f32; w * h * c];
        let mut channels = Vec::new();
        for (ch, channel) in list.into_iter().enumerate() {
            if channel.sample_data.len() != w * h {
                return Err(bad(format!("channel '{}' is subsampled", channel.name)));
            }
            for (i, v) in channel.sample_data.values_as_f32().enumerate() {
                pixels[i * c + ch] = v;
            }
            channels.push(channel.name.to_string());
        }
        Ok(FloatImage {
            width: w,
            height: h,
            channels,
            pixels,
        })
    }

    /// The largest value (the default `white`).
    pub fn peak(&self) -> f64 {
        self.pixels.iter().fold(0.0f64, |m, &v| m.max(v as f64))
    }

    /// The tone-mapped PNG (module docs), written atomically.
    pub fn write_png(&self, path: &Path, exposure: f64, white: f64, overwrite: bool) -> Result<()> {
        let c = self.channels.len();
        let scale = 2f64.powf(exposure) / if white > 0.0 { white } else { 1.0 };
        let rgb: Vec<u8> = self
            .pixels
            .chunks_exact(c)
            .flat_map(|p| {
                // RGB from R, G, B (alphabetical in EXR: B, G, R) or grey
                let pick = |name: &str, i: usize| {
                    self.channels
                        .iter()
                        .position(|n| n == name)
                        .map_or(p[i.min(c - 1)], |j| p[j])
                };
                [pick("R", 0), pick("G", 1), pick("B", 2)].map(|v| srgb8(v as f64 * scale))
            })
            .collect();
        write_png_rgb(path, &rgb, self.width, self.height, overwrite)
    }
}

/// The sRGB transfer curve of a linear value, as 8 bits.
fn srgb8(v: f64) -> u8 {
    let v = v.clamp(0.0, 1.0);
    let s = if v <= 0.003_130_8 {
        12.92 * v
    } else {
        1.055 * v.powf(1.0 / 2.4) - 0.055
    };
    (s * 255.0).round() as u8
}

fn write_png_rgb(path: &Path, rgb: &[u8], w: usize, h: usize, overwrite: bool) -> Result<()> {
    let encoded =
        crate::plot::encode_png(rgb, (w as u32, h as u32)).map_err(|e| Error::io(path, e))?;
    crate::output::write_file_atomic(path, overwrite, &encoded)
}

/// The numbers `compare` reports.
#[derive(Clone, Debug, Serialize)]
pub struct Comparison {
    pub rmse: f64,
    /// dB, with `peak` as the signal peak.
    pub psnr: f64,
    /// The reference's largest value.
    pub peak: f64,
    pub mean_abs_err: f64,
    pub max_abs_err: f64,
    /// Where the largest error is: pixel (x, y) and channel name.
    pub max_at: (usize, usize),
    pub max_channel: String,
    pub width: usize,
    pub height: usize,
    pub channels: Vec<String>,
}

/// Compares `test` against `reference` (same size and channels).
pub fn compare(
    reference: &FloatImage,
    test: &FloatImage,
) -> std::result::Result<Comparison, String> {
    if (reference.width, reference.height) != (test.width, test.height) {
        return Err(format!(
            "the images differ in size: {}x{} and {}x{}",
            reference.width, reference.height, test.width, test.height
        ));
    }
    if reference.channels != test.channels {
        return Err(format!(
            "the images differ in channels: {:?} and {:?}",
            reference.channels, test.channels
        ));
    }
    let c = reference.channels.len();
    let (mut sse, mut sae, mut max, mut at) = (0.0f64, 0.0f64, 0.0f64, 0usize);
    for (i, (a, b)) in reference.pixels.iter().zip(&test.pixels).enumerate() {
        let d = (*b as f64 - *a as f64).abs();
        sse += d * d;
        sae += d;
        if d > max {
            max = d;
            at = i;
        }
    }
    let n = reference.pixels.len().max(1) as f64;
    let rmse = (sse / n).sqrt();
    let peak = reference.peak();
    let pixel = at / c.max(1);
    Ok(Comparison {
        rmse,
        psnr: crate::model::psnr(peak, rmse),
        peak,
        mean_abs_err: sae / n,
        max_abs_err: max,
        max_at: (pixel % reference.width, pixel / reference.width),
        max_channel: reference.channels[at % c.max(1)].clone(),
        width: reference.width,
        height: reference.height,
        channels: reference.channels.clone(),
    })
}

/// The path of a difference image for `scale`: `DIFF_x5.png` unless the
/// name already says it.
pub fn diff_path(path: &Path, scale: f64) -> PathBuf {
    let tag = format!("x{}", trim(scale));
    let stem = path
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default();
    if stem.contains(&tag) {
        return path.to_path_buf();
    }
    let ext = path
        .extension()
        .map(|e| e.to_string_lossy().into_owned())
        .unwrap_or("png".into());
    path.with_file_name(format!("{stem}_{tag}.{ext}"))
}

fn trim(v: f64) -> String {
    let s = format!("{v}");
    s.strip_suffix(".0").map(str::to_string).unwrap_or(s)
}

/// Width of the colour bar strip beside the difference image.
const BAR: usize = 110;

/// The false-colour difference image: per pixel the mean over channels of
/// |test - ref|, times `scale`, over the reference's peak, through viridis
/// (0 dark, 1 yellow); a colour bar on the right gives the scale.
pub fn write_diff(
    reference: &FloatImage,
    test: &FloatImage,
    scale: f64,
    path: &Path,
    overwrite: bool,
) -> Result<()> {
    let (w, h, c) = (reference.width, reference.height, reference.channels.len());
    let peak = reference.peak().max(f64::MIN_POSITIVE);
    // small images are enlarged so the bar's text fits
    let zoom = (256 / h.max(1)).max(1);
    let (iw, ih) = (w * zoom + BAR, (h * zoom).max(160));
    let mut rgb = vec![255u8; iw * ih * 3];
    let colour = |t: f64| {
        let col = colorous::VIRIDIS.eval_continuous(t.clamp(0.0, 1.0));
        [col.r, col.g, col.b]
    };
    for y in 0..h * zoom {
        for x in 0..w * zoom {
            let p = (y / zoom) * w + x / zoom;
            let d: f64 = (0..c)
                .map(|ch| {
                    (test.pixels[p * c + ch] as f64 - reference.pixels[p * c + ch] as f64).abs()
                })
                .sum::<f64>()
                / c as f64;
            let at = (y * iw + x) * 3;
            rgb[at..at + 3].copy_from_slice(&colour(d * scale / peak));
        }
    }
    // the bar: 20 px wide, full range top (1) to bottom (0)
    let (bx, top, bottom) = (w * zoom + 12, 20usize, ih - 20);
    for y in top..bottom {
        let t = 1.0 - (y - top) as f64 / (bottom - top - 1).max(1) as f64;
        for x in bx..bx + 20 {
            let at = (y * iw + x) * 3;
            rgb[at..at + 3].copy_from_slice(&colour(t));
        }
    }
    {
        crate::plot::register_font();
        let root = BitMapBackend::with_buffer(&mut rgb, (iw as u32, ih as u32)).into_drawing_area();
        let style = ("sans-serif", 12).into_font().color(&BLACK);
        let label = |v: f64| format!("{:.2e}", v);
        let draw = |text: String, x: usize, y: usize| {
            root.draw(&Text::new(text, (x as i32, y as i32), style.clone()))
                .map_err(|e| Error::Plot(e.to_string()))
        };
        draw(label(peak / scale), bx + 24, top)?;
        draw("0".into(), bx + 24, bottom - 12)?;
        draw(format!("|diff| x{}", trim(scale)), bx - 4, 4)?;
        draw(format!("of peak {:.2e}", peak), bx - 4, bottom + 4)?;
        root.present().map_err(|e| Error::Plot(e.to_string()))?;
    }
    write_png_rgb(path, &rgb, iw, ih, overwrite)
}
