//! `render`, `compare` and `albedo`.

use std::fmt;
use std::path::{Path, PathBuf};
use std::time::Instant;

use serde::Serialize;

use super::report;
use super::summary::emit;
use crate::cli::args::{AlbedoArgs, ImageCompareArgs, RenderArgs};
use sssfactor::error::{Error, Result, Setting};
use sssfactor::render::image::{self, Comparison, FloatImage};
use sssfactor::render::{self as renderer, Material, RenderScene};
use sssfactor::report::Figure;

pub(super) fn render(a: &RenderArgs) -> Result<()> {
    if a.example {
        super::summary::to_stdout(format_args!("{}", sssfactor::render::scene::EXAMPLE))?;
        return Ok(());
    }
    let (scene_path, material, output) = (
        a.scene.as_ref().expect("clap requires it"),
        a.material.as_ref().expect("clap requires it"),
        a.output.as_ref().expect("clap requires it"),
    );
    let outputs: Vec<(&str, &Path)> = [
        ("-o", Some(output)),
        ("--png", a.png.as_ref()),
        ("--irradiance", a.irradiance.as_ref()),
        ("--report", a.report.as_ref()),
    ]
    .into_iter()
    .filter_map(|(name, p)| p.map(|p| (name, p.as_path())))
    .collect();
    sssfactor::output::check_destinations(&outputs, a.force)?;
    if let Some(w) = a.white
        && !(w.is_finite() && w > 0.0)
    {
        return Err(Error::Option {
            option: Setting::Caller("--white"),
            reason: "must be a positive radiance".into(),
        });
    }
    let scene = RenderScene::open(scene_path)?;
    let m = Material::open_within(material, a.budget.mem_budget)?;
    let r = renderer::render(&m, &scene)?;
    let img = FloatImage::new(r.width, r.height, r.channels, r.pixels);
    img.write_exr(output, a.force)?;
    let peak = img.peak();
    let white = a.white.unwrap_or(peak);
    let scale = a
        .png_scale
        .unwrap_or_else(|| image::default_png_scale(img.width, img.height));
    if let Some(png) = &a.png {
        img.write_png(png, scene.image.exposure, white, scale, a.force)?;
    }
    if let Some(path) = &a.irradiance {
        FloatImage::new(r.width, r.height, r.channels, r.irradiance).write_exr(path, a.force)?;
    }
    let summary = RenderSummary {
        output,
        png: a.png.as_deref(),
        irradiance: a.irradiance.as_deref(),
        material,
        width: r.width,
        height: r.height,
        channels: &img.channels,
        rows_evaluated: r.rows_evaluated,
        rows_total: r.width * r.height,
        seconds: r.seconds,
        peak,
        white,
        exposure: scene.image.exposure,
        png_scale: scale,
        report: a.report.as_deref(),
    };
    if let Some(path) = &a.report {
        let mut page = report::page(
            &format!("sssfactor render: {}", material.display()),
            "The material rendered under the scene below, one pixel per light point.",
        );
        page.heading(2, "Render").facts(&[
            ("material", material.display().to_string()),
            ("scene", scene_path.display().to_string()),
            (
                "image",
                format!("{}x{}, {}", r.width, r.height, img.channels.join(", ")),
            ),
            (
                "light points lit",
                format!("{} of {}", r.rows_evaluated, r.width * r.height),
            ),
            ("seconds", format!("{:.3}", r.seconds)),
            ("peak", format!("{peak:.4e}")),
            (
                "PNG",
                format!(
                    "white {white:.4e}, exposure {}, each pixel {scale}x{scale}",
                    scene.image.exposure
                ),
            ),
        ]);
        page.figures(&[Figure {
            png: img
                .encode_png(scene.image.exposure, white, scale)
                .map_err(|e| Error::io(path, e))?,
            caption: output.display().to_string(),
            height: None,
        }]);
        page.heading(2, "Scene").code(&scene_text(scene_path)?);
        page.write(path, a.force)?;
    }
    emit(&summary, a.json)?;
    Ok(())
}

/// The scene file's text, for a report (it was read and parsed already).
fn scene_text(path: &Path) -> Result<String> {
    sssfactor::input::read_to_string(path, sssfactor::input::SCENE_LIMIT, "scene")
}

/// What `render` reports.
#[derive(Serialize)]
struct RenderSummary<'a> {
    output: &'a Path,
    png: Option<&'a Path>,
    irradiance: Option<&'a Path>,
    material: &'a Path,
    width: usize,
    height: usize,
    channels: &'a [String],
    rows_evaluated: usize,
    rows_total: usize,
    seconds: f64,
    peak: f64,
    white: f64,
    exposure: f64,
    /// Each PNG pixel is a png_scale x png_scale block.
    png_scale: usize,
    report: Option<&'a Path>,
}

impl fmt::Display for RenderSummary<'_> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(
            f,
            "wrote {} ({}x{}): {} of {} light points lit, {:.3} s; peak {:.4e}",
            self.output.display(),
            self.width,
            self.height,
            self.rows_evaluated,
            self.rows_total,
            self.seconds,
            self.peak
        )
    }
}

pub(super) fn compare(a: &ImageCompareArgs) -> Result<()> {
    let reference = FloatImage::read_exr(&a.reference)?;
    let test = FloatImage::read_exr(&a.test)?;
    let cmp = image::compare(&reference, &test).map_err(|reason| Error::Mismatch {
        what: "compare: images",
        left: format!("{} ({reason})", a.reference.display()),
        right: a.test.display().to_string(),
    })?;
    if !(a.scale.is_finite() && a.scale > 0.0) {
        return Err(Error::Option {
            option: Setting::Caller("--scale"),
            reason: "must be a positive number".into(),
        });
    }
    let outputs: Vec<(&str, &Path)> = (a.diff.iter().map(|p| ("--diff", p.as_path())))
        .chain(a.png.iter().map(|p| ("--png", p.as_path())))
        .chain(a.report.iter().map(|p| ("--report", p.as_path())))
        .collect();
    sssfactor::output::check_destinations(&outputs, a.force)?;
    let scale = a
        .png_scale
        .unwrap_or_else(|| image::default_png_scale(reference.width, reference.height));
    // both renders tone-mapped with the reference's white point
    let white = reference.peak();
    if let [ref_png, test_png] = &a.png[..] {
        reference.write_png(ref_png, 0.0, white, scale, a.force)?;
        test.write_png(test_png, 0.0, white, scale, a.force)?;
    }
    let diff = match &a.diff {
        Some(p) => {
            let label = "|test - reference|";
            image::write_diff(&reference, &test, (a.scale, scale), label, p, a.force)?;
            Some(p.clone())
        }
        None => None,
    };
    if let Some(path) = &a.report {
        compare_page(a, &cmp, &reference, &test, scale)?.write(path, a.force)?;
    }
    let rmse = cmp.rmse;
    let summary = CompareSummary {
        cmp,
        reference: &a.reference,
        test: &a.test,
        diff,
        scale: a.scale,
        png: &a.png,
        png_scale: scale,
        report: a.report.as_deref(),
    };
    emit(&summary, a.json)?;
    if let Some(limit) = a.fail_above
        && rmse > limit
    {
        return Err(Error::Threshold {
            what: "RMSE",
            option: "--fail-above",
            value: rmse,
            limit,
        });
    }
    Ok(())
}

/// What `compare` reports: the comparison and what was compared.
#[derive(Serialize)]
struct CompareSummary<'a> {
    #[serde(flatten)]
    cmp: Comparison,
    reference: &'a Path,
    test: &'a Path,
    diff: Option<PathBuf>,
    scale: f64,
    /// The PNGs of both renders (one white point: the reference's peak),
    /// if asked for.
    png: &'a [PathBuf],
    png_scale: usize,
    report: Option<&'a Path>,
}

impl fmt::Display for CompareSummary<'_> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let cmp = &self.cmp;
        writeln!(
            f,
            "{} against {}",
            self.test.display(),
            self.reference.display()
        )?;
        writeln!(f, "  RMSE          {:.6e}", cmp.rmse)?;
        writeln!(
            f,
            "  PSNR          {:.2} dB (peak {:.4e}, the reference's largest value)",
            cmp.psnr, cmp.peak
        )?;
        writeln!(f, "  mean |error|  {:.6e}", cmp.mean_abs_err)?;
        writeln!(
            f,
            "  max |error|   {:.6e} at pixel (x={}, y={}), channel {}",
            cmp.max_abs_err, cmp.max_at.0, cmp.max_at.1, cmp.max_channel
        )?;
        if let Some(d) = &self.diff {
            writeln!(f, "  difference x{} -> {}", self.scale, d.display())?;
        }
        Ok(())
    }
}

/// `compare --report`: the numbers and the two renders beside their
/// difference.
fn compare_page(
    a: &ImageCompareArgs,
    cmp: &Comparison,
    reference: &FloatImage,
    test: &FloatImage,
    scale: usize,
) -> Result<sssfactor::report::Page> {
    let mut page = report::page(
        &format!(
            "sssfactor compare: {} against {}",
            a.test.display(),
            a.reference.display()
        ),
        "Two renders compared pixel by pixel, over every channel.",
    );
    page.heading(2, "Numbers").facts(&[
        ("reference", a.reference.display().to_string()),
        ("test", a.test.display().to_string()),
        (
            "image",
            format!("{}x{}, {}", cmp.width, cmp.height, cmp.channels.join(", ")),
        ),
        ("RMSE", format!("{:.6e}", cmp.rmse)),
        (
            "PSNR",
            format!(
                "{:.2} dB (peak {:.4e}, the reference's largest value)",
                cmp.psnr, cmp.peak
            ),
        ),
        ("mean |error|", format!("{:.6e}", cmp.mean_abs_err)),
        (
            "max |error|",
            format!(
                "{:.6e} at pixel (x={}, y={}), channel {}",
                cmp.max_abs_err, cmp.max_at.0, cmp.max_at.1, cmp.max_channel
            ),
        ),
    ]);
    let white = reference.peak();
    let png = |img: &FloatImage| {
        img.encode_png(0.0, white, scale)
            .map_err(|e| Error::Plot(e.to_string()))
    };
    page.heading(2, "Images").paragraph(&format!(
        "Both renders tone-mapped with the reference's peak ({white:.3e}) as white, each pixel \
         drawn {scale}x{scale}; the difference map's brightest colour is peak/{}.",
        a.scale
    ));
    page.figures(&[
        Figure {
            png: png(reference)?,
            caption: format!("reference: {}", a.reference.display()),
            height: Some(sssfactor::report::results::RENDER_HEIGHT),
        },
        Figure {
            png: png(test)?,
            caption: format!("test: {}, PSNR {:.2} dB", a.test.display(), cmp.psnr),
            height: Some(sssfactor::report::results::RENDER_HEIGHT),
        },
        Figure {
            png: image::encode_diff(reference, test, a.scale, scale, "|test - reference|")?,
            caption: "|test - reference|".into(),
            height: Some(sssfactor::report::results::diff_height(
                reference.height * scale,
            )),
        },
    ]);
    Ok(page)
}

pub(super) fn albedo(a: &AlbedoArgs) -> Result<()> {
    sssfactor::output::check_destination(&a.output, a.force)?;
    let m = Material::open_within(&a.material, a.budget.mem_budget)?;
    let s = m.shape();
    let start = Instant::now();
    let values = m.albedo()?;
    let seconds = start.elapsed().as_secs_f64();
    let c = s.channels();
    let mean: Vec<f64> = (0..c)
        .map(|ch| {
            values
                .iter()
                .skip(ch)
                .step_by(c)
                .map(|&v| v as f64)
                .sum::<f64>()
                / s.rows().max(1) as f64
        })
        .collect();
    FloatImage::new(s.w as usize, s.h as usize, c, values).write_exr(&a.output, a.force)?;
    let method = match &m {
        Material::Model(model) => model.method().name(),
        Material::Data(_) => "dataset",
    };
    let summary = AlbedoSummary {
        output: &a.output,
        material: &a.material,
        method,
        width: s.w,
        height: s.h,
        channels: c,
        seconds,
        mean,
    };
    emit(&summary, a.json)?;
    Ok(())
}

/// What `albedo` reports.
#[derive(Serialize)]
struct AlbedoSummary<'a> {
    output: &'a Path,
    material: &'a Path,
    /// The file's method, or "dataset".
    method: &'static str,
    width: u64,
    height: u64,
    channels: usize,
    seconds: f64,
    /// Mean albedo per channel.
    mean: Vec<f64>,
}

impl fmt::Display for AlbedoSummary<'_> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(
            f,
            "wrote {} ({}x{}, {}) in {:.4} s; mean albedo {:?}",
            self.output.display(),
            self.width,
            self.height,
            self.method,
            self.seconds,
            self.mean
        )
    }
}
