//! `render`, `compare`, `albedo` and `export`: images and renderer
//! exports of a material.

use std::path::PathBuf;

use clap::Args;

use crate::cli::values::{
    exr_out, finite_nonnegative, finite_positive, html_out, png_out, png_scale,
};

use super::common::*;

#[derive(Args, Debug)]
pub struct RenderArgs {
    /// The scene (TOML); see --example.
    #[arg(required_unless_present = "example")]
    pub scene: Option<PathBuf>,
    /// What to render: a .sssf file (any method) or an Rd dataset (.npy).
    #[arg(long, required_unless_present = "example")]
    pub material: Option<PathBuf>,
    /// The linear float image to write (OpenEXR, .exr).
    #[arg(short, long, required_unless_present = "example", value_parser = exr_out)]
    pub output: Option<PathBuf>,
    /// Also a tone-mapped sRGB PNG.
    #[arg(long, value_name = "PATH", value_parser = png_out)]
    pub png: Option<PathBuf>,
    /// The PNG's white point: radiance mapped to 1 [default: the image's
    /// largest value]. Give renders to be compared the same one.
    #[arg(long, value_name = "W", value_parser = finite_positive)]
    pub white: Option<f64>,
    /// Draw each pixel of the PNG as an N x N block (1 to 64) [default:
    /// the least N giving the longer side 512 px or more].
    #[arg(long, value_name = "N", value_parser = png_scale)]
    pub png_scale: Option<usize>,
    /// Also a one-page HTML report: the render, the scene and the numbers.
    #[arg(long, value_name = "PATH", value_parser = html_out)]
    pub report: Option<PathBuf>,
    /// Also the irradiance map E used (OpenEXR).
    #[arg(long, value_name = "PATH", value_parser = exr_out)]
    pub irradiance: Option<PathBuf>,
    /// Print a complete example scene and exit.
    #[arg(long)]
    pub example: bool,
    #[command(flatten)]
    pub budget: Budget,
    /// Overwrite outputs that exist.
    #[arg(long)]
    pub force: bool,
    /// Print rows_evaluated, seconds, peak, white, ... as JSON.
    #[arg(long)]
    pub json: bool,
}

#[derive(Args, Debug)]
pub struct ImageCompareArgs {
    /// The reference render (EXR).
    pub reference: PathBuf,
    /// The render to measure (EXR, same size and channels).
    pub test: PathBuf,
    /// Write the false-colour difference |test - ref| (viridis, a colour
    /// bar labelled in unscaled error) to this PNG, under exactly this name.
    #[arg(long, value_name = "PATH", value_parser = png_out)]
    pub diff: Option<PathBuf>,
    /// Amplification of the difference image: its brightest colour is the
    /// reference's peak / SCALE.
    #[arg(long, default_value_t = 5.0, value_parser = finite_positive)]
    pub scale: f64,
    /// Also both renders as PNGs, tone-mapped with one white point (the
    /// reference's peak), so they can be compared by eye.
    #[arg(long, value_names = ["REF_PNG", "TEST_PNG"], num_args = 2, value_parser = png_out)]
    pub png: Vec<PathBuf>,
    /// Draw each pixel of the PNGs as an N x N block [default: the least N
    /// giving the longer side 512 px or more].
    #[arg(long, value_name = "N", value_parser = png_scale)]
    pub png_scale: Option<usize>,
    /// Also a one-page HTML report (the numbers, the renders side by side
    /// and the difference, images inlined).
    #[arg(long, value_name = "PATH", value_parser = html_out)]
    pub report: Option<PathBuf>,
    /// Exit with status 1 when the RMSE exceeds this (for scripts).
    #[arg(long, value_name = "RMSE", value_parser = finite_nonnegative)]
    pub fail_above: Option<f64>,
    /// Overwrite outputs that exist.
    #[arg(long)]
    pub force: bool,
    /// Print rmse, psnr, peak, mean_abs_err, max_abs_err, max_at as JSON.
    #[arg(long)]
    pub json: bool,
}

#[derive(Args, Debug)]
pub struct AlbedoArgs {
    /// A .sssf file (any method) or an Rd dataset (.npy).
    pub material: PathBuf,
    /// The albedo image to write (OpenEXR, one pixel per light point).
    #[arg(short, long, value_parser = exr_out)]
    pub output: PathBuf,
    #[command(flatten)]
    pub budget: Budget,
    /// Overwrite outputs that exist.
    #[arg(long)]
    pub force: bool,
    /// Print seconds, shape, mean albedo per channel as JSON.
    #[arg(long)]
    pub json: bool,
}

/// Which files `export` writes.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum ExportTarget {
    /// albedo, mfp, fit_error (EXR, and PNGs to look at).
    Maps,
    /// scene.pbrt for pbrt-v4.
    Pbrt,
    /// scene.xml with albedo.vol and sigma_t.vol for Mitsuba 3.
    Mitsuba,
    /// scene.py for `blender -b -P scene.py` (Cycles).
    Cycles,
}

#[derive(Args, Debug)]
pub struct ExportArgs {
    /// A .sssf file (any method) or an Rd dataset (.npy).
    pub material: PathBuf,
    /// The folder to write into (created if absent).
    #[arg(short, long)]
    pub output: PathBuf,
    /// What to write, comma-separated; the maps come with every scene.
    #[arg(
        long = "for",
        value_delimiter = ',',
        default_value = "maps,pbrt,mitsuba,cycles"
    )]
    pub targets: Vec<ExportTarget>,
    /// A pixel's side (one light point), in the unit the mean free paths
    /// and the scenes are written in (e.g. 0.5 for 0.5 mm pixels).
    #[arg(long, default_value_t = 1.0, value_name = "LENGTH", value_parser = finite_positive)]
    pub pixel_size: f64,
    /// The material's relative index of refraction, for the profile's
    /// boundary and the scenes.
    #[arg(long, default_value_t = 1.3, value_parser = finite_positive)]
    pub eta: f64,
    /// What one unit of the material's values is, as the fraction of the
    /// light's power that leaves through one pixel: the values are
    /// multiplied by it before fitting. Rd from `simulate` needs none. A
    /// capture folder's images are radiance in the renderer's or camera's
    /// units, so the maps are only as right as this calibration: for
    /// a point light of intensity I over the sample and light leaving
    /// diffusely, 1/(2 I) (docs/rendering.md).
    #[arg(long, default_value_t = 1.0, value_name = "FACTOR", value_parser = finite_positive)]
    pub scale: f64,
    #[command(flatten)]
    pub budget: Budget,
    /// Overwrite the files in OUTPUT if they exist.
    #[arg(long)]
    pub force: bool,
    /// Print the files written and the fit's summary as JSON.
    #[arg(long)]
    pub json: bool,
}
