//! The files of an export: the fitted maps as EXR (lengths in the unit of
//! one pixel's side) with PNGs to look at, and each renderer's scene with
//! the volumes it reads.

use std::path::{Path, PathBuf};

use super::Maps;
use super::scenes::{self, Frame};
use crate::error::{Error, Result};
use crate::output::{Batch, write_file_atomic};
use crate::render::image::{FloatImage, default_png_scale, encode_false_colour};

/// The renderers' scenes an export writes beside its maps.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Scenes {
    /// scene.pbrt for pbrt-v4.
    pub pbrt: bool,
    /// scene.xml with albedo.vol and sigma_t.vol for Mitsuba 3.
    pub mitsuba: bool,
    /// scene.py for Blender Cycles.
    pub cycles: bool,
}

/// The maps' file names, in the order they are written.
const MAPS: [&str; 8] = [
    "albedo.exr",
    "mfp.exr",
    "reduced_albedo.exr",
    "diffusion_length.exr",
    "fit_error.exr",
    "albedo.png",
    "mfp.png",
    "fit_error.png",
];

/// The names of every file an export with `scenes` writes, in order.
pub fn names(scenes: Scenes) -> Vec<&'static str> {
    let mut names = MAPS.to_vec();
    if scenes.pbrt {
        names.push("scene.pbrt");
    }
    if scenes.mitsuba {
        names.extend(["scene.xml", "albedo.vol", "sigma_t.vol"]);
    }
    if scenes.cycles {
        names.push("scene.py");
    }
    names
}

/// Writes the maps and `scenes` into `dir` for a pixel of side `pixel` and
/// relative index of refraction `eta`, as one batch: every file or none
/// (`force` replaces existing ones).
pub fn write(
    maps: &Maps,
    (pixel, eta): (f64, f64),
    scenes: Scenes,
    dir: &Path,
    force: bool,
) -> Result<()> {
    let batch = Batch::open()?;
    write_all(maps, (pixel, eta), scenes, dir, force)?;
    batch.commit()
}

fn write_all(
    maps: &Maps,
    (pixel, eta): (f64, f64),
    scenes: Scenes,
    dir: &Path,
    force: bool,
) -> Result<()> {
    let at = |name: &str| dir.join(name);
    exportable(maps, pixel)?;
    write_maps(maps, pixel, &at, force)?;
    let frame = Frame {
        width: maps.width,
        height: maps.height,
        pixel,
        eta,
    };
    if scenes.pbrt {
        write_file_atomic(&at("scene.pbrt"), force, scenes::pbrt(&frame).as_bytes())?;
    }
    let largest = maps.mfp.iter().fold(0f32, |m, &v| m.max(v)) as f64;
    let depth = scenes::slab_depth(largest);
    if scenes.mitsuba {
        write_file_atomic(
            &at("scene.xml"),
            force,
            scenes::mitsuba(&frame, depth).as_bytes(),
        )?;
        for (name, bytes) in volumes(maps, pixel) {
            write_file_atomic(&at(name), force, &bytes)?;
        }
    }
    if scenes.cycles {
        write_file_atomic(
            &at("scene.py"),
            force,
            scenes::blender(&frame, depth).as_bytes(),
        )?;
    }
    Ok(())
}

/// Refuses, before any file, maps whose exported values would not all be
/// finite float32: the mean free paths and diffusion lengths in `pixel`
/// units, σt = 1 / (mfp × pixel), the scenes' extents, and the fitted
/// maps themselves (the material's values times `--scale` out of float32's
/// range make a fit of infinities). Each names the option that can put it
/// right, and the light point.
fn exportable(maps: &Maps, pixel: f64) -> Result<()> {
    let (w, c) = (maps.width, maps.channels);
    let at = |i: usize| (i / c / w, i / c % w, i % c);
    let option = |name, reason: String| {
        Err(Error::Option {
            option: crate::error::Setting::Caller(name),
            reason,
        })
    };
    let holdable = |v: f64| v.is_finite() && v.abs() <= f32::MAX as f64;
    for (name, values) in [
        ("albedo", &maps.reflectance),
        ("reduced albedo", &maps.albedo),
        ("fit error", &maps.fit_error),
        ("mean free path", &maps.mfp),
    ] {
        if let Some(i) = values.iter().position(|&v| !holdable(v as f64)) {
            let (iy, ix, ch) = at(i);
            return option(
                "--scale",
                format!(
                    "the fitted {name} is {} at light ({iy}, {ix}), channel {ch}: the material's \
                     values times --scale must stay well within float32 (or the material is \
                     forged or corrupt)",
                    values[i]
                ),
            );
        }
    }
    for (i, &m) in maps.mfp.iter().enumerate() {
        let length = m as f64 * pixel;
        let sigma = if m > 0.0 { 1.0 / length } else { 0.0 };
        let d = maps.diffusion_length[i] as f64 * pixel;
        if !(holdable(length) && holdable(sigma) && holdable(d)) || (m > 0.0 && length == 0.0) {
            let (iy, ix, ch) = at(i);
            return option(
                "--pixel-size",
                format!(
                    "{pixel:e} makes the mean free path {length:e} and sigma_t {sigma:e} at light \
                     ({iy}, {ix}), channel {ch}, beyond float32: give the pixel's side in a unit \
                     nearer the material's scale"
                ),
            );
        }
    }
    Ok(())
}

/// Mitsuba's grid volumes of the albedo and of σt = 1 / (mfp × pixel) (0
/// where the mean free path is), one voxel a light point.
fn volumes(maps: &Maps, pixel: f64) -> [(&'static str, Vec<u8>); 2] {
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
                (1.0 / (m as f64 * pixel)) as f32
            } else {
                0.0
            }
        })
        .collect();
    [("albedo.vol", &maps.albedo), ("sigma_t.vol", &sigma_t)]
        .map(|(name, values)| (name, scenes::vol(&flip(values), grid, maps.channels)))
}

/// The maps as EXR (mfp and diffusion length scaled to `pixel` units) and
/// PNGs to look at.
fn write_maps(maps: &Maps, pixel: f64, at: &dyn Fn(&str) -> PathBuf, force: bool) -> Result<()> {
    let (w, h, c) = (maps.width, maps.height, maps.channels);
    let image = |v: Vec<f32>| FloatImage::new(w, h, c, v);
    let scaled = |v: &[f32]| -> Vec<f32> { v.iter().map(|&m| (m as f64 * pixel) as f32).collect() };
    let mfp = scaled(&maps.mfp);
    let reflectance = image(maps.reflectance.clone());
    reflectance.write_exr(&at("albedo.exr"), force)?;
    image(mfp.clone()).write_exr(&at("mfp.exr"), force)?;
    image(maps.albedo.clone()).write_exr(&at("reduced_albedo.exr"), force)?;
    image(scaled(&maps.diffusion_length)).write_exr(&at("diffusion_length.exr"), force)?;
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
    let maps = [
        ("mfp.png", &mean, "mean free path", "mean of the channels"),
        ("fit_error.png", &worst, "fit error", "largest channel's"),
    ];
    for (name, values, title, note) in maps {
        let top = values.iter().copied().fold(0.0, f64::max);
        let notes = [note.to_string(), format!("largest {top:.3e}")];
        let png = encode_false_colour(values, (w, h), top, scale, (title, &notes))?;
        write_file_atomic(&at(name), force, &png)?;
    }
    Ok(())
}

/// A reduced albedo at or above this is the dipole's limit: its total
/// reflectance cannot grow further (0.99978 at η = 1.3), so a fit there
/// says the row holds more light than a dipole returns.
pub const SATURATED_ALBEDO: f32 = 0.9999;

impl Maps {
    /// Each channel's share of points whose fit is at the dipole's albedo
    /// limit (`SATURATED_ALBEDO`): values that are not Rd per unit of
    /// incident power (a capture's radiance in a renderer's units) pin
    /// every fit there.
    pub fn saturated(&self) -> Vec<f64> {
        let c = self.channels.max(1);
        let mut count = vec![0usize; c];
        for px in self.albedo.chunks_exact(c) {
            for (ch, &a) in px.iter().enumerate() {
                count[ch] += (a >= SATURATED_ALBEDO) as usize;
            }
        }
        let n = (self.albedo.len() / c).max(1) as f64;
        count.into_iter().map(|k| k as f64 / n).collect()
    }

    /// Each channel's mean and largest value of one of the maps.
    pub fn per_channel(&self, values: &[f32]) -> (Vec<f64>, Vec<f64>) {
        let c = self.channels;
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
}
