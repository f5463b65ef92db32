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
use sssfactor::error::{Error, Result, Setting};
use sssfactor::export::{Scenes, fit_maps, names};
use sssfactor::pipeline::ModelRows;
use sssfactor::render::Material;

pub(super) fn export(a: &ExportArgs, quiet: bool) -> Result<()> {
    let start = Instant::now();
    if !(1.0..=3.0).contains(&a.eta) {
        return Err(Error::Option {
            option: Setting::Caller("--eta"),
            reason: format!(
                "{}: a relative index of refraction between 1 and 3 (the dipole's boundary term)",
                a.eta
            ),
        });
    }
    let want = |t: ExportTarget| a.targets.contains(&t);
    let scenes = Scenes {
        pbrt: want(ExportTarget::Pbrt),
        mitsuba: want(ExportTarget::Mitsuba),
        cycles: want(ExportTarget::Cycles),
    };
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
    let files: Vec<PathBuf> = names(scenes).iter().map(|n| dir.join(n)).collect();
    for f in &files {
        sssfactor::output::check_destination(f, a.force)?;
    }
    let bar = rows_bar(quiet || a.json);
    let maps = match &material {
        Material::Data(d) => fit_maps(d, a.eta, a.scale, budget, &bar)?,
        Material::Model(m) => fit_maps(&ModelRows(m), a.eta, a.scale, budget, &bar)?,
    };
    bar.finish_and_clear();
    sssfactor::export::write(&maps, (a.pixel_size, a.eta), scenes, dir, a.force)?;
    let summary = ExportSummary {
        material: &a.material,
        output: dir,
        shape: material.shape().as_array(),
        pixel_size: a.pixel_size,
        eta: a.eta,
        scale: a.scale,
        profile: "dipole (Jensen et al. 2001), sampled at pixel centres",
        reflectance_mean: maps.per_channel(&maps.reflectance).0,
        mfp_mean: (maps.per_channel(&maps.mfp).0)
            .into_iter()
            .map(|m| m * a.pixel_size)
            .collect(),
        reduced_albedo_mean: maps.per_channel(&maps.albedo).0,
        fit_error_mean: maps.per_channel(&maps.fit_error).0,
        fit_error_max: maps.per_channel(&maps.fit_error).1,
        saturated: maps.saturated(),
        seconds: start.elapsed().as_secs_f64(),
        files,
    };
    emit(&summary, a.json)
}

/// The share of saturated fits (in some channel) above which `export`
/// warns that the values look uncalibrated: a few bright points of real
/// data can reach the limit, most cannot.
const SATURATION_WARNING: f64 = 0.05;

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
    /// Per channel, the share of points whose fit is at the dipole's
    /// albedo limit (the values are then likely not Rd per unit of incident
    /// power: see --scale).
    saturated: Vec<f64>,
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
        )?;
        let most = self.saturated.iter().copied().fold(0.0, f64::max);
        if most > SATURATION_WARNING {
            writeln!(
                f,
                "  warning: {:.0}% of the points' fits are at the dipole's albedo limit \
                 (more light leaves than a dipole can return): the values are likely not \
                 Rd per unit of incident power, a capture's radiance in its renderer's units \
                 for one; see the data's albedo with `sssfactor albedo {} -o albedo.exr` (its \
                 mean is below 1 where calibrated) and give --scale FACTOR \
                 (docs/rendering.md)",
                most * 100.0,
                self.material.display()
            )?;
        }
        Ok(())
    }
}
