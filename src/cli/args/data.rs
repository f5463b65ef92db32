//! The data and model commands: `convert`, `decode`, `eval`, `inspect`,
//! `demo`, `simulate`, `generate`.

use std::path::PathBuf;

use clap::Args;

use crate::cli::values::{kernel, npy_out, pair, pattern};

use sssfactor::synth::Pattern;

use super::common::*;

#[derive(Args, Debug)]
pub struct ConvertArgs {
    /// The capture folder: capture.json and the images it lists.
    pub input: PathBuf,
    /// The Rd dataset to write, (lights H, lights W, KH, KW, channels).
    #[arg(short, long, value_parser = npy_out)]
    pub output: PathBuf,
    /// Window cropped around each light: K (square) or KHxKW, odd.
    #[arg(long, value_name = "K", value_parser = kernel)]
    pub kernel: (usize, usize),
    #[command(flatten)]
    pub capture: CaptureOptions,
    #[command(flatten)]
    pub budget: Budget,
    /// Overwrite OUTPUT if it exists.
    #[arg(long)]
    pub force: bool,
    /// Print the summary (images, images_per_second, mb_per_second,
    /// bad_images, ...) as JSON on stdout.
    #[arg(long)]
    pub json: bool,
}

#[derive(Args, Debug)]
pub struct DecodeArgs {
    /// The factored file.
    pub model: PathBuf,
    /// The .npy dataset to write (same shape as the original, float32).
    #[arg(short, long, value_parser = npy_out)]
    pub output: PathBuf,
    #[command(flatten)]
    pub budget: Budget,
    /// Overwrite OUTPUT if it exists.
    #[arg(long)]
    pub force: bool,
    /// Print output, shape, bytes and seconds as JSON on stdout.
    #[arg(long)]
    pub json: bool,
}

#[derive(Args, Debug)]
pub struct EvalArgs {
    /// The factored file.
    pub model: PathBuf,
    /// The dataset it was made from.
    #[arg(long)]
    pub against: PathBuf,
    #[command(flatten)]
    pub input_layout: InputLayout,
    #[command(flatten)]
    pub budget: Budget,
    /// Measure the render error under this scene: a scene file (TOML, as
    /// `render` takes) or a built-in, `spot` or `uniform`. Repeatable.
    /// Without it, eval measures both built-ins.
    #[arg(long, value_name = "SCENE", conflicts_with = "no_render")]
    pub render: Vec<PathBuf>,
    /// Dataset figures only: no render error.
    #[arg(long)]
    pub no_render: bool,
    /// Print rmse, psnr, relative_rmse, max_abs_err, compression_ratio,
    /// original_bytes, factored_bytes, renders (per scene: scene, rmse,
    /// psnr, peak, mean_abs_err, max_abs_err, lit_points, seconds) as JSON.
    #[arg(long)]
    pub json: bool,
}

#[derive(Args, Debug)]
pub struct InspectArgs {
    /// The factored file (or a checkpoint: its stage and identity).
    pub model: PathBuf,
    /// Print the header (format, method, T, P, shape, solver, fit,
    /// quantization, exit_terms, ...) and each section's stored and raw
    /// bytes as JSON on stdout.
    #[arg(long)]
    pub json: bool,
}

#[derive(Args, Debug)]
pub struct DemoArgs {
    /// Directory for the demo's dataset and factored files.
    #[arg(short, long, default_value = "sssfactor-demo")]
    pub output: PathBuf,
    /// Replace the files of an earlier demo in the directory (nothing else
    /// there is touched).
    #[arg(long)]
    pub force: bool,
}

#[derive(Args, Debug)]
pub struct SimulateArgs {
    /// A scene file (TOML) or a preset name (see --list).
    #[arg(required_unless_present_any = ["list", "print"])]
    pub scene: Option<String>,
    /// What to write: an Rd dataset (OUT.npy) or, for any other name, a raw
    /// capture folder (capture.json + one float EXR per light).
    #[arg(short, long, required_unless_present_any = ["list", "print"])]
    pub output: Option<PathBuf>,
    /// List the presets.
    #[arg(long)]
    pub list: bool,
    /// Print a preset's TOML, as a start for a scene of one's own.
    #[arg(long, value_name = "PRESET")]
    pub print: Option<String>,
    /// Override the light grid: HxW (or N for square).
    #[arg(long, value_parser = pair)]
    pub grid: Option<(usize, usize)>,
    /// Override the window: K (square) or KHxKW, odd.
    #[arg(long, value_parser = kernel)]
    pub kernel: Option<(usize, usize)>,
    /// Override every seed of the scene (noise, veins, marble).
    #[arg(long)]
    pub seed: Option<u64>,
    #[command(flatten)]
    pub budget: Budget,
    /// Overwrite OUTPUT if it exists.
    #[arg(long)]
    pub force: bool,
    /// Print the summary (shape, effects_applied, effect_seconds, entries,
    /// entries_per_second, ...) as JSON.
    #[arg(long)]
    pub json: bool,
}

#[derive(Args, Debug)]
pub struct GenerateArgs {
    /// The .npy dataset to write.
    #[arg(short, long, value_parser = npy_out)]
    pub output: PathBuf,
    /// Light grid, H x W (e.g. 256x256, or 256 for square).
    #[arg(long, default_value = "64x64", value_parser = pair)]
    pub grid: (usize, usize),
    /// Kernel size, KH x KW (odd), or one number for square.
    #[arg(long, default_value = "21", value_parser = kernel)]
    pub kernel: (usize, usize),
    /// Channels (3 for RGB).
    #[arg(long, default_value_t = 3)]
    pub channels: usize,
    /// Material layout: uniform, chessboard<N> (e.g. chessboard8), veins.
    #[arg(long, default_value = "chessboard4", value_parser = pattern)]
    pub layout: Pattern,
    #[command(flatten)]
    pub budget: Budget,
    /// Overwrite OUTPUT if it exists.
    #[arg(long)]
    pub force: bool,
}
