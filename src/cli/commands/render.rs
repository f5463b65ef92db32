//! `render`, `compare` and `albedo`.

use std::fmt;
use std::path::{Path, PathBuf};
use std::time::Instant;

use serde::Serialize;

use super::emit;
use crate::cli::args::{AlbedoArgs, ImageCompareArgs, RenderArgs};
use sssfactor::error::{Error, Result};
use sssfactor::render::image::{self, Comparison, FloatImage};
use sssfactor::render::{self as renderer, Material, RenderScene};

pub(super) fn render(a: &RenderArgs) -> Result<()> {
    if a.example {
        super::to_stdout(format_args!("{}", sssfactor::render::scene::EXAMPLE))?;
        return Ok(());
    }
    let (scene_path, material, output) = (
        a.scene.as_ref().expect("clap requires it"),
        a.material.as_ref().expect("clap requires it"),
        a.output.as_ref().expect("clap requires it"),
    );
    for p in [Some(output), a.png.as_ref(), a.irradiance.as_ref()]
        .into_iter()
        .flatten()
    {
        sssfactor::output::check_destination(p, a.force)?;
    }
    if let Some(w) = a.white
        && !(w.is_finite() && w > 0.0)
    {
        return Err(Error::Option {
            option: "--white",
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
    if let Some(png) = &a.png {
        img.write_png(png, scene.image.exposure, white, a.force)?;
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
    };
    emit(&summary, a.json)?;
    Ok(())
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
            option: "--scale",
            reason: "must be a positive number".into(),
        });
    }
    let diff = match &a.diff {
        Some(p) => {
            image::write_diff(&reference, &test, a.scale, p, a.force)?;
            Some(p.clone())
        }
        None => None,
    };
    let rmse = cmp.rmse;
    let summary = CompareSummary {
        cmp,
        reference: &a.reference,
        test: &a.test,
        diff,
        scale: a.scale,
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
