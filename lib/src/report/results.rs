//! What a results page shows: the dataset's facts, charts as figures,
//! and renders side by side with the data's and their difference maps
//! (every image tone-mapped alike, so they compare by eye).

use std::path::Path;

use super::{Figure, Page};
use crate::budget::human;
use crate::dataset::Shape;
use crate::error::{Error, Result};
use crate::plot::Chart;
use crate::render::image::{FloatImage, default_png_scale, encode_diff};

/// The amplification of every report's difference maps (one for all, so
/// the maps of one page compare).
pub const DIFF_AMPLIFICATION: f64 = 10.0;

/// The dataset's facts: its file, shape and size.
pub fn dataset_facts(input: &Path, shape: Shape) -> Vec<(&'static str, String)> {
    vec![
        ("dataset", input.display().to_string()),
        (
            "shape (H, W, KH, KW, C)",
            format!("{}, {} light points", shape, shape.rows()),
        ),
        ("size as float32", human(shape.f32_bytes())),
    ]
}

/// A chart as a figure.
pub fn chart(chart: &Chart, caption: &str) -> Result<Figure> {
    let (w, h) = crate::plot::SIZE;
    let rgb = chart.render_rgb()?;
    let png = crate::plot::encode_png(&rgb, (w, h)).map_err(|e| Error::Plot(e.to_string()))?;
    // two to a row on a wide page
    Ok(Figure {
        png,
        caption: caption.to_string(),
        height: Some(h * 2 / 3),
    })
}

/// One render to show against the reference.
pub struct Shown {
    /// What was rendered ("T=15 P=4, 42 KB").
    pub label: String,
    pub image: FloatImage,
    /// Its PSNR (dB) against the reference render.
    pub psnr: f64,
}

/// The height renders are shown at in a report (CSS pixels).
pub const RENDER_HEIGHT: u32 = 300;

/// Renders side by side: a row for each render, the data's render beside
/// it and its difference map after. Every PNG is tone-mapped with the
/// reference's peak as white and enlarged by one factor, so the images
/// compare by eye.
pub fn renders(
    page: &mut Page,
    scene: &str,
    reference: &FloatImage,
    shown: &[Shown],
) -> Result<()> {
    let scale = default_png_scale(reference.width, reference.height);
    let white = reference.peak();
    let png = |img: &FloatImage| {
        img.encode_png(0.0, white, scale)
            .map_err(|e| Error::Plot(e.to_string()))
    };
    page.heading(2, "Renders");
    page.paragraph(&format!(
        "The {scene} scene rendered from the data and from each file, one pixel per light point \
         ({}x{} points, drawn {scale}x{scale} each), all with the data render's peak ({white:.3e}) \
         as white. Each difference map shows |file - data| per pixel (the mean over channels), \
         its brightest colour at peak/{}.",
        reference.width, reference.height, DIFF_AMPLIFICATION
    ));
    let data = png(reference)?;
    for s in shown {
        page.figures(&[
            Figure {
                png: data.clone(),
                caption: "the data".into(),
                height: Some(RENDER_HEIGHT),
            },
            Figure {
                png: png(&s.image)?,
                caption: format!("{}: render PSNR {:.2} dB", s.label, s.psnr),
                height: Some(RENDER_HEIGHT),
            },
            Figure {
                png: encode_diff(
                    reference,
                    &s.image,
                    DIFF_AMPLIFICATION,
                    scale,
                    "|file - data|",
                )?,
                caption: format!("{}: |file - data|", s.label),
                height: Some(diff_height(reference.height * scale)),
            },
        ]);
    }
    Ok(())
}

/// The shown height of a difference map beside renders of `height` pixels
/// shown at [`RENDER_HEIGHT`]: the same scale, its colour-bar strip being
/// no taller than the map unless the map is short.
pub fn diff_height(height: usize) -> u32 {
    let h = height.max(crate::render::image::DIFF_MIN_HEIGHT);
    (RENDER_HEIGHT as f64 * h as f64 / height.max(1) as f64).round() as u32
}
