//! Command-line definitions (clap derive) and nothing else.

use std::path::PathBuf;
use std::time::Duration;

use clap::{Args, Parser, Subcommand};

use super::help::*;
use super::values::{
    LayoutArg, MethodArg, OnBadImageArg, Quantize, ShiftArg, SolverArg, at_least_one, exr_out,
    finite, finite_nonnegative, finite_positive, html_out, kernel, lib_enum, npy_out, pair,
    pattern, png_out, png_scale, positive_size, quantize, seconds, size, sssf_out,
};

use sssfactor::capture::OnBadImage;
use sssfactor::dataset::Layout;
use sssfactor::model::Method;
use sssfactor::preprocess::ShiftMode;
use sssfactor::solve::Solver;
use sssfactor::synth::Pattern;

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
    #[command(after_help = EXIT_CODES)]
    Decode(DecodeArgs),
    /// Measure a .sssf file's error against the dataset it models.
    #[command(after_help = EXIT_CODES)]
    Eval(EvalArgs),
    /// Show what a .sssf file holds: shape, T, P, solver, sections.
    #[command(after_help = EXIT_CODES)]
    Inspect(InspectArgs),
    /// Generate a small built-in dataset, compress it, evaluate, print a
    /// table, and render it under a spot light.
    #[command(after_help = EXIT_CODES)]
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
    #[command(after_help = EXIT_CODES)]
    Compare(ImageCompareArgs),
    /// The albedo of every light point (Rd summed over its window, per
    /// channel) as an EXR image.
    #[command(after_help = EXIT_CODES)]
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
    #[command(after_help = EXIT_CODES)]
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

#[derive(Args, Debug)]
pub struct Budget {
    /// Memory the command may keep resident: row blocks plus the model being
    /// built. Accepts 512M, 2G, 1.5GiB or bytes.
    #[arg(long, default_value = "1G", value_name = "SIZE", value_parser = size)]
    pub mem_budget: u64,
}

/// How the input `.npy` lays out Rd.
#[derive(Args, Clone, Debug)]
pub struct InputLayout {
    /// offset: (H, W, KH, KW, C), the usual Rd dataset; full: the full matrix
    /// (H, W, H, W, C), cut to a --kernel window around each light on the fly.
    #[arg(long, value_parser = lib_enum::<LayoutArg, Layout>(), default_value = "offset")]
    pub layout: Layout,
    /// Window for --layout full, or cropped around each light of a capture
    /// folder: K (square) or KHxKW, odd.
    #[arg(long, value_name = "K", value_parser = kernel)]
    pub kernel: Option<(usize, usize)>,
    /// What a NaN or infinite input value does: error (stop, naming row,
    /// offset and channel) or zero (read as 0, counted in the summary).
    #[arg(long, value_enum, default_value_t = NonFinite::Error)]
    pub nonfinite: NonFinite,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum NonFinite {
    Error,
    Zero,
}

#[derive(Args, Debug)]
pub struct CompressArgs {
    /// The Rd dataset (.npy, (H, W, KH, KW, C), <f4, <f8 or <f2), or a raw
    /// capture folder (capture.json + EXR images; needs --kernel).
    pub input: PathBuf,
    #[command(flatten)]
    pub input_layout: InputLayout,
    #[command(flatten)]
    pub capture: CaptureOptions,
    /// For a capture folder: keep the converted dataset at PATH (default:
    /// OUTPUT.dataset.npy, removed when the run succeeds).
    #[arg(long, value_name = "PATH", value_parser = npy_out)]
    pub keep_dataset: Option<PathBuf>,
    /// The factored file to write (.sssf).
    #[arg(short, long, value_parser = sssf_out)]
    pub output: PathBuf,
    /// Number of Tucker terms T (the rank of the mean's factorization)
    /// [default: 15; with a --target-*, the largest T tried, default 40].
    #[arg(short = 'T', long = "terms", value_parser = at_least_one)]
    pub terms: Option<usize>,
    /// Degree P of the per-row, per-channel colour polynomials [default: 4;
    /// with a --target-*, the largest P tried, default 7].
    #[arg(short = 'P', long = "degree")]
    pub degree: Option<usize>,
    #[command(flatten)]
    pub budget: Budget,
    /// S, exit terms added to the tucker model: a rank-S factorization of
    /// its remaining error seen from the exit point, which keeps veins and
    /// material borders that the paper's coordinates blur (two passes
    /// more). 0: the paper's model. [default: 0; with an error target
    /// (--target-rmse, --target-psnr), exit terms are tried where the
    /// paper's model cannot meet it or where they give a smaller file: give
    /// 0 to keep the paper's model]
    #[arg(long, value_name = "S")]
    pub exit_terms: Option<usize>,
    /// The representation: tucker (the paper's model), peers (Peers et al.
    /// 2006: NMF of the remainder after a homogeneous profile, rank -T per
    /// channel) or nmf (plain NMF of the data, rank -T per channel).
    /// [default: tucker; with a --target-*, tucker or nmf, whichever makes
    /// the smaller file (the more accurate within --max-bytes): nmf's ranks
    /// 1, 2 and 4 are tried beside tucker; name a method to choose within
    /// it alone]
    #[arg(long, value_parser = lib_enum::<MethodArg, Method>())]
    pub method: Option<Method>,
    #[command(flatten)]
    pub nmf: NmfArgs,
    #[command(flatten)]
    pub solver: SolverArgs,
    /// How the tucker model's sections are stored. auto: quantized to
    /// integer codes and entropy-coded (format 2), with steps chosen so
    /// that quantizing adds at most 2% to the model's mean squared error
    /// (1% to its RMSE), measured; a number or percentage (0.05, 5%) sets
    /// that budget; off: f32 sections (format 1, as older files).
    /// With a --target-*, the target is met by the quantized file;
    /// --method peers and nmf quantize w and h (one more pass). [default:
    /// auto]
    #[arg(long, value_name = "off|auto|BUDGET", value_parser = quantize)]
    pub quantize: Option<Quantize>,
    #[command(flatten)]
    pub target: TargetArgs,
    /// Continue an interrupted run from its checkpoint. The input and every
    /// option that affects the result must be those of the interrupted run
    /// (--mem-budget and --threads may change); the file written is the one
    /// an uninterrupted run writes. Without a checkpoint, starts afresh.
    #[arg(long)]
    pub resume: bool,
    /// Where progress is saved [default: OUTPUT.ckpt]. Written at the end of
    /// a block of rows once --checkpoint-every has passed, and on SIGINT or
    /// SIGTERM; removed when the run succeeds.
    #[arg(long, value_name = "PATH")]
    pub checkpoint: Option<PathBuf>,
    /// Seconds between checkpoints (at most about this much work is lost
    /// to a crash), stretched if needed to 20 times a checkpoint's write
    /// time so that saving costs under 5%; 0 saves after every block.
    #[arg(long, default_value = "30", value_name = "SECONDS", value_parser = seconds)]
    pub checkpoint_every: Duration,
    /// Keep no checkpoint (Ctrl-C still stops at the end of a block).
    #[arg(long, conflicts_with_all = ["resume", "checkpoint"])]
    pub no_checkpoint: bool,
    /// Also a one-page HTML report: the summary (with a --target-*, what
    /// was chosen and why) and the file's spot render beside the data's.
    #[arg(long, value_name = "PATH", value_parser = html_out)]
    pub report: Option<PathBuf>,
    /// Overwrite OUTPUT if it exists; without --resume, also discard an
    /// earlier run's checkpoint and start over.
    #[arg(long)]
    pub force: bool,
    /// Print the summary as JSON on stdout.
    #[arg(long)]
    pub json: bool,
}

/// The loss of `--method peers`: the weight of offset d is profile(d)^a.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum PeersWeight {
    /// a = 0: the plain squared error of the remainder (Peers et al.).
    None,
    /// a = 1.
    Profile,
    /// a = 2: the data's squared error (then the same minimizers as nmf).
    Profile2,
}

/// How `peers` and `nmf` are fitted (HALS, one pass per iteration).
#[derive(Args, Debug)]
pub struct NmfArgs {
    /// peers: how the remainder's errors are weighted.
    #[arg(long, value_enum, default_value_t = PeersWeight::None)]
    pub peers_weight: PeersWeight,
    /// peers, nmf: stop when an iteration lowers the loss by less than this
    /// fraction.
    #[arg(long, default_value_t = 1e-4, value_parser = finite_nonnegative)]
    pub nmf_tolerance: f64,
    /// peers, nmf: at most this many iterations (passes over the data).
    #[arg(long, default_value_t = 200)]
    pub nmf_iterations: usize,
}

/// How the factorization is computed.
#[derive(Args, Debug)]
pub struct SolverArgs {
    /// Factorization solver. auto: krylov when its state (the aligned means,
    /// rows x K x 4 bytes, and its basis) and the model being built fit half
    /// of --mem-budget, else gram when its K x K matrices fit a quarter of it,
    /// else subspace. rank1 is the paper's method (one pass
    /// per power iteration); gram is exact in two passes; krylov is two passes
    /// and a fraction of gram's arithmetic; subspace is randomized block
    /// iteration for very wide rows.
    #[arg(long, value_parser = lib_enum::<SolverArg, Solver>(), default_value = "auto")]
    pub solver: Solver,
    /// krylov and subspace solvers: columns beyond T in the iterated block.
    #[arg(long, default_value_t = 10)]
    pub oversampling: usize,
    /// rank1 solver: a term stops when successive unit h vectors differ by at
    /// most this.
    #[arg(long, default_value_t = 1e-6, value_parser = finite_nonnegative)]
    pub tolerance: f64,
    /// rank1 solver: cap on power iterations (passes over the data) per term.
    #[arg(long, default_value_t = 300)]
    pub max_iterations: usize,
    /// Seed of the rank1 and subspace solvers' start vectors (and krylov's,
    /// for a dataset with fewer rows than its block).
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// How a row is rotated to bring its maximum first.
    #[arg(long, value_parser = lib_enum::<ShiftArg, ShiftMode>(), default_value = "2d")]
    pub shift: ShiftMode,
}

/// Let compress choose T and P (at most -T and -P) for an accuracy or a size.
#[derive(Args, Debug)]
#[group(multiple = false)]
pub struct TargetArgs {
    /// Choose the smallest file whose RMSE is at most X: among the tucker
    /// model's T up to -T and P up to -P (one pass more than a plain
    /// compress) and, unless --method names one, nmf's ranks 1, 2, 4 (a
    /// HALS fit each, one pass per iteration).
    #[arg(long, value_name = "X", value_parser = finite_positive)]
    pub target_rmse: Option<f64>,
    /// Choose the smallest file whose PSNR is at least DB.
    #[arg(long, value_name = "DB", value_parser = finite)]
    pub target_psnr: Option<f64>,
    /// Choose the most accurate model whose file is at most SIZE (e.g. 2M).
    #[arg(long, value_name = "SIZE", value_parser = size)]
    pub max_bytes: Option<u64>,
}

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

#[derive(Args, Debug)]
pub struct CompareMethodsArgs {
    /// The Rd dataset (.npy, (H, W, KH, KW, C)).
    pub input: PathBuf,
    #[command(flatten)]
    pub input_layout: InputLayout,
    /// Directory for tables.md, compare.json and the plot.
    #[arg(short, long)]
    pub output: PathBuf,
    /// Methods to compare, comma-separated; the first is the reference of
    /// the ratios.
    #[arg(
        long,
        value_delimiter = ',',
        default_value = "tucker,peers,nmf",
        value_parser = lib_enum::<MethodArg, Method>()
    )]
    pub methods: Vec<Method>,
    /// tucker: numbers of terms.
    #[arg(
        short = 'T',
        long = "terms",
        value_delimiter = ',',
        default_value = "1,2,4,8,15,25",
        value_parser = at_least_one
    )]
    pub terms: Vec<usize>,
    /// tucker: polynomial degrees.
    #[arg(
        short = 'P',
        long = "degree",
        value_delimiter = ',',
        default_value = "1,2,4"
    )]
    pub degrees: Vec<usize>,
    /// peers, nmf: ranks per channel.
    #[arg(long, value_delimiter = ',', default_value = "1,2,4,8,16")]
    pub ranks: Vec<usize>,
    /// With tucker among the methods, also each (T, P) quantized within
    /// this budget, as compress writes it by default: the method
    /// "tucker-quantized". off: f32 tucker files only.
    #[arg(long, value_name = "off|auto|BUDGET", value_parser = quantize, default_value = "auto")]
    pub quantize: Quantize,
    /// File sizes for the matched-size table (e.g. 100K,1M) [default: six
    /// spread over the range every method covers].
    #[arg(long, value_delimiter = ',', value_parser = positive_size)]
    pub sizes: Vec<u64>,
    #[command(flatten)]
    pub nmf: NmfArgs,
    #[command(flatten)]
    pub budget: Budget,
    /// Timings are medians of this many runs.
    #[arg(long, default_value_t = 3)]
    pub repeats: usize,
    /// Overwrite the files in DIR.
    #[arg(long)]
    pub force: bool,
    /// Print the points and tables as JSON on stdout.
    #[arg(long)]
    pub json: bool,
}

#[derive(Args, Debug)]
pub struct SweepArgs {
    /// The Rd dataset (.npy, (H, W, KH, KW, C)).
    pub input: PathBuf,
    #[command(flatten)]
    pub input_layout: InputLayout,
    /// Numbers of terms to try, comma-separated.
    #[arg(
        short = 'T',
        long = "terms",
        value_delimiter = ',',
        default_value = "1,2,4,8,15,25,40",
        value_parser = at_least_one
    )]
    pub terms: Vec<usize>,
    /// Polynomial degrees to try, comma-separated. P = 0 may be asked for,
    /// but the default leaves it out: it scales each channel of the row's
    /// peak by a constant, whatever T, so its RMSE is the same for every T.
    #[arg(
        short = 'P',
        long = "degree",
        value_delimiter = ',',
        default_value = "1,2,4,7"
    )]
    pub degrees: Vec<usize>,
    /// Directory for sweep.csv, sweep.json and the plots (created if absent).
    #[arg(short, long)]
    pub output: PathBuf,
    /// Also write every candidate's model as DIR/models/T<T>_P<P>.sssf
    /// (and each quantized one as T<T>_P<P>.quantized.sssf).
    #[arg(long)]
    pub keep_models: bool,
    /// Also quantize each candidate on the f32 front of RMSE against bytes
    /// (one fitting pass each, which measures it) within this budget, as
    /// compress does: quantized_points in sweep.json, sweep_quantized.csv,
    /// and their front in pareto_bytes. off: f32 candidates only.
    #[arg(long, value_name = "off|auto|BUDGET", value_parser = quantize, default_value = "auto")]
    pub quantize: Quantize,
    #[command(flatten)]
    pub budget: Budget,
    #[command(flatten)]
    pub solver: SolverArgs,
    /// Overwrite the sweep's files in DIR if they exist.
    #[arg(long)]
    pub force: bool,
    /// Print the sweep (points, passes, seconds, timing) as JSON on stdout.
    #[arg(long)]
    pub json: bool,
}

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

/// How a capture folder is read.
#[derive(Args, Debug)]
pub struct CaptureOptions {
    /// What an image that is missing, unreadable, of the wrong size, lacking
    /// a channel or holding NaN/inf does: error (stop, naming the file) or
    /// zero (record that light as a zero row and list it in bad_images).
    #[arg(long, value_parser = lib_enum::<OnBadImageArg, OnBadImage>(), default_value = "error")]
    pub on_bad_image: OnBadImage,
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
    /// The factored file.
    pub model: PathBuf,
    #[arg(long)]
    pub json: bool,
}

#[derive(Args, Debug)]
pub struct DemoArgs {
    /// Directory for the demo's dataset and factored files.
    #[arg(short, long, default_value = "sssfactor-demo")]
    pub output: PathBuf,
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
