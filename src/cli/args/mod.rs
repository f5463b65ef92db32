//! Command-line definitions (clap derive) and nothing else: the program
//! and its subcommands here, each command's arguments in a file of its
//! family (`compress.rs`, `data.rs`, `render.rs`, `study.rs`), the option
//! groups they share in `common.rs`.

mod common;
mod compress;
mod data;
mod render;
mod study;

pub use common::*;
pub use compress::*;
pub use data::*;
pub use render::*;
pub use study::*;

use clap::{Parser, Subcommand};

use super::help::*;
use super::values::at_least_one;

/// The exit status of a compression stopped by SIGINT or SIGTERM after
/// saving its checkpoint (EX_TEMPFAIL: run it again with --resume).
pub const EXIT_INTERRUPTED: i32 = 75;

/// Compress measured heterogeneous subsurface scattering (Rd datasets) into
/// compact factored files, and measure what that costs.
///
/// Typical use:
///   sssfactor compress marble.npy -o marble.sssf -T 15 -P 4
///   sssfactor eval marble.sssf --against marble.npy
///   sssfactor inspect marble.sssf
///   sssfactor decode marble.sssf -o marble-decoded.npy
///   sssfactor sweep marble.npy -o sweep/          (which T and P? CSV, JSON, plots)
///   sssfactor compare-methods marble.npy -o cmp/  (against Peers et al. 2006 and NMF)
///   sssfactor render --example > spot.toml
///   sssfactor render spot.toml --material marble.sssf -o m.exr --png m.png
///
/// Datasets are .npy files of shape (H, W, KH, KW, C): Rd from light point
/// (iy, ix) to offset (dy, dx) in a KH x KW window, channel c. They are
/// streamed under --mem-budget, so they may be far larger than memory.
#[derive(Parser, Debug)]
#[command(name = "sssfactor", version, after_help = EXIT_CODES, verbatim_doc_comment)]
pub struct Cli {
    #[command(subcommand)]
    pub command: Command,
    /// Worker threads (default: all cores; at most 4 per core). Results do
    /// not depend on it.
    #[arg(long, global = true, value_name = "N", value_parser = at_least_one)]
    pub threads: Option<usize>,
    /// No progress bars.
    #[arg(long, short, global = true)]
    pub quiet: bool,
}

#[derive(Subcommand, Debug)]
pub enum Command {
    /// Factor an Rd dataset into a .sssf file (the paper's Tucker model).
    #[command(after_help = COMPRESS_EXAMPLES)]
    Compress(CompressArgs),
    /// Convert a raw capture folder (capture.json + one EXR per light) into an
    /// Rd dataset (.npy).
    #[command(after_help = CONVERT_EXAMPLES)]
    Convert(ConvertArgs),
    /// Reconstruct the full Rd dataset (.npy) from a .sssf file.
    #[command(after_help = EXIT_STATUS)]
    Decode(DecodeArgs),
    /// Measure a .sssf file's error against the dataset it models.
    #[command(after_help = EXIT_STATUS)]
    Eval(EvalArgs),
    /// Show what a .sssf file holds: shape, T, P, solver, sections.
    #[command(after_help = EXIT_STATUS)]
    Inspect(InspectArgs),
    /// Generate a small built-in dataset, compress it, evaluate, print a
    /// table, and render it under a spot light.
    #[command(after_help = EXIT_STATUS)]
    Demo(DemoArgs),
    /// Accuracy, size and time for many (T, P) at once: CSV, JSON and plots.
    #[command(after_help = SWEEP_EXAMPLES)]
    Sweep(SweepArgs),
    /// Compare representations (tucker, peers, nmf) on one dataset: sizes,
    /// RMSE, compression, decode and albedo times; the paper's two tables.
    #[command(after_help = COMPARE_EXAMPLES)]
    CompareMethods(CompareMethodsArgs),
    /// Render a material (a .sssf file of any method, or an Rd .npy) under
    /// the lights of a scene: linear EXR, optional tone-mapped PNG.
    #[command(after_help = RENDER_EXAMPLES)]
    Render(RenderArgs),
    /// Compare two renders (EXR): RMSE, PSNR, mean and max error, and a
    /// false-colour difference image.
    #[command(after_help = EXIT_STATUS)]
    Compare(ImageCompareArgs),
    /// The albedo of every light point (Rd summed over its window, per
    /// channel) as an EXR image.
    #[command(after_help = EXIT_STATUS)]
    Albedo(AlbedoArgs),
    /// Fit a standard diffusion profile to every point and write its
    /// parameters as maps, with scenes for pbrt-v4, Mitsuba 3 and Blender.
    #[command(after_help = EXPORT_EXAMPLES)]
    Export(ExportArgs),
    /// Simulate a heterogeneous translucent sample (a TOML scene or a preset)
    /// as an Rd dataset with known truth.
    #[command(after_help = SIMULATE_EXAMPLES)]
    Simulate(SimulateArgs),
    /// Write a procedural two-material dataset of any size (for benchmarks).
    #[command(after_help = EXIT_STATUS)]
    Generate(GenerateArgs),
}

impl Command {
    /// The command's --mem-budget, if it has one.
    pub fn mem_budget(&self) -> Option<u64> {
        let b = match self {
            Command::Compress(a) => &a.budget,
            Command::CompareMethods(a) => &a.budget,
            Command::Sweep(a) => &a.budget,
            Command::Convert(a) => &a.budget,
            Command::Decode(a) => &a.budget,
            Command::Eval(a) => &a.budget,
            Command::Simulate(a) => &a.budget,
            Command::Generate(a) => &a.budget,
            Command::Render(a) => &a.budget,
            Command::Albedo(a) => &a.budget,
            Command::Export(a) => &a.budget,
            Command::Demo(_) | Command::Inspect(_) | Command::Compare(_) => return None,
        };
        Some(b.mem_budget)
    }
}
