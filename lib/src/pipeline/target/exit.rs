//! Exit terms in a search: near the paper's choice, candidates of fewer
//! Tucker terms with the exit terms of [`TARGET_EXIT_TERMS`], each the
//! file `compress` writes for its (T, P, S) (quantized in as many rounds
//! as its budget needs), where they make a smaller file meeting an error
//! target, a more accurate file within a size, or reach an error target
//! the paper's model cannot.

use super::forecast::{FORECAST_REACH, Forecast};
use super::options::Target;
use super::stage::{Chosen, Ctx, TARGET_EXIT_TERMS};
use crate::error::{Error, Result};
use crate::model::Model;
use crate::pipeline::exit_fit::Pending;
use crate::pipeline::sweep::ExitCandidate;

/// The most an exit-term search asks exit terms to lower a candidate's
/// RMSE by (measured on the presets: 16 exit terms lower it 1.3–1.8×).
pub(super) const EXIT_GAIN_AT_MOST: f64 = 2.0;

/// The most an exit-term search asks exit terms to raise a candidate's
/// render PSNR by, in dB (measured: 7–16 dB under the spot scene on
/// veined captures, docs/results.md).
const EXIT_RENDER_GAIN_AT_MOST_DB: f64 = 20.0;

/// Whether candidate `i` is near enough an error target for exit terms to
/// close the distance: its RMSE within `gain` of an RMSE or PSNR target
/// (a search for a smaller file: [`EXIT_GAIN_AT_MOST`]), its render within
/// [`EXIT_RENDER_GAIN_AT_MOST_DB`] of a render target's PSNR.
fn reachable(cx: &Ctx<'_>, i: usize, gain: f64) -> bool {
    let sw = cx.sweep;
    match cx.goal {
        Target::Rmse(x) => sw.fit(i).rmse <= gain * x,
        Target::Psnr(db) => sw.fit(i).psnr >= db - 20.0 * gain.log10(),
        Target::RenderPsnr(db) => {
            cx.renders.expect("a render target's renders")[i] >= db - EXIT_RENDER_GAIN_AT_MOST_DB
        }
        Target::MaxBytes(_) => true,
    }
}

/// The sweep's candidates an exit-term search starts from, near a choice
/// of T = `t0` and P = `p0`: at P = min(p0, 4) and at P = min(p0, 2), and
/// except for a render target also at P = min(p0, 1) (exit terms take over what
/// more colour coefficients would add), every candidate
/// with t0/4 (for a render target, 1) to t0 terms, most terms first (for
/// a render target, fewest first; an RMSE or PSNR target's search orders
/// them itself, [`forecast_smallest`]); for an error target only
/// those whose own RMSE is within `gain` of it (no more is asked of exit
/// terms).
pub(super) fn bases(cx: &Ctx<'_>, t0: usize, p0: usize, gain: f64) -> Vec<usize> {
    let sw = cx.sweep;
    let reachable = |i: usize| reachable(cx, i, gain);
    // a render gains more from exit terms than from Tucker terms (16 exit
    // terms on four Tucker terms render better than 25 Tucker terms alone
    // on veined-marble): every T down to 1
    let fewest = match cx.goal {
        Target::RenderPsnr(_) => 1,
        _ => t0 / 4,
    };
    let mut bases = Vec::new();
    // a render target: P = 2 first, whose smaller files bound the others';
    // the others also at P = 1, whose colour coefficients leave the bytes
    // of more exit terms (on veined-marble 64² within 40 000 bytes,
    // T = 2, P = 1, S = 8 makes RMSE 6.13e-4 where P = 2 fits no exit
    // term beside T = 2: 8.97e-4; at RMSE 6.5e-4, T = 3, P = 1, S = 6
    // meets it in 35 919 bytes, T = 2, P = 2, S = 4 in 40 464)
    let degrees = match cx.goal {
        Target::RenderPsnr(_) => vec![p0.min(2), p0.min(4)],
        _ => vec![p0.min(4), p0.min(2), p0.min(1)],
    };
    for p in degrees {
        let mut at_p: Vec<usize> = (0..sw.len())
            .filter(|&i| {
                let (t, q) = sw.params(i);
                q == p && (fewest..=t0).contains(&t) && t >= 1 && reachable(i)
            })
            .filter(|i| !bases.contains(i))
            .collect();
        // a render target: fewest terms first (see `smallest`)
        match cx.goal {
            Target::RenderPsnr(_) => at_p.sort_by_key(|&i| sw.params(i).0),
            _ => at_p.sort_by_key(|&i| std::cmp::Reverse(sw.params(i).0)),
        }
        bases.extend(at_p);
    }
    bases
}

/// What an exit-term search found: the smallest file meeting the target
/// (with its bytes), the passes it measured, the best figure reached (see
/// [`super::judge::Judge::figure`]).
struct Found {
    best: Option<(u64, Model, Option<Pending>)>,
    measured: usize,
    reached: f64,
    fits: usize,
    /// Fits measured (no pending measuring pass).
    fits_measured: usize,
}

/// Candidate `index` with `terms` exit terms: the file `compress -T T
/// -P P --exit-terms S` writes (from the sweep's terms), and its passes;
/// for an RMSE or PSNR target, its measuring pass left pending where the
/// prediction decides against the target ([`settle`] makes it).
pub(super) fn fitted(
    cx: &Ctx<'_>,
    index: usize,
    terms: usize,
    budget: f64,
) -> Result<(Model, usize, Option<Pending>)> {
    let (t, p) = cx.sweep.params(index);
    cx.progress
        .stage(&format!("T = {t}, P = {p}, S = {terms} exit terms"));
    let key = format!("T = {t}, P = {p}, S = {terms} quantized within {budget}");
    let near = cx.goal.allowed_rmse(Some(cx.sweep.fit(0).data_max));
    crate::pipeline::replay::tucker_pending(cx.journal, &key, cx.sweep.original_bytes, || {
        let fit = ExitCandidate {
            budget: Some(budget),
            terms,
            decided_near: near,
        };
        cx.sweep
            .with_exit_terms(index, cx.data, cx.mem_budget, fit, cx.progress)
    })
}

/// A search's choice `model` measured where its measuring pass was left
/// pending (one pass more, counted in `passes`): the file `compress`
/// writes for it; None should the measured file not meet the target or
/// its `budget` (the prediction clears both by far more than its
/// rounding, so it does), or not be smaller than `smaller_than` bytes. A
/// pending file's header holds predicted figures (its largest error not
/// yet a number), so its bytes were compared a few header bytes short:
/// the measured file is compared again.
pub(super) fn settle(
    cx: &Ctx<'_>,
    model: Model,
    pending: Option<Pending>,
    (budget, smaller_than): (f64, u64),
    passes: &mut usize,
) -> Result<Option<Model>> {
    let Some(pending) = pending else {
        return Ok(Some(model));
    };
    let (model, _) =
        crate::pipeline::exit_fit::finish(model, pending, cx.data, cx.mem_budget, cx.progress)?;
    *passes += 1;
    let keeps =
        within(budget, &model) && cx.judge.meets(&model)? && cx.size(&model)? < smaller_than;
    Ok(keeps.then_some(model))
}

/// Per P, where in [`TARGET_EXIT_TERMS`] the next base of fewer terms
/// starts (see [`smallest`]).
#[derive(Default)]
pub(super) struct Stairs(Vec<(usize, usize)>);

impl Stairs {
    pub(super) fn at(&mut self, p: usize) -> &mut usize {
        let at = match self.0.iter().position(|s| s.0 == p) {
            Some(at) => at,
            None => {
                self.0.push((p, 0));
                self.0.len() - 1
            }
        };
        &mut self.0[at].1
    }
}

/// The smallest file with exit terms that meets an error target, from
/// `bases` (each with the fewest exit terms of [`TARGET_EXIT_TERMS`] that
/// meet the target, a compression's fit each, while the file stays
/// smaller than `smaller_than`); and the best figure any reached.
///
/// An RMSE or PSNR target is searched by its forecast
/// ([`forecast_smallest`]); this walk is a render target's, and an error
/// target's where no forecast can be made (a target RMSE that is not a
/// positive number). For an RMSE or PSNR, a base of fewer Tucker terms
/// needs about as many exit terms as one of more at the same P, or more,
/// so the bases of one P, most terms first, walk a staircase: each starts
/// a step below the exit terms where the one before it met the target or
/// outgrew the size.
fn smallest(cx: &Ctx<'_>, budget: f64, bases: &[usize], smaller_than: u64) -> Result<Found> {
    let judge = cx.judge;
    if let Some(forecast) = Forecast::new(cx, budget).filter(|_| !judge.renders()) {
        return forecast_smallest(cx, budget, bases, smaller_than, forecast);
    }
    let mut best: Option<(u64, Model, Option<Pending>)> = None;
    let (mut measured, mut reached, mut fits) = (0, judge.worst(), 0);
    let mut fits_measured = 0;
    let mut stairs = Stairs::default();
    // a render's PSNR is not monotone in T (on veined-marble 48², 4 Tucker
    // terms with 8 exit terms render 1.8 dB better than 8 with 8): every
    // base tries every count up to the size of the best file so far, the
    // bases fewest terms first, and at a P whose base's first file is
    // already no smaller than the best, no base of more terms is smaller
    let staircase = !judge.renders();
    let mut outgrown: Vec<usize> = Vec::new();
    for &index in bases {
        let (t, p) = cx.sweep.params(index);
        if outgrown.contains(&p) {
            continue;
        }
        // a step below where the base before stopped (their errors are
        // close to monotone, not exactly)
        let from = match staircase {
            true => stairs.at(p).saturating_sub(1),
            false => 0,
        };
        for (k, &terms) in TARGET_EXIT_TERMS.iter().enumerate().skip(from) {
            let (model, passes, pending) = fitted(cx, index, terms, budget)?;
            measured += passes;
            fits += 1;
            fits_measured += usize::from(pending.is_none());
            if !within(budget, &model) {
                continue;
            }
            let figure = judge.figure(&model)?;
            if judge.better(figure, reached) {
                reached = figure;
            }
            let bytes = cx.size(&model)?;
            if bytes >= best.as_ref().map_or(smaller_than, |b| b.0) {
                *stairs.at(p) = k;
                if !staircase && k == from {
                    outgrown.push(p);
                }
                break;
            }
            if model.header.exit_terms > 0 && judge.meets(&model)? {
                cx.progress.stage(&format!(
                    "T = {t}, P = {p}, S = {terms}: {bytes} bytes meet the target"
                ));
                best = Some((bytes, model, pending));
                *stairs.at(p) = k;
                break;
            }
        }
    }
    Ok(Found {
        best,
        measured,
        reached,
        fits,
        fits_measured,
    })
}

/// What one fit of a base's search showed.
enum Outcome {
    Meets,
    Misses,
    /// No smaller than the best file so far: its bytes, and the best's.
    Outgrown(u64, u64),
}

/// [`smallest`] for an RMSE or PSNR target. Files grow with T at one P
/// and S, and with S: so where a base of T terms outgrew the best file
/// with `TARGET_EXIT_TERMS[k]` exit terms, a base of more terms at the
/// same P makes a smaller file with fewer exit terms only; where it met
/// the target, with at most as many (files are close to monotone in T,
/// not exactly: on the benchmark T = 5, P = 2, S = 4 was 0.6% smaller
/// than T = 4). The bases of each P are searched fewest terms first, each
/// below that ceiling (also of the bases of lower P: files grow with P),
/// and where it reaches the fewest exit terms the P is done; the lower P
/// first. A base starts at S = 4, or where its P's forecast is
/// calibrated at the exit terms the forecast says meet the target
/// (forecast.rs); up from a file that misses to where the calibrated
/// forecast meets it, down from one that meets while the forecast says
/// the next may; a base whose calibrated forecast misses the target by far
/// is not fitted.
fn forecast_smallest(
    cx: &Ctx<'_>,
    budget: f64,
    bases: &[usize],
    smaller_than: u64,
    mut forecast: Forecast,
) -> Result<Found> {
    let (sw, judge) = (cx.sweep, cx.judge);
    let mut best: Option<(u64, Model, Option<Pending>)> = None;
    let (mut measured, mut reached, mut fits) = (0, judge.worst(), 0);
    let mut fits_measured = 0;
    // the lower P first: its smaller files bound the others' sooner
    let mut degrees: Vec<usize> = bases.iter().map(|&i| sw.params(i).1).collect();
    degrees.sort_unstable();
    degrees.dedup();
    // what each base showed: (T, P, count, met): a base of at least T
    // terms and P makes a smaller file with fewer exit terms only (at the
    // same P, after a file that met the target, with at most as many)
    let mut bounds: Vec<(usize, usize, usize, bool)> = Vec::new();
    for p in degrees {
        let mut at_p: Vec<usize> = bases
            .iter()
            .copied()
            .filter(|&i| sw.params(i).1 == p)
            .collect();
        at_p.sort_by_key(|&i| sw.params(i).0);
        for index in at_p {
            let t = sw.params(index).0;
            let mut ceiling = bounds
                .iter()
                .filter(|b| b.0 <= t && b.1 <= p)
                .map(|b| b.2 + usize::from(b.3 && b.1 == p))
                .fold(TARGET_EXIT_TERMS.len(), usize::min);
            if ceiling == 0 {
                break;
            }
            // a base's forecast (about a third of a fit) is made where it
            // can move the start: where its P's forecasts are calibrated
            // and more than one count is left; else after its first file
            // misses, which calibrates it
            let mut base = match forecast.calibrated(p) && ceiling > 1 {
                true => Some(forecast.base(cx, index)?),
                false => None,
            };
            // a base forecast to miss by far is skipped only where a file
            // meeting the target is known (else it is tried at its most)
            let known = best.is_some() || smaller_than < u64::MAX;
            let mut k = match &base {
                Some(b) => match forecast.start(b, ceiling, known) {
                    Some(k) => k,
                    None => continue,
                },
                None => 0,
            };
            // the counts below `lo` missed the target; `down`: walking down
            let (mut lo, mut down) = (0, false);
            loop {
                let terms = TARGET_EXIT_TERMS[k];
                let (model, passes, pending) = fitted(cx, index, terms, budget)?;
                measured += passes;
                fits += 1;
                fits_measured += usize::from(pending.is_none());
                let (ok, rmse) = (within(budget, &model), model.header.fit.rmse);
                let outcome = if !ok {
                    Outcome::Misses
                } else {
                    let figure = judge.figure(&model)?;
                    if judge.better(figure, reached) {
                        reached = figure;
                    }
                    let bytes = cx.size(&model)?;
                    let bound = best.as_ref().map_or(smaller_than, |b| b.0);
                    if bytes >= bound {
                        Outcome::Outgrown(bytes, bound)
                    } else if model.header.exit_terms > 0 && judge.meets(&model)? {
                        cx.progress.stage(&format!(
                            "T = {t}, P = {p}, S = {terms}: {bytes} bytes meet the target"
                        ));
                        best = Some((bytes, model, pending));
                        Outcome::Meets
                    } else {
                        Outcome::Misses
                    }
                };
                if ok {
                    if base.is_none() && matches!(outcome, Outcome::Misses) && k + 1 < ceiling {
                        base = Some(forecast.base(cx, index)?);
                    }
                    if let Some(b) = &base {
                        forecast.measured(b, k, rmse);
                    }
                }
                match outcome {
                    // up: to where the calibrated forecast meets the target
                    Outcome::Misses if !down => {
                        lo = k + 1;
                        let known = best.is_some() || smaller_than < u64::MAX;
                        k = match &base {
                            Some(b) => match forecast.start(b, ceiling, known) {
                                Some(s) => s.max(lo),
                                None => break,
                            },
                            None => lo,
                        };
                        if k >= ceiling {
                            break;
                        }
                    }
                    Outcome::Meets => {
                        // (with as many exit terms, more Tucker terms may
                        // yet make a smaller file: quantized, files are
                        // not quite monotone in T)
                        ceiling = k + 1;
                        bounds.push((t, p, k, true));
                        // a count below that was not fitted may meet too
                        let may = |b: &_| forecast.may_meet(b, k - 1);
                        if !(k > lo && base.as_ref().is_some_and(may)) {
                            break;
                        }
                        k -= 1;
                        down = true;
                    }
                    Outcome::Outgrown(bytes, bound) => {
                        bounds.push((t, p, k, false));
                        // a count below that was not fitted (the forecast
                        // started or jumped past it) may be smaller and meet
                        // (where, even were the whole file to shrink with
                        // S, it would be under the best: exit terms' bytes
                        // grow about as fast as S, the rest not at all)
                        ceiling = k;
                        let may = |b: &_| forecast.may_meet(b, k - 1);
                        let shrunk = |k: usize| {
                            bytes as f64 * TARGET_EXIT_TERMS[k - 1] as f64
                                / (TARGET_EXIT_TERMS[k] as f64)
                                < bound as f64
                        };
                        if !(k > lo && shrunk(k) && base.as_ref().is_some_and(may)) {
                            break;
                        }
                        k -= 1;
                        down = true;
                    }
                    // walking down: the count above was the fewest that met
                    // (or none below the outgrown one meets)
                    Outcome::Misses => break,
                }
            }
        }
    }
    Ok(Found {
        best,
        measured,
        reached,
        fits,
        fits_measured,
    })
}

/// The paper's choice for an error target, or a smaller file with exit
/// terms that also meets it, from the candidates near the choice.
pub(super) fn smaller(cx: &Ctx<'_>, budget: f64, chosen: Chosen) -> Result<Chosen> {
    let (t0, p0) = (chosen.model.header.terms, chosen.model.header.degree);
    let bytes = cx.size(&chosen.model)?;
    // not the choice's own (T, P): with exit terms its Tucker terms are
    // quantized to at most half the budget (compress.rs, `first_round`),
    // so at least as finely, and the exit terms' sections come on top (on
    // the benchmark T = 1, P = 1: 9 398 bytes, with S = 4 24 776), so
    // that file is not the smaller one
    let near: Vec<usize> = bases(cx, t0, p0, EXIT_GAIN_AT_MOST)
        .into_iter()
        .filter(|&i| cx.sweep.params(i) != (t0, p0))
        .collect();
    let found = smallest(cx, budget, &near, bytes)?;
    let mut best = chosen;
    best.measured += found.measured;
    best.exit_fits += found.fits;
    best.exit_measured += found.fits_measured;
    if let Some((_, model, pending)) = found.best {
        best.exit_measured += usize::from(pending.is_some());
        if let Some(model) = settle(cx, model, pending, (budget, bytes), &mut best.measured)? {
            best.model = model;
        }
    }
    Ok(best)
}

/// An error target no candidate of the paper's model meets: the smallest
/// file with exit terms that does, from the candidates near the most
/// accurate one (for a render target, the best render); `unreachable`
/// (naming what the paper's model and the exit terms reach) if none does.
pub(super) fn choice(cx: &Ctx<'_>, budget: f64, unreachable: Error) -> Result<Chosen> {
    let sw = cx.sweep;
    let most = match cx.renders {
        Some(r) => (0..sw.len()).max_by(|&i, &j| r[i].total_cmp(&r[j])),
        None => (0..sw.len()).min_by(|&i, &j| sw.fit(i).rmse.total_cmp(&sw.fit(j).rmse)),
    }
    .expect("a sweep has candidates");
    // the forecast of the most accurate candidate with the most exit terms
    // (one early basis, no pass) says how far they may reach: the bases as
    // far from the target as that are searched, also where the most
    // accurate one is within the fixed 2× (on a path-traced chessboard it
    // was 1.92× a target of 3.65e-4, the bases of P = 2 and 4 2.2–2.8×, and
    // T = 20, P = 2, S = 6 makes 40 KB where the 2× alone found 130 KB);
    // past 2×, a forecast that does not reach the target refuses it at once
    let mut gain = EXIT_GAIN_AT_MOST;
    let near_enough = reachable(cx, most, gain);
    {
        // (a budget too small for the forecast's sample leaves the refusal
        // as it was)
        let forecast = match Forecast::new(cx, budget).filter(|_| !cx.judge.renders()) {
            Some(f) => match f.base(cx, most) {
                Ok(b) => Some((b, f.target_rmse())),
                Err(Error::Budget { .. }) => None,
                Err(e) => return Err(e),
            },
            None => None,
        };
        let reach = forecast.as_ref().and_then(|(b, x)| {
            let r = *b.rmse.last()?;
            (r <= x * (1.0 + FORECAST_REACH)).then_some(r)
        });
        if let (Some(r), Some((_, x))) = (reach, &forecast) {
            // the bases as far from the target as the forecast's 64 exit
            // terms close (and at least the most accurate one: the 1e-9
            // keeps its own RMSE over the target within the gain once
            // rounded)
            let most_rmse = sw.fit(most).rmse;
            gain = (most_rmse / x).max(most_rmse / r).max(EXIT_GAIN_AT_MOST) * (1.0 + 1e-9);
        } else if near_enough {
            // the fixed gain's bases
        } else if let (Some((b, _)), Error::Option { option, reason }) = (&forecast, &unreachable) {
            let most_terms = TARGET_EXIT_TERMS[TARGET_EXIT_TERMS.len() - 1];
            return Err(Error::Option {
                option: *option,
                reason: format!(
                    "{reason}; exit terms were not tried: with {most_terms} of them the most \
                     accurate candidate is forecast at RMSE about {:.4e}",
                    b.rmse.last().copied().unwrap_or(f64::NAN)
                ),
            });
        }
    }
    if !reachable(cx, most, gain) {
        return Err(match unreachable {
            Error::Option { option, reason } => Error::Option {
                option,
                reason: match cx.goal {
                    Target::RenderPsnr(_) => format!(
                        "{reason}; exit terms were not tried: they raise a candidate's render \
                         PSNR at most about {EXIT_RENDER_GAIN_AT_MOST_DB} dB"
                    ),
                    _ => format!(
                        "{reason}; exit terms were not tried: they lower a candidate's RMSE \
                         at most about {EXIT_GAIN_AT_MOST}×"
                    ),
                },
            },
            other => other,
        });
    }
    let (t0, p0) = sw.params(most);
    // the most accurate first: its file bounds the others' (a render
    // target's bases, fewest terms first, bound themselves; it comes last;
    // an RMSE or PSNR target's search orders the bases itself)
    let mut near: Vec<usize> = bases(cx, t0, p0, gain)
        .into_iter()
        .filter(|&i| i != most)
        .collect();
    match cx.judge.renders() {
        true => near.push(most),
        false => near.insert(0, most),
    }
    let found = smallest(cx, budget, &near, u64::MAX)?;
    let reached = found.reached;
    let mut measured = found.measured;
    if let Some((_, model, pending)) = found.best {
        let settled = usize::from(pending.is_some());
        if let Some(model) = settle(cx, model, pending, (budget, u64::MAX), &mut measured)? {
            return Ok(Chosen {
                model,
                measured,
                encoded: 0,
                exit_fits: found.fits,
                exit_measured: found.fits_measured + settled,
            });
        }
    }
    match unreachable {
        Error::Option { option, reason } => Err(Error::Option {
            option,
            reason: format!(
                "{reason}; with up to {} exit terms the candidates reach {}",
                TARGET_EXIT_TERMS[TARGET_EXIT_TERMS.len() - 1],
                cx.judge.describe(reached)
            ),
        }),
        other => Err(other),
    }
}

/// Whether a candidate with exit terms keeps the quantization budget as
/// a whole (its Tucker terms were quantized to the budget alone: a file is
/// never written over its budget, so one that is not is not chosen).
pub(super) fn within(budget: f64, model: &Model) -> bool {
    model
        .header
        .quantization
        .as_ref()
        .is_none_or(|q| q.added_mse_fraction <= budget)
}
