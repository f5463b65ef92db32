//! A baseline's part of a search over its ranks (a file's error falls and
//! its size grows with the rank), each probe one fit: for an error target
//! upwards from the lowest rank, for a size a bisection. A plain NMF fit
//! of rank 2 or more after the floors' pass starts from that pass's Gram
//! matrices ([`nmf_fit::SpectralStart`]: four passes fewer than the fit
//! `compress --method nmf` makes, and so a file that may differ from that
//! one in its last bits).

use std::path::Path;

use super::floors;
use super::judge::Judge;
use super::options::{RankRuledOut, RankSampled, RankTried, Target, size_of};
use super::sampled;
use crate::checkpoint::Counts;
use crate::checkpoint::journal::Journal;
use crate::dataset::RowSource;
use crate::error::{Error, Result};
use crate::model::NmfModel;
use crate::pipeline::nmf_fit::{self, Baseline, NmfOptions, SpectralStart, Start};
use crate::pipeline::replay;
use crate::progress::Progress;

/// A baseline's fits for a target: the ranks fitted, with their RMSE and
/// bytes, and the best that meets it (None if none does).
pub(super) struct Run {
    pub method: Baseline,
    pub model: Option<NmfModel>,
    /// The bytes of `model`'s file.
    pub bytes: u64,
    pub tried: Vec<RankTried>,
    /// Ranks not fitted: their floor misses the target ([`floors`]).
    pub ruled_out: Vec<RankRuledOut>,
    /// Ranks judged on a sample of rows first, by its floors or fits
    /// ([`sampled`]).
    pub sampled: Vec<RankSampled>,
    pub passes: usize,
    pub bytes_read: u64,
    /// Wall seconds of the search (set by the caller).
    pub seconds: f64,
}

/// What [`choice`] searches: a method's ranks (increasing), the files'
/// quantization budget, and, for an error target, the bytes of the file to
/// beat.
pub(super) struct Search {
    pub method: Baseline,
    pub ranks: Vec<usize>,
    pub quantize: Option<f64>,
    pub beat: Option<u64>,
    /// For an error target: probe the highest rank first, and stop there
    /// if it misses (no tucker file met the target, so the target is
    /// likely out of every method's reach: one fit says so, not all).
    pub highest_first: bool,
    /// The data's largest value, where the search knows it (a PSNR
    /// target's ranks are judged on a sample of rows, as an RMSE target's
    /// are, where it does: [`sampled`]).
    pub peak: Option<f64>,
}

/// A baseline's rank for a target: for an error target the lowest rank
/// meeting it (the smallest file that does), trying the ranks upwards; for
/// a size the highest rank within it (the most accurate), by bisection.
/// Each probe is one fit, quantized like the file (HALS: one pass per
/// iteration). Upwards, because low ranks are the cheap fits (on the
/// 720 MB benchmark dataset rank 1 converged in 4 iterations, rank 2 in
/// 35) and an error target is usually met low: a bisection started at
/// the middle rank paid for the expensive fit first. For an error target,
/// a rank that misses it with a file of `beat` bytes or more ends the
/// search (higher ranks make larger files still); with `highest_first`
/// the highest rank is fitted first and, if it misses, ends the search
/// (a file's error falls with the rank).
pub(super) fn choice(
    data: &dyn RowSource,
    judge: &Judge,
    template: &NmfOptions,
    search: &Search,
    spill: &Path,
    progress: &dyn Progress,
    journal: &Journal,
) -> Result<Run> {
    let Search {
        method,
        ref ranks,
        quantize,
        beat,
        highest_first,
        peak,
    } = *search;
    let goal = judge.goal();
    let mut run = Run {
        method,
        model: None,
        bytes: 0,
        tried: Vec::new(),
        ruled_out: Vec::new(),
        sampled: Vec::new(),
        passes: 0,
        bytes_read: 0,
        seconds: 0.0,
    };
    // what the floors' pass leaves a plain NMF fit of rank 2 or more to
    // start from (module docs)
    let mut spectral: Option<SpectralStart> = None;
    let options = |k: usize| NmfOptions {
        method,
        rank: k,
        quantize,
        ..template.clone()
    };
    // a fit's start, and what its journal key says of it
    type From<'a> = Option<(Start<'a>, &'static str)>;
    let probe = |k: usize, run: &mut Run, start: From<'_>| -> Result<(NmfModel, u64, bool)> {
        progress.stage(&format!("{} rank {k}", method.name()));
        let opts = options(k);
        let start = start.filter(|_| method == Baseline::Nmf && k >= 2 && opts.sketch);
        let from = start.map_or("", |(_, label)| label);
        let start = start.map(|(s, _)| s);
        let key = format!(
            "{} rank {k} quantized within {quantize:?}{from}",
            method.name()
        );
        let (model, counts) = replay::baseline(journal, &key, |ckpt| {
            let (model, stats) =
                nmf_fit::fit_resumable_from(data, &opts, progress, ckpt, None, start)?;
            let counts = Counts {
                passes: stats.passes,
                bytes_read: stats.bytes_read,
            };
            Ok((model, counts))
        })?;
        run.passes += counts.passes;
        run.bytes_read += counts.bytes_read;
        let bytes = size_of(spill, &model)?;
        let render_psnr = match judge.renders() {
            true => Some(judge.render_psnr(&model)?),
            false => None,
        };
        run.tried.push(RankTried {
            rank: k,
            rmse: model.header.fit.rmse,
            bytes,
            render_psnr,
        });
        let ok = match goal {
            Target::MaxBytes(limit) => bytes <= limit,
            Target::RenderPsnr(db) => render_psnr.is_some_and(|r| r >= db),
            _ => judge.meets(&model)?,
        };
        Ok((model, bytes, ok))
    };
    // an RMSE or PSNR target's plain NMF ranks judged on a sample first
    let samples = method == Baseline::Nmf && !highest_first;
    // (a render or size target is not judged on a sample)
    if let Some(allowed) = goal.allowed_rmse(peak).filter(|_| samples) {
        // a rank the sample put near the target, fitted to every row: true
        // where the search ends there (it met the target, or its file is
        // as large as the one to beat)
        let mut fit = |k: usize, sp: Option<&SpectralStart>| -> Result<bool> {
            let start = sp.map(|sp| (Start::Spectral(sp), " from a sample's spectrum"));
            let (model, bytes, ok) = probe(k, &mut run, start)?;
            if ok {
                run.model = Some(model);
                run.bytes = bytes;
                return Ok(true);
            }
            Ok(beat.is_some_and(|b| bytes >= b))
        };
        let judge = sampled::Judge {
            ranks,
            allowed,
            options: &options,
            mem_budget: template.mem_budget,
        };
        if let Some(judged) = sampled::search(data, &judge, progress, journal, &mut fit)? {
            run.sampled = judged.sampled;
            run.bytes_read += judged.bytes_read;
            // no rank came near and no other method's file stands: the
            // highest rank fitted to every row says whether any meets it
            if run.tried.is_empty()
                && beat.is_none()
                && let Some(&top) = ranks.last()
            {
                let (model, bytes, ok) = probe(top, &mut run, None)?;
                if ok {
                    (run.model, run.bytes) = (Some(model), bytes);
                }
            }
            return Ok(run);
        }
    }
    if goal.is_error() {
        // the ranks whose floor meets an RMSE or PSNR target (all of them
        // for a render's), in one pass
        let floor_out = |from: &[usize],
                         run: &mut Run,
                         spectral: &mut Option<SpectralStart>|
         -> Result<Vec<usize>> {
            if !matches!(goal, Target::Rmse(_) | Target::Psnr(_)) || from.is_empty() {
                return Ok(from.to_vec());
            }
            let inner = journal.inner();
            // the Gram matrices a plain NMF fit of rank 2 or more starts
            // from, kept beside the floors
            let keep = method == Baseline::Nmf && template.sketch && from.iter().any(|&k| k >= 2);
            let mut found =
                floors::floors(data, from, keep, template.mem_budget, progress, &inner)?;
            let read = found.read;
            run.passes += 1;
            run.bytes_read += read;
            let mut kept = Vec::new();
            for &(k, ref f) in &found.floors {
                let can = match goal {
                    Target::Rmse(x) => f.rmse <= x,
                    Target::Psnr(db) => f.psnr >= db,
                    _ => true,
                };
                if can {
                    kept.push(k);
                } else {
                    run.ruled_out.push(RankRuledOut {
                        rank: k,
                        rmse_at_least: f.rmse,
                        psnr_at_most: f.psnr,
                    });
                }
            }
            // the start of the highest rank's sketch, where one of 2 or
            // more is left to fit
            if let Some(&top) = kept.iter().max().filter(|&&k| k >= 2) {
                let shape = data.shape();
                let columns = nmf_fit::sketch_columns(shape.rows(), shape.offsets(), top);
                *spectral = found.start(columns)?;
            }
            Ok(kept)
        };
        let mut upwards = ranks.clone();
        if highest_first {
            upwards = floor_out(&upwards, &mut run, &mut spectral)?;
            let Some((&top, below)) = upwards.split_last() else {
                return Ok(run);
            };
            let (model, bytes, ok) = probe(top, &mut run, spectral.as_ref().map(whole))?;
            if !ok {
                return Ok(run);
            }
            // the lowest rank that meets it, as upwards from the start
            (run.model, run.bytes) = (Some(model), bytes);
            upwards = below.to_vec();
        }
        let mut at = 0;
        while at < upwards.len() {
            let k = upwards[at];
            at += 1;
            let (model, bytes, ok) = probe(k, &mut run, spectral.as_ref().map(whole))?;
            if ok {
                run.model = Some(model);
                run.bytes = bytes;
                break;
            }
            if beat.is_some_and(|b| bytes >= b) {
                break;
            }
            // past the cheap first rank, the ranks the spectrum allows
            if at == 1 && !highest_first {
                let rest = floor_out(&upwards[1..], &mut run, &mut spectral)?;
                upwards.truncate(1);
                upwards.extend(rest);
            }
        }
        return Ok(run);
    }
    // a size: the last rank that fits
    let (mut lo, mut hi) = (0, ranks.len());
    while lo < hi {
        let mid = (lo + hi) / 2;
        let (model, bytes, ok) = probe(ranks[mid], &mut run, None)?;
        if ok {
            lo = mid + 1;
            run.model = Some(model);
            run.bytes = bytes;
        } else {
            hi = mid;
        }
    }
    Ok(run)
}

/// A start from the data's own spectrum, as the journal names it.
fn whole(sp: &SpectralStart) -> (Start<'_>, &'static str) {
    (Start::Spectral(sp), " from the spectrum")
}

/// A search's error for a target no method met: `tucker`'s message (or
/// the baseline's own) with what the baseline's ranks reached.
pub(super) fn unmet(tucker: Error, goal: Target, b: &Run) -> Error {
    let reached = b
        .tried
        .iter()
        .map(|t| match goal {
            Target::MaxBytes(_) => format!("K = {}: {} bytes", t.rank, t.bytes),
            Target::RenderPsnr(_) => format!(
                "K = {}: render PSNR {:.2} dB",
                t.rank,
                t.render_psnr.unwrap_or(f64::NAN)
            ),
            _ => format!("K = {}: RMSE {:.4e}", t.rank, t.rmse),
        })
        .collect::<Vec<_>>()
        .join(", ");
    let name = b.method.name();
    let mut said = Vec::new();
    if !reached.is_empty() {
        said.push(format!("{name} reached {reached}"));
    }
    let guessed: Vec<String> = b
        .sampled
        .iter()
        .map(|s| match (s.rmse_estimate, s.rmse_floor) {
            (Some(e), _) => format!("K = {}: RMSE {e:.4e}", s.rank),
            (None, Some(f)) => format!("K = {}: RMSE at least {f:.4e}", s.rank),
            (None, None) => format!("K = {}", s.rank),
        })
        .collect();
    if let Some(rows) = b.sampled.first().map(|s| s.rows) {
        said.push(format!(
            "{name} on {rows} sample rows reached {}",
            guessed.join(", ")
        ));
    }
    if let Some(top) = b.ruled_out.iter().max_by_key(|r| r.rank) {
        let ranks: Vec<String> = b.ruled_out.iter().map(|r| r.rank.to_string()).collect();
        let floor = match goal {
            Target::Psnr(_) => format!("PSNR at most {:.2} dB", top.psnr_at_most),
            _ => format!("RMSE at least {:.4e}", top.rmse_at_least),
        };
        said.push(format!(
            "{name}'s K = {} not fitted: a file of rank {} has {floor} (the data's spectrum)",
            ranks.join(", "),
            top.rank
        ));
    }
    match tucker {
        Error::Option { option, reason } if !said.is_empty() => Error::Option {
            option,
            reason: format!("{reason}; {}", said.join("; ")),
        },
        other => other,
    }
}

/// The error of a baseline-only search that no rank met.
pub(super) fn unmet_alone(goal: Target) -> Error {
    Error::Option {
        option: goal.setting(),
        reason: match goal {
            Target::MaxBytes(_) => "no rank tried fits in that size".into(),
            _ => "no rank tried reaches it (raise -T)".into(),
        },
    }
}
