//! `export`: every point's diffusion profile fitted (the library's
//! [`sssfactor::export`]), written as maps and as scenes for renderers that
//! take per-point subsurface parameters.

use std::fmt;
use std::path::{Path, PathBuf};
use std::time::Instant;

use serde::Serialize;

use super::summary::emit;
use crate::cli::args::{ExportArgs, ExportTarget};
use crate::cli::bars::rows_bar;
use sssfactor::error::{Error, Result};
use sssfactor::export::{Maps, fit_maps, scenes};
use sssfactor::output::write_file_atomic;
use sssfactor::pipeline::ModelRows;
use sssfactor::render::Material;
use sssfactor::render::image::{FloatImage, default_png_scale, encode_false_colour};

pub(super) fn export(a: &ExportArgs, quiet: bool) -> Result<()> {
    let start = Instant::now();
    if !(1.0..=3.0).contains(&a.eta) {
        return Err(Error::Option {
            option: "--eta",
            reason: format!(
                "{}: a relative index of refraction between 1 and 3 (the dipole's boundary term)",
                a.eta
            ),
        });
    }
    let targets = &a.targets;
    let want = |t: ExportTarget| targets.contains(&t);
    let mut names: Vec<&str> = vec![
        "albedo.exr",
        "mfp.exr",
        "reduced_albedo.exr",
        "diffusion_length.exr",
        "fit_error.exr",
        "albedo.png",
        "mfp.png",
        "fit_error.png",
    ];
    if want(ExportTarget::Pbrt) {
        names.push("scene.pbrt");
    }
    if want(ExportTarget::Mitsuba) {
        names.extend(["scene.xml", "albedo.vol", "sigma_t.vol"]);
    }
    if want(ExportTarget::Cycles) {
        names.push("scene.py");
    }
    let material = Material::open_within(&a.material, a.budget.mem_budget)?;
    // refused before anything is written
    let held = match &material {
        Material::Data(_) => 0,
        Material::Model(m) => sssfactor::model::Representation::resident_bytes(m),
    };
    let budget = (held, a.budget.mem_budget);
    sssfactor::export::check_budget(&material.shape(), held, a.budget.mem_budget)?;
    let out_dir = super::files::OutputDir::create(&a.output)?;
    let dir = out_dir.path();
    let files: Vec<PathBuf> = names.iter().map(|n| dir.join(n)).collect();
    for f in &files {
        sssfactor::output::check_destination(f, a.force)?;
    }
    let bar = rows_bar(quiet || a.json);
    let maps = match &material {
        Material::Data(d) => fit_maps(d, a.eta, a.scale, budget, &bar)?,
        Material::Model(m) => fit_maps(&ModelRows(m), a.eta, a.scale, budget, &bar)?,
    };
    bar.finish_and_clear();
    let at = |name: &str| dir.join(name);
    write_maps(&maps, a.pixel_size, &at, a.force)?;
    let frame = scenes::Frame {
        width: maps.width,
        height: maps.height,
        pixel: a.pixel_size,
        eta: a.eta,
    };
    if want(ExportTarget::Pbrt) {
        write_file_atomic(&at("scene.pbrt"), a.force, scenes::pbrt(&frame).as_bytes())?;
    }
    let largest = maps.mfp.iter().fold(0f32, |m, &v| m.max(v)) as f64;
    let depth = scenes::slab_depth(largest);
    if want(ExportTarget::Mitsuba) {
        write_file_atomic(
            &at("scene.xml"),
            a.force,
            scenes::mitsuba(&frame, depth).as_bytes(),
        )?;
        let grid = (maps.width, maps.height, 1);
        // the grid's rows run up the y axis, the maps' down the image
        let flip = |v: &[f32]| -> Vec<f32> {
            let row = maps.width * maps.channels;
            v.chunks_exact(row).rev().flatten().copied().collect()
        };
        let sigma_t: Vec<f32> = maps
            .mfp
            .iter()
            .map(|&m| {
                if m > 0.0 {
                    (1.0 / (m as f64 * a.pixel_size)) as f32
                } else {
                    0.0
                }
            })
            .collect();
        for (name, values) in [("albedo.vol", &maps.albedo), ("sigma_t.vol", &sigma_t)] {
            let bytes = scenes::vol(&flip(values), grid, maps.channels);
            write_file_atomic(&at(name), a.force, &bytes)?;
        }
    }
    if want(ExportTarget::Cycles) {
        write_file_atomic(
            &at("scene.py"),
            a.force,
            scenes::blender(&frame, depth).as_bytes(),
        )?;
    }
    let c = maps.channels;
    let summary = ExportSummary {
        material: &a.material,
        output: dir,
        shape: material.shape().as_array(),
        pixel_size: a.pixel_size,
        eta: a.eta,
        scale: a.scale,
        profile: "dipole (Jensen et al. 2001), sampled at pixel centres",
        reflectance_mean: per_channel(&maps.reflectance, c).0,
        mfp_mean: (per_channel(&maps.mfp, c).0)
            .into_iter()
            .map(|m| m * a.pixel_size)
            .collect(),
        reduced_albedo_mean: per_channel(&maps.albedo, c).0,
        fit_error_mean: per_channel(&maps.fit_error, c).0,
        fit_error_max: per_channel(&maps.fit_error, c).1,
        seconds: start.elapsed().as_secs_f64(),
        files,
    };
    emit(&summary, a.json)
}

/// Each channel's mean and largest value of a map of `c` channels.
fn per_channel(values: &[f32], c: usize) -> (Vec<f64>, Vec<f64>) {
    let (mut sum, mut max) = (vec![0.0f64; c], vec![0.0f64; c]);
    for px in values.chunks_exact(c) {
        for (ch, &v) in px.iter().enumerate() {
            sum[ch] += v as f64;
            max[ch] = max[ch].max(v as f64);
        }
    }
    let n = (values.len() / c.max(1)).max(1) as f64;
    (sum.into_iter().map(|s| s / n).collect(), max)
}

/// The maps as EXR (mfp scaled to --pixel-size units) and PNGs to look at.
fn write_maps(maps: &Maps, pixel: f64, at: &dyn Fn(&str) -> PathBuf, force: bool) -> Result<()> {
    let (w, h, c) = (maps.width, maps.height, maps.channels);
    let image = |v: Vec<f32>| FloatImage::new(w, h, c, v);
    let mfp: Vec<f32> = maps
        .mfp
        .iter()
        .map(|&m| (m as f64 * pixel) as f32)
        .collect();
    let reflectance = image(maps.reflectance.clone());
    reflectance.write_exr(&at("albedo.exr"), force)?;
    image(mfp.clone()).write_exr(&at("mfp.exr"), force)?;
    image(maps.albedo.clone()).write_exr(&at("reduced_albedo.exr"), force)?;
    let length: Vec<f32> = maps
        .diffusion_length
        .iter()
        .map(|&m| (m as f64 * pixel) as f32)
        .collect();
    image(length).write_exr(&at("diffusion_length.exr"), force)?;
    image(maps.fit_error.clone()).write_exr(&at("fit_error.exr"), force)?;
    let scale = default_png_scale(w, h);
    reflectance.write_png(&at("albedo.png"), 0.0, 1.0, scale, force)?;
    // one value a pixel: the mean over channels (mfp), the largest (error)
    let mean: Vec<f64> = mfp
        .chunks_exact(c)
        .map(|p| p.iter().map(|&v| v as f64).sum::<f64>() / c as f64)
        .collect();
    let worst: Vec<f64> = maps
        .fit_error
        .chunks_exact(c)
        .map(|p| p.iter().fold(0f64, |m, &v| m.max(v as f64)))
        .collect();
    for (name, values) in [("mfp.png", &mean), ("fit_error.png", &worst)] {
        let top = values.iter().copied().fold(0.0, f64::max);
        let png =
            encode_false_colour(values, (w, h), top, scale).map_err(|e| Error::io(at(name), e))?;
        write_file_atomic(&at(name), force, &png)?;
    }
    Ok(())
}

/// What `export` reports.
#[derive(Serialize)]
struct ExportSummary<'a> {
    material: &'a Path,
    output: &'a Path,
    shape: [u64; 5],
    pixel_size: f64,
    eta: f64,
    /// What the material's values were multiplied by before fitting.
    scale: f64,
    /// The profile fitted to each point.
    profile: &'static str,
    /// Per channel, over the points: the fitted profiles' total diffuse
    /// reflectance, mean free path (--pixel-size units), reduced albedo,
    /// and the fit's relative error (mean and largest).
    reflectance_mean: Vec<f64>,
    mfp_mean: Vec<f64>,
    reduced_albedo_mean: Vec<f64>,
    fit_error_mean: Vec<f64>,
    fit_error_max: Vec<f64>,
    seconds: f64,
    files: Vec<PathBuf>,
}

impl fmt::Display for ExportSummary<'_> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let list = |v: &[f64]| {
            v.iter()
                .map(|x| format!("{x:.4}"))
                .collect::<Vec<_>>()
                .join(", ")
        };
        writeln!(
            f,
            "wrote {} files into {} in {:.2} s ({})",
            self.files.len(),
            self.output.display(),
            self.seconds,
            self.profile
        )?;
        writeln!(
            f,
            "  albedo (total diffuse reflectance)  {}",
            list(&self.reflectance_mean)
        )?;
        writeln!(
            f,
            "  mean free path (x{} units)         {}",
            self.pixel_size,
            list(&self.mfp_mean)
        )?;
        writeln!(
            f,
            "  fit error |fit - row| / |row|        mean {}, largest {}",
            list(&self.fit_error_mean),
            list(&self.fit_error_max)
        )
    }
}
