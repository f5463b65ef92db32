//! The target search: the smallest file meeting an error (RMSE or PSNR), or
//! the most accurate file within a size, chosen among every method's files
//! and measured exactly, so that `compress --target-*`, `sweep` and a
//! library user share one policy.
//!
//! Its stages, each in its own file:
//!
//! 1. **sweep** every tucker (T, P) in one pass after the solver's
//!    ([`super::sweep`]), each candidate's error from its residuals;
//! 2. **choose** among the candidates, encoding only those that can win
//!    ([`choose`]);
//! 3. **quantize** the choice, one fitting pass that measures its error,
//!    and try the next candidate where rounding put it past the target
//!    ([`tucker`]);
//! 4. **exit terms**: near the choice, fewer Tucker terms with exit terms,
//!    where they make a smaller file meeting the target or a more accurate
//!    one within the size ([`exit`]);
//! 5. **baselines**: a bisection over plain NMF's (or peers') ranks, each a
//!    fit ([`baseline`]);
//! 6. the better of the tucker and the baseline file ([`search`], here).
//!
//! Every file it returns keeps the quantization budget it was asked for,
//! measured on the data (docs/guarantees.md).

mod baseline;
mod choose;
mod exit;
mod tucker;

use std::fmt;
use std::path::Path;

use serde::Serialize;

use super::CompressOptions;
use super::nmf_fit::{Baseline, NmfOptions};
use crate::dataset::RowSource;
use crate::error::{Error, Result};
use crate::model::{AnyModel, Method, NmfModel, Representation};
use crate::progress::Progress;

pub use baseline::RankTried;
pub use choose::{Choice, choose};
pub use exit::TARGET_EXIT_TERMS;

/// What a target search asks for.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Target {
    /// RMSE at most this.
    Rmse(f64),
    /// PSNR (dB) at least this.
    Psnr(f64),
    /// File at most this many bytes.
    MaxBytes(u64),
}

impl Target {
    /// The command-line option it comes from.
    pub fn option(self) -> &'static str {
        match self {
            Target::Rmse(_) => "--target-rmse",
            Target::Psnr(_) => "--target-psnr",
            Target::MaxBytes(_) => "--max-bytes",
        }
    }

    /// An error target (RMSE or PSNR), not a size.
    pub fn is_error(self) -> bool {
        !matches!(self, Target::MaxBytes(_))
    }
}

/// The tucker terms a search tries unless told otherwise: a superset of
/// `sweep`'s default grid (so a target that a default sweep shows
/// reachable is reached, at no more bytes), dense where a term matters
/// most.
pub const TARGET_TERMS: [usize; 16] = [1, 2, 3, 4, 5, 6, 7, 8, 10, 12, 15, 20, 25, 30, 35, 40];
/// The largest T a search tries unless told otherwise.
pub const TARGET_MAX_TERMS: usize = 40;
/// The largest P a search tries unless told otherwise (every P up to it).
pub const TARGET_MAX_DEGREE: usize = 7;

/// Plain NMF's ranks a search tries: where its few codes per light point
/// can make the smallest file (docs/results.md: ranks 1-4 beat the
/// quantized tucker file on the presets at their RMSE, from rank 8 up
/// tucker is as small or smaller), or, for a baseline alone, up to the
/// largest rank asked for.
pub const BASELINE_RANKS: [usize; 5] = [1, 2, 4, 8, 16];
/// The largest of [`BASELINE_RANKS`] tried beside tucker.
pub const RANKS_BESIDE_TUCKER: usize = 4;

/// What a search chooses among: the tucker model (with its exit terms),
/// and a baseline's ranks up to a largest.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Methods {
    pub tucker: bool,
    pub baseline: Option<(Baseline, usize)>,
}

impl Methods {
    /// No method named: tucker and nmf's low ranks; a method named: that
    /// method alone (a baseline's ranks up to `most`, default the largest
    /// of [`BASELINE_RANKS`]).
    pub fn of(method: Option<Method>, most: Option<usize>) -> Self {
        let most = most.unwrap_or(BASELINE_RANKS[BASELINE_RANKS.len() - 1]);
        let alone = |b| Some((b, most));
        match method {
            None => Methods {
                tucker: true,
                baseline: Some((Baseline::Nmf, most.min(RANKS_BESIDE_TUCKER))),
            },
            Some(Method::Tucker) => Methods {
                tucker: true,
                baseline: None,
            },
            Some(Method::Nmf) => Methods {
                tucker: false,
                baseline: alone(Baseline::Nmf),
            },
            Some(Method::Peers) => Methods {
                tucker: false,
                baseline: alone(Baseline::Peers),
            },
        }
    }

    /// The methods' names, as `methods_tried` lists them.
    pub fn names(&self) -> Vec<&'static str> {
        let mut names = Vec::new();
        if self.tucker {
            names.push("tucker");
        }
        if let Some((b, _)) = self.baseline {
            names.push(b.name());
        }
        names
    }
}

/// A search's options.
#[derive(Clone, Debug)]
pub struct TargetOptions {
    pub target: Target,
    /// The tucker model's options: `terms` and `degree` are the largest T
    /// and P tried, `quantize` the files' budget (None: f32 files);
    /// `exit_terms` is not read (see `exit_terms`).
    pub compress: CompressOptions,
    /// The T the sweep tries (every one at most `compress.terms`).
    pub terms: Vec<usize>,
    pub methods: Methods,
    /// A baseline fit's options (its method and rank are the search's).
    pub nmf: NmfOptions,
    /// Whether the search may add exit terms to the tucker model.
    pub exit_terms: bool,
}

impl TargetOptions {
    /// The search a command line asks for: `terms` and `degree` the largest
    /// T and P tried (default [`TARGET_MAX_TERMS`], every T of
    /// [`TARGET_TERMS`], and [`TARGET_MAX_DEGREE`]; with `terms`, every T
    /// up to it), among the methods [`Methods::of`] names.
    pub fn new(
        target: Target,
        method: Option<Method>,
        (terms, degree): (Option<usize>, Option<usize>),
        compress: CompressOptions,
        nmf: NmfOptions,
    ) -> Self {
        TargetOptions {
            target,
            compress: CompressOptions {
                terms: terms.unwrap_or(TARGET_MAX_TERMS),
                degree: degree.unwrap_or(TARGET_MAX_DEGREE),
                ..compress
            },
            terms: match terms {
                Some(t) => (1..=t).collect(),
                None => TARGET_TERMS.to_vec(),
            },
            methods: Methods::of(method, terms),
            nmf,
            exit_terms: true,
        }
    }
}

/// What a search cost and tried.
#[derive(Clone, Debug, Default)]
pub struct SearchStats {
    /// Passes over the data and bytes read, in all.
    pub passes: usize,
    pub bytes_read: u64,
    /// The tucker sweep's solver and pass seconds.
    pub solver_seconds: f64,
    pub sweep_seconds: f64,
    /// Tucker candidates swept, encoded for their size, measured exactly.
    pub candidates: usize,
    pub encoded: usize,
    pub measured: usize,
    /// Files with exit terms fitted.
    pub exit_fits: usize,
    /// The baseline's ranks fitted, with their RMSE and bytes.
    pub ranks_tried: Vec<RankTried>,
}

/// Why a search chose the method it did.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Why {
    /// Only one method was tried.
    Alone,
    /// The baseline's file (of this method and rank) beat tucker's.
    BaselineBetter {
        method: Method,
        rank: usize,
        size_target: bool,
    },
    /// Tucker's file beat the baseline's ranks.
    TuckerBetter { baseline: Baseline },
    /// No tucker file met the target; the baseline's did.
    NoTucker { size_target: bool },
}

impl fmt::Display for Why {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match *self {
            Why::Alone => Ok(()),
            Why::BaselineBetter {
                method,
                rank,
                size_target,
            } => write!(
                f,
                "{} rank {rank} makes {} than the best tucker one",
                method.name(),
                if size_target {
                    "a more accurate file within the size"
                } else {
                    "a smaller file meeting the target"
                }
            ),
            Why::TuckerBetter { baseline } => write!(
                f,
                "the best tucker file beats {}'s ranks tried",
                baseline.name()
            ),
            Why::NoTucker { size_target: true } => f.write_str("no tucker file fits in the size"),
            Why::NoTucker { size_target: false } => f.write_str("no tucker file meets the target"),
        }
    }
}

/// A search's choice: its model (not yet written), why, and what it cost.
pub struct Found {
    pub model: AnyModel,
    pub why: Why,
    pub stats: SearchStats,
}

/// Searches `data` for the file `opts` asks for. Candidates' coefficients
/// spill into `spill`, a folder the caller owns (beside the output: on the
/// same disk). An error target no method meets is an [`Error::Option`]
/// naming what each reached.
pub fn search(
    data: &dyn RowSource,
    opts: &TargetOptions,
    spill: &Path,
    progress: &dyn Progress,
) -> Result<Found> {
    let goal = opts.target;
    let quantize = opts.compress.quantize;
    let tucker = if opts.methods.tucker {
        match tucker::choice(data, opts, spill, progress) {
            Ok(run) => Some(Ok(run)),
            // no tucker file meets the target: a baseline may
            Err(e @ Error::Option { .. }) if opts.methods.baseline.is_some() => Some(Err(e)),
            Err(e) => return Err(e),
        }
    } else {
        None
    };
    let tucker_bytes = match &tucker {
        Some(Ok(run)) => Some(size_of(spill, &run.model)?),
        _ => None,
    };
    let baseline = match opts.methods.baseline {
        Some((method, most)) => {
            let ranks: Vec<usize> = BASELINE_RANKS
                .iter()
                .copied()
                .filter(|&k| k <= most)
                .collect();
            let search = baseline::Search {
                method,
                ranks,
                quantize,
                // an error target's tucker file: no larger baseline file can win
                beat: tucker_bytes.filter(|_| goal.is_error()),
            };
            Some(baseline::choice(
                data, goal, &opts.nmf, &search, spill, progress,
            )?)
        }
        None => None,
    };
    // the better of the two: for an error target the smaller file, for a
    // size the lower error
    let better = |b: &baseline::Run, t: &crate::model::Model| {
        let rmse = |m: Option<&NmfModel>| m.map_or(f64::INFINITY, |m| m.header.fit.rmse);
        let (br, tr) = (rmse(b.model.as_ref()), t.header.fit.rmse);
        if goal.is_error() {
            let tb = tucker_bytes.expect("a tucker file");
            b.bytes < tb || (b.bytes == tb && br < tr)
        } else {
            br < tr
        }
    };
    let size_target = !goal.is_error();
    let mut stats = SearchStats::default();
    let (mut model, why): (AnyModel, Why) = match (tucker, baseline) {
        (Some(Ok(run)), Some(b @ baseline::Run { model: Some(_), .. }))
            if better(&b, &run.model) =>
        {
            let m = b.model.expect("matched");
            let why = Why::BaselineBetter {
                method: m.header.method,
                rank: m.header.terms,
                size_target,
            };
            stats.add_tucker(&run.stats);
            stats.add_baseline(b.passes, b.bytes_read, b.tried);
            (m.into(), why)
        }
        (Some(Ok(run)), baseline) => {
            let why = match baseline {
                Some(b) => {
                    let why = Why::TuckerBetter { baseline: b.method };
                    stats.add_baseline(b.passes, b.bytes_read, b.tried);
                    why
                }
                None => Why::Alone,
            };
            stats.add_tucker(&run.stats);
            (run.model.into(), why)
        }
        (
            tucker,
            Some(baseline::Run {
                model: Some(m),
                passes,
                bytes_read,
                tried,
                ..
            }),
        ) => {
            let why = match tucker {
                Some(_) => Why::NoTucker { size_target },
                None => Why::Alone,
            };
            stats.add_baseline(passes, bytes_read, tried);
            (m.into(), why)
        }
        (Some(Err(e)), Some(b)) => return Err(baseline::unmet(e, goal, &b)),
        (None, Some(b)) => return Err(baseline::unmet(baseline::unmet_alone(goal), goal, &b)),
        (Some(Err(e)), None) => return Err(e),
        (None, None) => unreachable!("a target search chooses among some method"),
    };
    model.header_mut().passes = stats.passes;
    Ok(Found { model, why, stats })
}

impl SearchStats {
    fn add_tucker(&mut self, t: &SearchStats) {
        self.passes += t.passes;
        self.bytes_read += t.bytes_read;
        self.solver_seconds = t.solver_seconds;
        self.sweep_seconds = t.sweep_seconds;
        self.candidates = t.candidates;
        self.encoded = t.encoded;
        self.measured = t.measured;
        self.exit_fits = t.exit_fits;
    }

    fn add_baseline(&mut self, passes: usize, bytes_read: u64, tried: Vec<RankTried>) {
        self.passes += passes;
        self.bytes_read += bytes_read;
        self.ranks_tried = tried;
    }
}

/// The bytes `model`'s file takes (errors name the spill folder: the
/// search writes nothing else).
fn size_of<M: Representation>(spill: &Path, model: &M) -> Result<u64> {
    model.encoded_len().map_err(|e| Error::io(spill, e))
}

/// Whether a model's header meets an error target (a size is a file's
/// matter, not its header's).
fn meets(goal: Target, fit: &crate::model::FitStats) -> bool {
    match goal {
        Target::Rmse(x) => fit.rmse <= x,
        Target::Psnr(db) => fit.psnr >= db,
        Target::MaxBytes(_) => unreachable!("error targets only"),
    }
}
