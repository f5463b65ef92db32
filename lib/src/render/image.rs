//! Images in and out: linear EXR, tone-mapped PNG, and the comparison of
//! two renders with its false-colour difference image.
//!
//! Tone mapping (PNG only): v' = v * 2^exposure / white, clamped to [0, 1],
//! then the sRGB transfer curve, 8 bits. `white` defaults to the image's
//! largest value (so nothing clips); renders to be compared should share
//! one `white` (`render --white`; `compare` and the reports use the
//! reference's). A PNG is enlarged by a whole factor, each pixel a block
//! (nearest neighbour), by default until its longer side is at least
//! [`MIN_PNG_SIDE`] pixels; a difference image is drawn at the same factor
//! as the renders it compares.

use std::path::Path;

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
        self.check_finite(path)?;
        let bytes = encode_exr(&self.pixels, self.width, self.height, &self.channels)
            .map_err(|e| Error::io(path, std::io::Error::other(e)))?;
        crate::output::write_file_atomic(path, overwrite, &bytes)
    }

    /// Refuses to write an image holding a NaN or an infinity (a forged
    /// model's render), naming the pixel.
    pub fn check_finite(&self, path: &Path) -> Result<()> {
        match self.pixels.iter().position(|v| !v.is_finite()) {
            None => Ok(()),
            Some(i) => {
                let px = i / self.channels.len().max(1);
                Err(Error::io(
                    path,
                    std::io::Error::other(format!(
                        "pixel ({}, {}) is {}: an image is written only of finite values \
                         (a forged or corrupt material?); nothing is written",
                        px % self.width.max(1),
                        px / self.width.max(1),
                        self.pixels[i]
                    )),
                ))
            }
        }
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

    /// The tone-mapped sRGB pixels (module docs), 3 bytes a pixel, one
    /// pixel per image pixel.
    pub fn tone_mapped(&self, exposure: f64, white: f64) -> Vec<u8> {
        let c = self.channels.len();
        let scale = 2f64.powf(exposure) / if white > 0.0 { white } else { 1.0 };
        // RGB from R, G, B (alphabetical in EXR: B, G, R) or grey
        let at = |name: &str, i: usize| {
            self.channels
                .iter()
                .position(|n| n == name)
                .unwrap_or(i.min(c.saturating_sub(1)))
        };
        let rgb = [at("R", 0), at("G", 1), at("B", 2)];
        self.pixels
            .chunks_exact(c.max(1))
            .flat_map(|p| rgb.map(|j| srgb8(p[j] as f64 * scale)))
            .collect()
    }

    /// The tone-mapped image as PNG bytes, each pixel a `scale` × `scale`
    /// block (nearest neighbour: one light point stays one visible square).
    pub fn encode_png(&self, exposure: f64, white: f64, scale: usize) -> std::io::Result<Vec<u8>> {
        let s = scale.max(1);
        let big = enlarge(
            &self.tone_mapped(exposure, white),
            self.width,
            self.height,
            s,
        );
        crate::plot::encode_png(&big, ((self.width * s) as u32, (self.height * s) as u32))
    }

    /// The tone-mapped PNG (module docs), enlarged `scale` times, written
    /// atomically.
    pub fn write_png(
        &self,
        path: &Path,
        exposure: f64,
        white: f64,
        scale: usize,
        overwrite: bool,
    ) -> Result<()> {
        self.check_finite(path)?;
        let encoded = self
            .encode_png(exposure, white, scale)
            .map_err(|e| Error::io(path, e))?;
        crate::output::write_file_atomic(path, overwrite, &encoded)
    }
}

/// The longer side a PNG gets by default: a light grid of 48 × 48 points
/// is drawn 528 px wide, large enough to see each point.
pub const MIN_PNG_SIDE: usize = 512;

/// The largest enlargement `--png-scale` takes.
pub const MAX_PNG_SCALE: usize = 64;

/// The default enlargement of a `width` × `height` image: the smallest
/// whole factor giving the longer side at least [`MIN_PNG_SIDE`] pixels
/// (1 for images that large already).
pub fn default_png_scale(width: usize, height: usize) -> usize {
    MIN_PNG_SIDE
        .div_ceil(width.max(height).max(1))
        .clamp(1, MAX_PNG_SCALE)
}

/// Each pixel of an RGB8 image repeated as an `s` × `s` block.
fn enlarge(rgb: &[u8], w: usize, h: usize, s: usize) -> Vec<u8> {
    if s == 1 {
        return rgb.to_vec();
    }
    let mut out = Vec::with_capacity(rgb.len() * s * s);
    for y in 0..h {
        let row: Vec<u8> = rgb[y * w * 3..(y + 1) * w * 3]
            .chunks_exact(3)
            .flat_map(|p| std::iter::repeat_n(p, s).flatten().copied())
            .collect();
        for _ in 0..s {
            out.extend_from_slice(&row);
        }
    }
    out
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

/// Width of the colour-bar strip right of a difference map.
const BAR: usize = 280;
/// A difference image's least height, so that its colour bar's labels fit
/// (a shorter map is padded below).
pub const DIFF_MIN_HEIGHT: usize = 300;

/// The false-colour difference image as PNG bytes: per pixel the mean over
/// channels of |test - reference|, through viridis from 0 (dark) to
/// `peak / amplification` (yellow; larger errors clip), with `peak` the
/// reference's largest value. Each pixel is a `scale` × `scale` block, so
/// the map has the size of the renders it compares drawn at the same
/// scale. A strip right of the map holds the colour bar, labelled with the
/// error itself (unscaled radiance) and the amplification said once, and
/// titled `label` (what the difference is of: `|file - data|`).
pub fn encode_diff(
    reference: &FloatImage,
    test: &FloatImage,
    amplification: f64,
    scale: usize,
    label: &str,
) -> Result<Vec<u8>> {
    if (reference.width, reference.height, reference.channels.len())
        != (test.width, test.height, test.channels.len())
    {
        return Err(Error::Plot(format!(
            "a difference image needs images of one size: {}x{}x{} and {}x{}x{}",
            reference.width,
            reference.height,
            reference.channels.len(),
            test.width,
            test.height,
            test.channels.len()
        )));
    }
    let (w, h, c) = (reference.width, reference.height, reference.channels.len());
    let s = scale.max(1);
    let peak = reference.peak().max(f64::MIN_POSITIVE);
    let full = peak / amplification;
    let (mw, mh) = (w * s, h * s);
    let (iw, ih) = (mw + BAR, mh.max(DIFF_MIN_HEIGHT));
    let mut rgb = vec![255u8; iw * ih * 3];
    let colour = viridis;
    for y in 0..h {
        for x in 0..w {
            let p = y * w + x;
            let d = (0..c)
                .map(|ch| {
                    (test.pixels[p * c + ch] as f64 - reference.pixels[p * c + ch] as f64).abs()
                })
                .sum::<f64>()
                / c.max(1) as f64;
            let px = colour(d / full);
            for yy in y * s..(y + 1) * s {
                for xx in x * s..(x + 1) * s {
                    let at = (yy * iw + xx) * 3;
                    rgb[at..at + 3].copy_from_slice(&px);
                }
            }
        }
    }
    let notes = [
        format!("top = peak/{}", trim(amplification)),
        format!("peak {peak:.3e}"),
    ];
    draw_bar(&mut rgb, (iw, ih), mw, full, label, &notes)?;
    crate::plot::encode_png(&rgb, (iw as u32, ih as u32)).map_err(|e| Error::Plot(e.to_string()))
}

/// The colour bar in the strip right of a map `mw` wide, in an image
/// (`rgb`) `iw` x `ih`: viridis 22 px wide from 0 (bottom) to `full`
/// (top), five ticks labelled with their values, `title` above it and up
/// to two `notes` below.
fn draw_bar(
    rgb: &mut [u8],
    (iw, ih): (usize, usize),
    mw: usize,
    full: f64,
    title: &str,
    notes: &[String],
) -> Result<()> {
    let (bx, top, bottom) = (mw + 14, 46usize, ih - 88);
    let span = (bottom - top - 1).max(1) as f64;
    for y in top..bottom {
        let t = 1.0 - (y - top) as f64 / span;
        for x in bx..bx + 22 {
            let at = (y * iw + x) * 3;
            rgb[at..at + 3].copy_from_slice(&viridis(t));
        }
    }
    crate::plot::register_font();
    let root = BitMapBackend::with_buffer(rgb, (iw as u32, ih as u32)).into_drawing_area();
    // large enough to read where a report draws the map at a third of its
    // size
    let style = ("sans-serif", 26).into_font().color(&BLACK);
    let draw = |text: String, x: usize, y: usize| {
        root.draw(&Text::new(text, (x as i32, y as i32), style.clone()))
            .map_err(|e| Error::Plot(e.to_string()))
    };
    draw(title.into(), mw + 8, 10)?;
    for q in [0.0, 0.25, 0.5, 0.75, 1.0] {
        let y = top + ((1.0 - q) * span) as usize;
        root.draw(&PathElement::new(
            vec![((bx + 22) as i32, y as i32), ((bx + 28) as i32, y as i32)],
            BLACK,
        ))
        .map_err(|e| Error::Plot(e.to_string()))?;
        let label = if q == 0.0 {
            "0".to_string()
        } else {
            format!("{:.2e}", q * full)
        };
        draw(label, bx + 32, y.saturating_sub(13))?;
    }
    for (i, note) in notes.iter().take(2).enumerate() {
        draw(note.clone(), mw + 8, bottom + 14 + 36 * i)?;
    }
    root.present().map_err(|e| Error::Plot(e.to_string()))
}

/// [`encode_diff`], written atomically to `path`.
pub fn write_diff(
    reference: &FloatImage,
    test: &FloatImage,
    (amplification, scale): (f64, usize),
    label: &str,
    path: &Path,
    overwrite: bool,
) -> Result<()> {
    let encoded = encode_diff(reference, test, amplification, scale, label)?;
    crate::output::write_file_atomic(path, overwrite, &encoded)
}

fn trim(v: f64) -> String {
    let s = format!("{v}");
    s.strip_suffix(".0").map(str::to_string).unwrap_or(s)
}

/// A map of one value per pixel as false colour (viridis, 0 dark to `top`
/// yellow, larger values clipped), each pixel a `scale` × `scale` block,
/// with its colour bar right of it (titled `title`, the values labelled,
/// `notes` below: what the value is), as PNG bytes.
pub fn encode_false_colour(
    values: &[f64],
    (width, height): (usize, usize),
    top: f64,
    scale: usize,
    (title, notes): (&str, &[String]),
) -> Result<Vec<u8>> {
    let top = if top > 0.0 { top } else { 1.0 };
    let s = scale.max(1);
    let (mw, mh) = (width * s, height * s);
    let (iw, ih) = (mw + BAR, mh.max(DIFF_MIN_HEIGHT));
    let mut rgb = vec![255u8; iw * ih * 3];
    for (p, &v) in values.iter().enumerate().take(width * height) {
        let (x, y) = (p % width, p / width);
        let px = viridis(v / top);
        for yy in y * s..(y + 1) * s {
            let at = (yy * iw + x * s) * 3;
            for chunk in rgb[at..at + s * 3].chunks_exact_mut(3) {
                chunk.copy_from_slice(&px);
            }
        }
    }
    draw_bar(&mut rgb, (iw, ih), mw, top, title, notes)?;
    crate::plot::encode_png(&rgb, (iw as u32, ih as u32)).map_err(|e| Error::Plot(e.to_string()))
}

/// The false colour of `t` in [0, 1] (clamped): viridis, dark to yellow.
fn viridis(t: f64) -> [u8; 3] {
    let c = colorous::VIRIDIS.eval_continuous(t.clamp(0.0, 1.0));
    [c.r, c.g, c.b]
}
