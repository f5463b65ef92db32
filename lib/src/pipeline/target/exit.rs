//! Exit terms in a search: near the paper's choice, candidates of fewer
//! Tucker terms quantized to the Tucker terms' share of the budget, each
//! with the exit terms of [`TARGET_EXIT_TERMS`] in turn, where they make a
//! smaller file meeting an error target, a more accurate file within a
//! size, or reach an error target the paper's model cannot.

use super::options::{Target, meets};
use super::stage::{Chosen, Ctx};
use crate::error::{Error, Result};
use crate::model::Model;
use crate::pipeline::exit_fit::{self, ExitStats};
use crate::pipeline::sweep::Sweep;
use crate::pipeline::{EXIT_U_SHARE, tucker_share};

/// Exit terms a search tries on a candidate, in turn (the fewest that
/// meet an error target; as many as fit a size target).
pub const TARGET_EXIT_TERMS: [usize; 9] = [4, 6, 8, 12, 16, 24, 32, 48, 64];

/// The most an exit-term search asks exit terms to lower a candidate's
/// RMSE by (measured on the presets: 16 exit terms lower it 1.3–1.8×).
const EXIT_GAIN_AT_MOST: f64 = 2.0;

/// The sweep's candidates an exit-term search starts from, near a choice
/// of T = `t0` and P = `p0`: at P = min(p0, 4) and at P = 2 (exit terms
/// take over what more colour coefficients would add), every candidate
/// with t0/4 to t0 terms, most terms first; for an error target only
/// those whose own RMSE is within [`EXIT_GAIN_AT_MOST`] of it (no more is
/// asked of exit terms).
fn bases(sw: &Sweep, t0: usize, p0: usize, goal: Target) -> Vec<usize> {
    let reachable = |i: usize| match goal {
        Target::Rmse(x) => sw.fit(i).rmse <= EXIT_GAIN_AT_MOST * x,
        Target::Psnr(db) => sw.fit(i).psnr >= db - 20.0 * EXIT_GAIN_AT_MOST.log10(),
        Target::MaxBytes(_) => true,
    };
    let mut bases = Vec::new();
    for p in [p0.min(4), p0.min(2)] {
        let mut at_p: Vec<usize> = (0..sw.len())
            .filter(|&i| {
                let (t, q) = sw.params(i);
                q == p && (t0 / 4..=t0).contains(&t) && t >= 1 && reachable(i)
            })
            .filter(|i| !bases.contains(i))
            .collect();
        at_p.sort_by_key(|&i| std::cmp::Reverse(sw.params(i).0));
        bases.extend(at_p);
    }
    bases
}

/// What an exit-term search found: the smallest file meeting the target
/// (with its bytes), the passes it measured, the lowest RMSE reached.
struct Found {
    best: Option<(u64, Model)>,
    measured: usize,
    reached: f64,
    fits: usize,
}

/// Candidate `index` quantized to the Tucker terms' share of `budget`
/// (one pass), as the base exit terms are added to.
fn base(cx: &Ctx<'_>, index: usize, budget: f64) -> Result<Model> {
    let (t, p) = cx.sweep.params(index);
    cx.progress
        .stage(&format!("T = {t}, P = {p} with exit terms"));
    cx.sweep.quantized(
        index,
        cx.data,
        cx.mem_budget,
        tucker_share(budget),
        cx.progress,
    )
}

/// The smallest file with exit terms that meets an error target, from
/// `bases` (each quantized, one pass, then the fewest exit terms of
/// [`TARGET_EXIT_TERMS`] that meet the target, two passes each, while the
/// file stays smaller than `smaller_than`); and the lowest RMSE any
/// reached.
fn smallest(cx: &Ctx<'_>, budget: f64, bases: &[usize], smaller_than: u64) -> Result<Found> {
    let mut best: Option<(u64, Model)> = None;
    let (mut measured, mut reached, mut fits) = (0, f64::INFINITY, 0);
    for &index in bases {
        let base = base(cx, index, budget)?;
        measured += 1;
        reached = reached.min(base.header.fit.rmse);
        let limit = best.as_ref().map_or(smaller_than, |b| b.0);
        if cx.size(&base)? >= limit {
            continue;
        }
        for terms in TARGET_EXIT_TERMS {
            let (model, stats) = with_exit_terms(cx, &base, terms, budget)?;
            measured += stats.passes;
            fits += 1;
            if !within(budget, &model) {
                continue;
            }
            reached = reached.min(model.header.fit.rmse);
            let bytes = cx.size(&model)?;
            if bytes >= best.as_ref().map_or(smaller_than, |b| b.0) {
                break;
            }
            if model.header.exit_terms > 0 && meets(cx.goal, &model.header.fit) {
                best = Some((bytes, model));
                break;
            }
        }
    }
    Ok(Found {
        best,
        measured,
        reached,
        fits,
    })
}

/// The paper's choice for an error target, or a smaller file with exit
/// terms that also meets it, from the candidates near the choice.
pub(super) fn smaller(cx: &Ctx<'_>, budget: f64, chosen: Chosen) -> Result<Chosen> {
    let (t0, p0) = (chosen.model.header.terms, chosen.model.header.degree);
    let bytes = cx.size(&chosen.model)?;
    let near = bases(cx.sweep, t0, p0, cx.goal);
    let found = smallest(cx, budget, &near, bytes)?;
    let mut best = chosen;
    best.measured += found.measured;
    best.exit_fits += found.fits;
    if let Some((_, model)) = found.best {
        best.model = model;
    }
    Ok(best)
}

/// The paper's choice for a size target, or a more accurate file within
/// the same bytes with exit terms: the candidates near the choice, each
/// with the exit terms of [`TARGET_EXIT_TERMS`] in turn while the file
/// stays within the bytes (one pass to quantize a candidate, two per
/// exit-term fit).
pub(super) fn more_accurate(cx: &Ctx<'_>, budget: f64, chosen: Chosen) -> Result<Chosen> {
    let Target::MaxBytes(max_bytes) = cx.goal else {
        unreachable!("a size target")
    };
    let (t0, p0) = (chosen.model.header.terms, chosen.model.header.degree);
    let mut best = chosen;
    for index in bases(cx.sweep, t0, p0, cx.goal) {
        let base = base(cx, index, budget)?;
        best.measured += 1;
        if cx.size(&base)? > max_bytes {
            continue;
        }
        for terms in TARGET_EXIT_TERMS {
            let (model, stats) = with_exit_terms(cx, &base, terms, budget)?;
            best.measured += stats.passes;
            best.exit_fits += 1;
            if cx.size(&model)? > max_bytes {
                break;
            }
            if model.header.exit_terms > 0
                && within(budget, &model)
                && model.header.fit.rmse < best.model.header.fit.rmse
            {
                best.model = model;
            }
        }
    }
    Ok(best)
}

/// An error target no candidate of the paper's model meets: the smallest
/// file with exit terms that does, from the candidates near the most
/// accurate one; `unreachable` (naming what the paper's model and the exit
/// terms reach) if none does.
pub(super) fn choice(cx: &Ctx<'_>, budget: f64, unreachable: Error) -> Result<Chosen> {
    let sw = cx.sweep;
    let most = (0..sw.len())
        .min_by(|&i, &j| sw.fit(i).rmse.total_cmp(&sw.fit(j).rmse))
        .expect("a sweep has candidates");
    let (t0, p0) = sw.params(most);
    let mut near = vec![most];
    near.extend(
        bases(sw, t0, p0, cx.goal)
            .into_iter()
            .filter(|&i| i != most),
    );
    let found = smallest(cx, budget, &near, u64::MAX)?;
    let reached = found.reached;
    if let Some((_, model)) = found.best {
        return Ok(Chosen {
            model,
            measured: found.measured,
            encoded: 0,
            exit_fits: found.fits,
        });
    }
    match unreachable {
        Error::Option { option, reason } => Err(Error::Option {
            option,
            reason: format!(
                "{reason}; with up to {} exit terms the candidates reach RMSE {reached:.4e}",
                TARGET_EXIT_TERMS[TARGET_EXIT_TERMS.len() - 1]
            ),
        }),
        other => Err(other),
    }
}

/// `base` with `terms` exit terms, u rounded within its share of the
/// quantization `budget` (two passes).
fn with_exit_terms(
    cx: &Ctx<'_>,
    base: &Model,
    terms: usize,
    budget: f64,
) -> Result<(Model, ExitStats)> {
    exit_fit::fit(
        base.clone(),
        cx.data,
        terms,
        Some(budget * EXIT_U_SHARE),
        cx.mem_budget,
        cx.progress,
        &|| Ok(()),
    )
}

/// Whether a candidate with exit terms keeps the quantization budget as
/// a whole (its Tucker terms were quantized to the budget alone: a file is
/// never written over its budget, so one that is not is not chosen).
fn within(budget: f64, model: &Model) -> bool {
    model
        .header
        .quantization
        .as_ref()
        .is_none_or(|q| q.added_mse_fraction <= budget)
}
