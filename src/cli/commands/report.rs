//! What every run's HTML report shares (the page itself is
//! [`sssfactor::report`]): the command line that made it, the dataset, the
//! charts, and renders side by side with their difference maps.

use std::path::Path;

use sssfactor::budget::human;
use sssfactor::dataset::Shape;
use sssfactor::error::{Error, Result};
use sssfactor::pipeline::sweep_report::RankedPoint;
use sssfactor::plot::Chart;
use sssfactor::render::image::{FloatImage, default_png_scale, encode_diff};
use sssfactor::render::measure;
use sssfactor::report::{Figure, Page};

/// The amplification of every report's difference maps (one for all, so
/// the maps of one page compare).
pub(super) const DIFF_AMPLIFICATION: f64 = 10.0;

/// A page titled `title`, opening with `what` the run did and the command
/// line that ran it.
pub(super) fn page(title: &str, what: &str) -> Page {
    let mut page = Page::new(title);
    page.paragraph(what);
    page.code(&command_line());
    page
}

/// The command line as a shell would take it back: arguments quoted where
/// they hold anything but plain characters.
pub(super) fn command_line() -> String {
    let plain = |c: char| c.is_ascii_alphanumeric() || "-_./=,:+@%".contains(c);
    let args: Vec<String> = std::env::args_os()
        .enumerate()
        .map(|(i, a)| {
            let a = a.to_string_lossy().into_owned();
            let a = if i == 0 {
                Path::new(&a)
                    .file_name()
                    .map_or(a.clone(), |n| n.to_string_lossy().into_owned())
            } else {
                a
            };
            if !a.is_empty() && a.chars().all(plain) {
                a
            } else {
                format!("'{}'", a.replace('\'', "'\\''"))
            }
        })
        .collect();
    args.join(" ")
}

/// The dataset's facts: its file, shape and size.
pub(super) fn dataset_facts(input: &Path, shape: Shape) -> Vec<(&'static str, String)> {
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
pub(super) fn chart(chart: &Chart, caption: &str) -> Result<Figure> {
    let (w, h) = sssfactor::plot::SIZE;
    let rgb = chart.render_rgb()?;
    let png = sssfactor::plot::encode_png(&rgb, (w, h)).map_err(|e| Error::Plot(e.to_string()))?;
    // two to a row on a wide page
    Ok(Figure {
        png,
        caption: caption.to_string(),
        height: Some(h * 2 / 3),
    })
}

/// One render to show against the reference.
pub(super) struct Shown {
    /// What was rendered ("T=15 P=4, 42 KB").
    pub label: String,
    pub image: FloatImage,
    /// Its PSNR (dB) against the reference render.
    pub psnr: f64,
}

/// The height renders are shown at in a report (CSS pixels).
pub(super) const RENDER_HEIGHT: u32 = 300;

/// Renders side by side: a row for each render, the data's render beside
/// it and its difference map after. Every PNG is tone-mapped with the
/// reference's peak as white and enlarged by one factor, so the images
/// compare by eye.
pub(super) fn renders(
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
                png: encode_diff(reference, &s.image, DIFF_AMPLIFICATION, scale)?,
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
pub(super) fn diff_height(height: usize) -> u32 {
    let h = height.max(sssfactor::render::image::DIFF_MIN_HEIGHT);
    (RENDER_HEIGHT as f64 * h as f64 / height.max(1) as f64).round() as u32
}

/// `compress --report`: the summary as printed, and the file's render
/// (`shown`) beside the data's (`reference`).
pub(super) fn compressed(
    title: &str,
    summary: &dyn std::fmt::Display,
    input: &Path,
    shape: Shape,
    reference: &measure::Reference,
    shown: Shown,
) -> Result<Page> {
    let mut page = page(
        title,
        "A dataset compressed into a factored file, measured against the data and rendered.",
    );
    page.heading(2, "Dataset")
        .facts(&dataset_facts(input, shape));
    page.heading(2, "Summary").code(&summary.to_string());
    renders(&mut page, "spot", reference.image(), &[shown])?;
    Ok(page)
}

/// A sweep's table: every candidate, the numbers of sweep.json.
pub(super) fn sweep_table(page: &mut Page, id: &str, points: &[RankedPoint]) {
    let header = [
        "T",
        "P",
        "bytes",
        "ratio",
        "RMSE",
        "PSNR dB",
        "spot dB",
        "compress s (modelled)",
        "decode s (modelled)",
        "front",
    ];
    let rows: Vec<Vec<String>> = points
        .iter()
        .map(|r| {
            let p = &r.point;
            vec![
                p.terms.to_string(),
                p.degree.to_string(),
                p.bytes.to_string(),
                format!("{:.1}", p.compression_ratio),
                format!("{:.4e}", p.rmse),
                format!("{:.2}", p.psnr),
                p.spot_psnr.map_or("-".into(), |v| format!("{v:.2}")),
                format!("{:.3}", p.compress_seconds),
                format!("{:.3}", p.decode_seconds),
                r.fronts().into(),
            ]
        })
        .collect();
    page.table(id, &header, &rows);
}

/// Which of a sweep's points to render: the bytes front's smallest, middle
/// and largest file (fewer when the front is shorter), by index.
pub(super) fn front_to_render(points: &[RankedPoint]) -> Vec<usize> {
    let mut front: Vec<usize> = (0..points.len())
        .filter(|&i| points[i].pareto_bytes)
        .collect();
    front.sort_by_key(|&i| points[i].point.bytes);
    let mut picked: Vec<usize> = match front.len() {
        0 => vec![],
        n => vec![front[0], front[n / 2], front[n - 1]],
    };
    picked.dedup();
    picked
}
