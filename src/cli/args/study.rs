//! `sweep` and `compare-methods`: what accuracy costs, over many models.

use std::path::PathBuf;

use clap::Args;

use crate::cli::values::{MethodArg, Quantize, at_least_one, lib_enum, positive_size, quantize};

use sssfactor::model::Method;

use super::common::*;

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
    /// this budget, as `compress -T T -P P --exit-terms 0` writes it: the
    /// method "tucker-quantized". off: f32 tucker files only.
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
    /// Overwrite the sweep's files in DIR if they exist; without --resume,
    /// also discard an interrupted sweep's checkpoint (DIR/sweep.ckpt).
    #[arg(long)]
    pub force: bool,
    /// Continue an interrupted sweep (Ctrl-C or SIGTERM saved DIR/sweep.ckpt
    /// and exited 75): its quantized files are read back, not fitted again;
    /// the input and the options must be the interrupted run's. Without a
    /// checkpoint, starts afresh.
    #[arg(long)]
    pub resume: bool,
    /// Print the sweep (points, passes, seconds, timing) as JSON on stdout.
    #[arg(long)]
    pub json: bool,
}
