//! `render`, `compare` and `albedo`.

use std::time::Instant;

use serde_json::json;

use super::print_json;
use crate::cli::args::{AlbedoArgs, ImageCompareArgs, RenderArgs};
use sssfactor::error::{Error, Result};
use sssfactor::render::image::{self, FloatImage};
use sssfactor::render::{self as renderer, Material, RenderScene};

pub(super) fn render(a: &RenderArgs) -> Result<()> {
    if a.example {
        print!("{}", sssfactor::render::scene::EXAMPLE);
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
    let m = Material::open(material)?;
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
    let total = r.width * r.height;
    let summary = json!({
        "output": output, "png": a.png, "irradiance": a.irradiance, "material": material,
        "width": r.width, "height": r.height, "channels": img.channels,
        "rows_evaluated": r.rows_evaluated, "rows_total": total, "seconds": r.seconds,
        "peak": peak, "white": white, "exposure": scene.image.exposure,
    });
    if a.json {
        print_json(&summary);
    } else {
        println!(
            "wrote {} ({}x{}): {} of {} light points lit, {:.3} s; peak {:.4e}",
            output.display(),
            r.width,
            r.height,
            r.rows_evaluated,
            total,
            r.seconds,
            peak
        );
    }
    Ok(())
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
            let path = image::diff_path(p, a.scale);
            image::write_diff(&reference, &test, a.scale, &path, a.force)?;
            Some(path)
        }
        None => None,
    };
    let mut summary = serde_json::to_value(&cmp).expect("reports serialize");
    summary["reference"] = json!(a.reference);
    summary["test"] = json!(a.test);
    summary["diff"] = json!(diff);
    summary["scale"] = json!(a.scale);
    if a.json {
        print_json(&summary);
    } else {
        println!("{} against {}", a.test.display(), a.reference.display());
        println!("  RMSE          {:.6e}", cmp.rmse);
        println!(
            "  PSNR          {:.2} dB (peak {:.4e}, the reference's largest value)",
            cmp.psnr, cmp.peak
        );
        println!("  mean |error|  {:.6e}", cmp.mean_abs_err);
        println!(
            "  max |error|   {:.6e} at pixel (x={}, y={}), channel {}",
            cmp.max_abs_err, cmp.max_at.0, cmp.max_at.1, cmp.max_channel
        );
        if let Some(d) = &diff {
            println!("  difference x{} -> {}", a.scale, d.display());
        }
    }
    if let Some(limit) = a.fail_above
        && cmp.rmse > limit
    {
        return Err(Error::Threshold {
            what: "RMSE",
            option: "--fail-above",
            value: cmp.rmse,
            limit,
        });
    }
    Ok(())
}

pub(super) fn albedo(a: &AlbedoArgs) -> Result<()> {
    sssfactor::output::check_destination(&a.output, a.force)?;
    let m = Material::open(&a.material)?;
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
        Material::Model(model) => model.method().to_string(),
        Material::Data(_) => "dataset".into(),
    };
    let summary = json!({
        "output": a.output, "material": a.material, "method": method,
        "width": s.w, "height": s.h, "channels": c, "seconds": seconds, "mean": mean,
    });
    if a.json {
        print_json(&summary);
    } else {
        println!(
            "wrote {} ({}x{}, {method}) in {:.4} s; mean albedo {:?}",
            a.output.display(),
            s.w,
            s.h,
            seconds,
            mean
        );
    }
    Ok(())
}
