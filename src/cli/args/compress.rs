//! `compress`: its inputs, the model, the run (checkpoints, resume) and
//! the target modes.

use std::path::PathBuf;
use std::time::Duration;

use clap::Args;

use crate::cli::values::{
    MethodArg, Quantize, at_least_one, finite, finite_positive, html_out, lib_enum, npy_out,
    quantize, seconds, size, sssf_out, sweep_rows,
};

use sssfactor::model::Method;
use sssfactor::pipeline::sweep::SampleRows;

use super::common::*;

#[derive(Args, Debug)]
pub struct CompressArgs {
    /// The Rd dataset (.npy, (H, W, KH, KW, C), <f4, <f8 or <f2), or a raw
    /// capture folder (capture.json + EXR images; needs --kernel).
    pub input: PathBuf,
    /// The factored file to write (.sssf).
    #[arg(short, long, value_parser = sssf_out)]
    pub output: PathBuf,
    /// Number of Tucker terms T (the rank of the mean's factorization)
    /// [default: 15; with a --target-*, the largest T tried, default 40].
    #[arg(short = 'T', long = "terms", value_parser = at_least_one)]
    pub terms: Option<usize>,
    /// Degree P of the per-row, per-channel colour polynomials [default: 2;
    /// with a --target-*, the largest P tried, default 7].
    #[arg(short = 'P', long = "degree")]
    pub degree: Option<usize>,
    /// S, exit terms added to the tucker model: a rank-S factorization of
    /// its remaining error seen from the exit point, which keeps veins and
    /// material borders that the paper's coordinates blur (one pass more:
    /// the fitting pass projects onto them, a last pass measures them). 0:
    /// the paper's model. [default: 8 (with -T 15 -P 2: on the
    /// size-error front of the files this tool makes, and veins kept; 0 for
    /// --method peers and nmf); with a --target-*, exit terms are tried where
    /// the paper's model cannot meet it or where they give a smaller (within
    /// --max-bytes, a more accurate) file: give 0 to keep the paper's model]
    #[arg(long, value_name = "S")]
    pub exit_terms: Option<usize>,
    /// A point-wise bound: every decoded value within EPS of the data
    /// (|decoded - data| <= EPS, in the data's units), checked value by
    /// value. What the model leaves beyond EPS is stored in a correction
    /// layer (one pass more; blocks of rows coded apart, so random access
    /// decodes one block). Without -T, -P or --exit-terms models of T 2,
    /// P 1 and T 1, P 0 are also tried beneath and the smallest file kept,
    /// judged on large files from one block in eight of each layer (on
    /// smooth data the layer predicts values from their neighbours, and a
    /// large model buys little). E.g. 1e-3 of a dataset whose values reach
    /// 0.2.
    #[arg(long, value_name = "EPS", value_parser = finite_positive)]
    pub max_abs_error: Option<f64>,
    /// With --target-rmse, --target-psnr or --max-bytes: keep to the
    /// factored model alone (a renderer reading the model's terms gets what
    /// the file's error says). Without it the target may be met by a
    /// correction layer over a small model, where that file is smaller or
    /// no model reaches the target, or (--max-bytes) where it is more
    /// accurate within the size (docs/guarantees.md).
    #[arg(long)]
    pub no_correction: bool,
    /// The representation: tucker (the paper's model), peers (Peers et al.
    /// 2006: NMF of the remainder after a homogeneous profile, rank -T per
    /// channel) or nmf (plain NMF of the data, rank -T per channel).
    /// [default: tucker; with a --target-*, tucker or nmf, whichever makes
    /// the smaller file (the more accurate within --max-bytes): nmf's ranks
    /// 1, 2 and 4 are tried beside tucker; name a method to choose within
    /// it alone]
    #[arg(long, value_parser = lib_enum::<MethodArg, Method>())]
    pub method: Option<Method>,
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
    pub budget: Budget,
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
    #[command(flatten, next_help_heading = "Choosing T, P and S for a target")]
    pub target: TargetArgs,
    /// The scene --target-render-psnr renders: a scene file (TOML, as
    /// `render` takes) or a built-in, `spot` or `uniform`.
    #[arg(
        help_heading = "Choosing T, P and S for a target",
        long,
        value_name = "SCENE",
        requires = "target_render_psnr"
    )]
    pub scene: Option<PathBuf>,
    /// The rows a --target-* run measures every (T, P) on before it fits
    /// its choice exactly: `auto` (about 8192 rows drawn evenly, on
    /// datasets of 32768 rows or more; every row on smaller ones), `all`,
    /// or N (one row drawn from every N). Quantized files and RMSE, PSNR
    /// and size targets only: an f32 file or a render target measures
    /// every row.
    #[arg(
        help_heading = "Choosing T, P and S for a target",
        long,
        value_name = "ROWS",
        default_value = "auto",
        value_parser = sweep_rows
    )]
    pub sweep_rows: SampleRows,
    #[command(flatten, next_help_heading = "Input")]
    pub input_layout: InputLayout,
    #[command(flatten, next_help_heading = "Input")]
    pub capture: CaptureOptions,
    /// For a capture folder: keep the converted dataset at PATH (default:
    /// OUTPUT.dataset.npy, removed when the run succeeds).
    #[arg(help_heading = "Input", long, value_name = "PATH", value_parser = npy_out)]
    pub keep_dataset: Option<PathBuf>,
    /// Continue an interrupted run from its checkpoint. The input and every
    /// option that affects the result must be those of the interrupted run
    /// (--mem-budget and --threads may change); the file written is the one
    /// an uninterrupted run writes. Without a checkpoint, starts afresh.
    #[arg(help_heading = "Checkpoints", long)]
    pub resume: bool,
    /// Where progress is saved [default: OUTPUT.ckpt]. Written at the end of
    /// a block of rows once --checkpoint-every has passed, and on SIGINT or
    /// SIGTERM; removed when the run succeeds. A --target-* run writes it
    /// after every file it fits (its finished fits, read back on resume).
    #[arg(help_heading = "Checkpoints", long, value_name = "PATH")]
    pub checkpoint: Option<PathBuf>,
    /// Seconds between checkpoints (at most about this much work is lost
    /// to a crash), stretched if needed to 20 times a checkpoint's write
    /// time so that saving costs under 5%; 0 saves after every block.
    #[arg(help_heading = "Checkpoints", long, default_value = "30", value_name = "SECONDS", value_parser = seconds)]
    pub checkpoint_every: Duration,
    /// Keep no checkpoint (Ctrl-C still stops at the end of a block).
    #[arg(help_heading = "Checkpoints", long, conflicts_with_all = ["resume", "checkpoint"])]
    pub no_checkpoint: bool,
    #[command(flatten, next_help_heading = "Solver")]
    pub solver: SolverArgs,
    #[command(flatten, next_help_heading = "Baselines (--method peers, nmf)")]
    pub nmf: NmfArgs,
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
    /// Choose the smallest file whose render under --scene (default: the
    /// built-in spot, `render --example`) has a PSNR of at least DB against
    /// the same render of the data, as `eval --render` measures it: renders
    /// show the veins and edges that an RMSE averages away.
    #[arg(long, value_name = "DB", value_parser = finite)]
    pub target_render_psnr: Option<f64>,
}

impl TargetArgs {
    /// Whether a `--target-*` (or `--max-bytes`) is given.
    pub fn is_set(&self) -> bool {
        self.target_rmse.is_some()
            || self.target_psnr.is_some()
            || self.max_bytes.is_some()
            || self.target_render_psnr.is_some()
    }
}
