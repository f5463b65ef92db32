//! The target search: the smallest file meeting an error (RMSE, PSNR, or
//! the PSNR of a render), or the most accurate file within a size, chosen
//! among every method's files and measured exactly, so that `compress
//! --target-*`, `sweep` and a library user share one policy.
//!
//! Its stages, each in its own file:
//!
//! 1. **sweep** every tucker (T, P) in one pass after the solver's
//!    ([`super::sweep`]), each candidate's error from its residuals (for
//!    a render target, each candidate rendered, `judge.rs`);
//! 2. **choose** among the candidates, encoding only those that can win
//!    ([`choose`], `choose.rs`);
//! 3. **quantize** the choice, one fitting pass that measures its error,
//!    and try the next candidate where rounding put it past the target
//!    (`tucker.rs`);
//! 4. **exit terms**: near the choice, fewer Tucker terms with exit terms,
//!    where they make a smaller file meeting the target or a more accurate
//!    one within the size (`exit.rs`, `exit_size.rs`);
//! 5. **baselines**: a bisection over plain NMF's (or peers') ranks, each a
//!    fit (`baseline.rs`);
//! 6. the better of the tucker and the baseline file ([`search`], here);
//! 7. **a correction layer**: for an RMSE or PSNR target, the small model
//!    with a layer whose bound meets it (`corrected.rs`), where it makes a
//!    smaller file or no other file meets the target; for a size, the layer
//!    that fills it, where it is more accurate than the choice.
//!
//! Every file it returns keeps the quantization budget it was asked for,
//! measured on the data (docs/guarantees.md).

mod baseline;
mod choose;
mod corrected;
mod exit;
mod exit_size;
mod floors;
mod forecast;
mod judge;
mod layer_sample;
mod options;
mod sampled;
mod stage;
mod tucker;

use std::fmt;
use std::path::Path;

use serde::Serialize;

use crate::checkpoint::journal::Journal;
use crate::dataset::RowSource;
use crate::error::{Error, Result};
use crate::model::{AnyModel, Method, NmfModel, Representation};
use crate::pipeline::nmf_fit::Baseline;
use crate::progress::Progress;

pub use choose::{Choice, choose};
use options::size_of;
pub use options::{
    BASELINE_RANKS, Methods, RANKS_BESIDE_TUCKER, RankRuledOut, RankSampled, RankTried,
    SearchStats, TARGET_MAX_DEGREE, TARGET_MAX_TERMS, TARGET_TERMS, Target, TargetOptions,
};
pub use stage::TARGET_EXIT_TERMS;

/// The search's choice, or a correction layer's file where that is smaller
/// or the only one meeting an RMSE or PSNR target (`opts.correction`);
/// `small_floor`, bytes no layer's file is under where the search knows
/// them (its tucker file, as small as the layer's model).
fn with_layer(
    (chosen, small_floor): (Result<(AnyModel, Why)>, Option<u64>),
    data: &dyn RowSource,
    opts: &TargetOptions,
    spill: &Path,
    progress: &dyn Progress,
    journal: &Journal,
    stats: &mut SearchStats,
) -> Result<(AnyModel, Why)> {
    let unmet = matches!(chosen, Err(Error::Option { .. }));
    if !(opts.correction && opts.methods.tucker) || (chosen.is_err() && !unmet) {
        return chosen;
    }
    let start = std::time::Instant::now();
    // a size target: the layer must beat the choice's error
    let size_target = matches!(opts.target, Target::MaxBytes(_));
    let beat = match &chosen {
        Ok((other, _)) if size_target => other.header().fit.rmse,
        _ if size_target => return chosen,
        _ => f64::INFINITY,
    };
    // an error target's layer must be smaller than the choice
    let to_beat = match &chosen {
        Ok((other, _)) if !size_target => Some(size_of(spill, other)?),
        _ => None,
    };
    if let (Some(floor), Some(theirs)) = (small_floor, to_beat)
        && floor >= theirs
    {
        return chosen;
    }
    // the layer judged on a sample of its blocks before its model is built
    if let (Some(room), Ok((other, _))) = (to_beat, &chosen) {
        let peak = other.header().fit.data_max;
        let goal = opts.target.allowed_rmse(Some(peak)).unwrap_or(f64::NAN);
        let stop = || journal.stop_requested();
        let judged = match layer_sample::judge(data, goal, room, &opts.compress, progress, &stop) {
            // a budget too small for the sample's blocks: the candidate
            // below says what it says of the layer's
            Err(Error::Budget { .. }) => None,
            other => other?,
        };
        if let Some(judged) = judged {
            stats.correction_sample_rows = Some(judged.rows);
            stats.bytes_read += judged.bytes_read;
            if judged.hopeless {
                stats.correction_seconds = start.elapsed().as_secs_f64();
                return chosen;
            }
        }
    }
    let layered = match corrected::candidate(
        data,
        opts.target,
        beat,
        to_beat,
        &opts.compress,
        progress,
        journal,
    ) {
        // a budget too small for the layer's blocks (about 2^19 values per
        // worker, whatever the budget: they are the file's) leaves the
        // model search's file; where there is none, the budget is what to
        // change
        Err(Error::Budget { .. }) if chosen.is_ok() => (None, 0),
        other => other?,
    };
    stats.correction_seconds = start.elapsed().as_secs_f64();
    let (layered, passes) = layered;
    stats.correction_passes = passes;
    stats.passes += passes;
    stats.bytes_read += passes as u64 * data.shape().f32_bytes();
    let Some(model) = layered else {
        return chosen;
    };
    let eps = model
        .header
        .correction
        .as_ref()
        .map_or(0.0, |c| c.max_abs_error);
    match chosen {
        Ok((other, why)) => {
            let theirs = size_of(spill, &other)?;
            let ours = size_of(spill, &AnyModel::Tucker(model.clone()))?;
            // (a size target's layer is within the size and more accurate)
            if size_target || ours < theirs {
                let why = Why::Corrected {
                    max_abs_error: eps,
                    alone: false,
                    size_target,
                };
                Ok((model.into(), why))
            } else {
                Ok((other, why))
            }
        }
        Err(_) => Ok((
            model.into(),
            Why::Corrected {
                max_abs_error: eps,
                alone: true,
                size_target,
            },
        )),
    }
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
    /// A correction layer over a small model made a smaller file meeting
    /// the target (or the only one: `alone`), or a more accurate one within
    /// the size.
    Corrected {
        max_abs_error: f64,
        alone: bool,
        size_target: bool,
    },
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
            Why::Corrected {
                max_abs_error,
                alone,
                size_target,
            } => write!(
                f,
                "a correction layer (every value within {max_abs_error:.3e}) over a small model \
                 makes {}",
                match (alone, size_target) {
                    (_, true) => "a more accurate file within the size",
                    (true, false) => "the only file meeting the target",
                    (false, false) => "a smaller file meeting the target",
                }
            ),
        }
    }
}

/// A search's choice: its model (not yet written), why, and what it cost.
pub struct Found {
    pub model: AnyModel,
    pub why: Why,
    pub stats: SearchStats,
    /// For a render target, the chosen file's render against the data's
    /// under the target's scene (as `eval --render` measures it).
    pub render: Option<crate::render::measure::RenderError>,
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
    let never = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    search_journaled(data, opts, spill, progress, &Journal::disabled(never))
}

/// [`search`] with each fit a step of `journal`: an interrupted search
/// ([`Error::Interrupted`], at the next unit of work after a stop request)
/// resumed with the journal's checkpoint reads its finished fits back and
/// returns the model an uninterrupted one returns, to the bit.
pub fn search_journaled(
    data: &dyn RowSource,
    opts: &TargetOptions,
    spill: &Path,
    progress: &dyn Progress,
    journal: &Journal,
) -> Result<Found> {
    journal.saved(search_steps(data, opts, spill, progress, journal))
}

/// The body of [`search_journaled`].
fn search_steps(
    data: &dyn RowSource,
    opts: &TargetOptions,
    spill: &Path,
    progress: &dyn Progress,
    journal: &Journal,
) -> Result<Found> {
    let goal = opts.target;
    let quantize = opts.compress.quantize;
    // a budget too small for the sample nmf's ranks may be judged on is
    // refused before any work (target/sampled.rs)
    if matches!(opts.methods.baseline, Some((Baseline::Nmf, _)))
        && matches!(goal, Target::Rmse(_) | Target::Psnr(_))
    {
        sampled::within(&data.shape(), opts.nmf.mem_budget)?;
    }
    let judge = judge::Judge::new(goal, data, &opts.scene, progress)?;
    let tucker = if opts.methods.tucker {
        match tucker::choice(data, opts, &judge, spill, progress, journal) {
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
    // a tucker file of no more terms and colour coefficients than the
    // correction layer's small model, without exit terms: no layer's file
    // over that model (that model and more) is smaller, and the tiny
    // model's layers are tried only where the small model's are worth
    // building (target/corrected.rs), so none is built
    let small_floor = match &tucker {
        Some(Ok(run)) => {
            let h = &run.model.header;
            let (t, p) = crate::pipeline::SMALL_BASE;
            (h.terms <= t && h.degree <= p && h.exit_terms == 0)
                .then_some(tucker_bytes)
                .flatten()
        }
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
                highest_first: matches!(tucker, Some(Err(_))),
                peak: match &tucker {
                    Some(Ok(run)) => Some(run.model.header.fit.data_max),
                    _ => None,
                },
            };
            let start = std::time::Instant::now();
            let mut run =
                baseline::choice(data, &judge, &opts.nmf, &search, spill, progress, journal)?;
            run.seconds = start.elapsed().as_secs_f64();
            Some(run)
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
    let chosen: Result<(AnyModel, Why)> = match (tucker, baseline) {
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
            stats.add_baseline(
                b.seconds,
                b.passes,
                b.bytes_read,
                (b.tried, b.ruled_out, b.sampled),
            );
            Ok((m.into(), why))
        }
        (Some(Ok(run)), baseline) => {
            let why = match baseline {
                Some(b) => {
                    let why = Why::TuckerBetter { baseline: b.method };
                    stats.add_baseline(
                        b.seconds,
                        b.passes,
                        b.bytes_read,
                        (b.tried, b.ruled_out, b.sampled),
                    );
                    why
                }
                None => Why::Alone,
            };
            stats.add_tucker(&run.stats);
            Ok((run.model.into(), why))
        }
        (
            tucker,
            Some(baseline::Run {
                model: Some(m),
                passes,
                bytes_read,
                tried,
                ruled_out,
                sampled,
                seconds,
                ..
            }),
        ) => {
            let why = match tucker {
                Some(_) => Why::NoTucker { size_target },
                None => Why::Alone,
            };
            stats.add_baseline(seconds, passes, bytes_read, (tried, ruled_out, sampled));
            Ok((m.into(), why))
        }
        (Some(Err(e)), Some(b)) => Err(baseline::unmet(e, goal, &b)),
        (None, Some(b)) => Err(baseline::unmet(baseline::unmet_alone(goal), goal, &b)),
        (Some(Err(e)), None) => Err(e),
        (None, None) => unreachable!("a target search chooses among some method"),
    };
    let (mut model, why) = with_layer(
        (chosen, small_floor),
        data,
        opts,
        spill,
        progress,
        journal,
        &mut stats,
    )?;
    model.header_mut().passes = stats.passes;
    let render = judge.error(&model)?;
    Ok(Found {
        model,
        why,
        stats,
        render,
    })
}
