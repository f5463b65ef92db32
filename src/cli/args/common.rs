//! The option groups several commands share: the memory budget, how an
//! input is laid out, the solver's and the baselines' options, capture
//! folders' bad images.

use clap::Args;

use crate::cli::values::{
    LayoutArg, OnBadImageArg, ShiftArg, SolverArg, finite_nonnegative, kernel, lib_enum, size,
};

use sssfactor::capture::OnBadImage;
use sssfactor::dataset::Layout;
use sssfactor::preprocess::ShiftMode;
use sssfactor::solve::Solver;

#[derive(Args, Debug)]
pub struct Budget {
    /// Memory the command may keep resident: the blocks of rows it streams
    /// and what it builds (a model, an image, a dataset's rows). Accepts
    /// 512M, 2G, 1.5GiB or bytes.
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

/// How a capture folder is read.
#[derive(Args, Debug)]
pub struct CaptureOptions {
    /// What an image that is missing, unreadable, of the wrong size, lacking
    /// a channel or holding NaN/inf does: error (stop, naming the file) or
    /// zero (record that light as a zero row and list it in bad_images).
    #[arg(long, value_parser = lib_enum::<OnBadImageArg, OnBadImage>(), default_value = "error")]
    pub on_bad_image: OnBadImage,
}
