//! The tucker model's part of a search: every (T, P) in one sweep, the
//! choice measured exactly (quantized, or re-measured as f32), with exit
//! terms where they meet an error target or make a better file.

use std::path::Path;

use super::choose::choose;
use super::judge::Judge;
use super::options::{SearchStats, Target, TargetOptions};
use super::stage::{Chosen, Ctx};
use super::{exit, exit_size};
use crate::checkpoint::journal::Journal;
use crate::dataset::RowSource;
use crate::error::{Error, Result};
use crate::model::{FitStats, Model};
use crate::pipeline::replay;
use crate::pipeline::sweep::{self, SampleRows, SweepOptions};
use crate::pipeline::{CompressOptions, evaluate};
use crate::progress::Progress;

/// The tucker half of a search: its choice, and what it cost.
pub(super) struct Run {
    pub model: Model,
    pub stats: SearchStats,
}

/// The tucker model's choice: every (T, P) in one sweep, the choice
/// quantized (or measured exactly), with exit terms for error targets where
/// they meet it or make a smaller file, and for a size where they make a
/// more accurate one.
pub(super) fn choice(
    data: &dyn RowSource,
    opts: &TargetOptions,
    judge: &Judge,
    spill: &Path,
    progress: &dyn Progress,
    journal: &Journal,
) -> Result<Run> {
    let copts = CompressOptions {
        quantize: None,
        exit_terms: 0,
        ..opts.compress.clone()
    };
    let sweep_opts = SweepOptions {
        terms: opts.terms.clone(),
        degrees: (0..=copts.degree).collect(),
        compress: copts.clone(),
        exact: false,
        // the candidates' errors and sizes on a sample of rows where the
        // choice is fitted again (a quantized file's fitting pass measures
        // it); an f32 choice and a render target's candidates need their
        // whole models
        rows: match opts.compress.quantize.is_some() && !judge.renders() {
            true => opts.sweep_rows,
            false => SampleRows::Every,
        },
    };
    // not a step of the journal: it is done again on resume (its spill is
    // the size of many files), each fit after it read back
    let sw = sweep::sweep_stopped_by(data, &sweep_opts, progress, spill, &journal.inner())?;
    let parallel = sw.encode_parallelism(copts.mem_budget);
    let goal = opts.target;
    // a render target: every candidate's render (its lit rows
    // reconstructed; no pass over the data)
    let renders = if judge.renders() {
        progress.stage(&format!("rendering {} candidates", sw.len()));
        let mut psnr = Vec::with_capacity(sw.len());
        for i in 0..sw.len() {
            psnr.push(judge.render_psnr(&sw.model(i)?)?);
        }
        Some(psnr)
    } else {
        None
    };
    let cx = Ctx {
        data,
        sweep: &sw,
        goal,
        judge,
        renders: renders.as_deref(),
        mem_budget: copts.mem_budget,
        spill,
        progress,
        journal,
    };
    // the choice without exit terms, then exit terms on candidates near it
    let start = std::time::Instant::now();
    let exit_terms = opts.exit_terms && opts.compress.quantize.is_some();
    let first = match opts.compress.quantize {
        Some(budget) => quantized_choice(&cx, budget, parallel),
        None => f32_choice(&cx, parallel),
    };
    let choice_seconds = start.elapsed().as_secs_f64();
    let start = std::time::Instant::now();
    let chosen = match (opts.compress.quantize, first) {
        // a size target: the paper's choice, or a more accurate file of
        // fewer terms and exit terms within the same bytes
        (Some(budget), Ok(chosen)) if exit_terms && !goal.is_error() => {
            exit_size::more_accurate(&cx, budget, chosen)?
        }
        // an error target: a smaller file with exit terms
        (Some(budget), Ok(chosen)) if exit_terms => exit::smaller(&cx, budget, chosen)?,
        // an error target below the paper's model: exit terms on the most
        // accurate candidate
        (Some(budget), Err(e @ Error::Option { .. })) if exit_terms && goal.is_error() => {
            exit::choice(&cx, budget, e)?
        }
        (_, other) => other?,
    };
    let exit_seconds = start.elapsed().as_secs_f64();
    let original = data.shape().f32_bytes();
    Ok(Run {
        model: chosen.model,
        stats: SearchStats {
            passes: sw.passes + chosen.measured,
            bytes_read: sw.bytes_read + original * chosen.measured as u64,
            solver_seconds: sw.solver_seconds,
            sweep_seconds: sw.pass_seconds,
            sweep_rows: sw.sample().len(),
            choice_seconds,
            exit_seconds,
            baseline_seconds: 0.0,
            correction_seconds: 0.0,
            correction_passes: 0,
            correction_sample_rows: None,
            candidates: sw.len(),
            encoded: chosen.encoded,
            measured: chosen.measured,
            exit_fits: chosen.exit_fits,
            exit_measured: chosen.exit_measured,
            ranks_tried: Vec::new(),
            ranks_ruled_out: Vec::new(),
            ranks_sampled: Vec::new(),
        },
    })
}

/// The choice among the sweep's f32 candidates. The sweep measured them by
/// their residuals; the choice is measured exactly (one more pass) and,
/// should rounding have put it past an error target, the next candidate is
/// tried.
fn f32_choice(cx: &Ctx<'_>, parallel: usize) -> Result<Chosen> {
    let (sw, goal) = (cx.sweep, cx.goal);
    let mut excluded = Vec::new();
    let mut encoded = 0;
    loop {
        cx.progress.stage("choosing");
        let choice = choose(sw, goal, cx.renders, parallel, &excluded)?;
        encoded += choice.encoded;
        let mut model = sw.model(choice.index)?;
        cx.progress.stage("measuring the choice");
        let report = evaluate(
            &model,
            cx.data,
            sw.bytes(choice.index)?,
            cx.mem_budget,
            &[],
            cx.progress,
        )?;
        let met = match goal {
            Target::Rmse(x) => report.accuracy.rmse <= x,
            Target::Psnr(db) => report.accuracy.psnr >= db,
            // the render is the model's own, exact
            Target::RenderPsnr(_) => cx.judge.meets(&model)?,
            Target::MaxBytes(_) => true,
        };
        excluded.push(choice.index);
        if met {
            let h = &mut model.header;
            h.fit = FitStats::measured(
                report.accuracy,
                report.data_max,
                report.data_rms,
                h.fit.zero_rows,
            );
            return Ok(Chosen {
                model,
                measured: excluded.len(),
                encoded,
                exit_fits: 0,
                exit_measured: 0,
            });
        }
    }
}

/// The choice written as a quantized file. The sweep's candidates are f32
/// files; a quantized one of the same (T, P) has an MSE at most
/// (1 + budget) times as large, and is several times smaller. So the
/// choice is made on the sweep against the target tightened by that
/// factor (for a size, loosened by the ratio of f32 to quantized bytes, 4
/// at first, then as measured), the chosen candidate is quantized (one
/// fitting pass, which measures its error), and a candidate that misses is
/// excluded and the next tried.
fn quantized_choice(cx: &Ctx<'_>, budget: f64, parallel: usize) -> Result<Chosen> {
    let (sw, goal) = (cx.sweep, cx.goal);
    let mut excluded = Vec::new();
    let mut encoded = 0;
    let mut ratio = 4.0f64;
    let mut best: Option<(usize, Model)> = None;
    let quantized = |index: usize| -> Result<Model> {
        cx.progress.stage("quantizing the choice");
        let (t, p) = sw.params(index);
        let key = format!("T = {t}, P = {p} quantized within {budget}");
        let (model, _) = replay::tucker(cx.journal, &key, sw.original_bytes, || {
            let model = sw.quantized(index, cx.data, cx.mem_budget, budget, cx.progress)?;
            Ok((model, 1))
        })?;
        Ok(model)
    };
    let tighten = |ratio: f64| match goal {
        Target::Rmse(x) => Target::Rmse(x / (1.0 + budget).sqrt()),
        Target::Psnr(db) => Target::Psnr(db + 10.0 * (1.0 + budget).log10()),
        Target::RenderPsnr(db) => Target::RenderPsnr(db + 10.0 * (1.0 + budget).log10()),
        Target::MaxBytes(b) => Target::MaxBytes((b as f64 * ratio) as u64),
    };
    loop {
        let tightened = tighten(ratio);
        cx.progress.stage("choosing");
        let choice = match choose(sw, tightened, cx.renders, parallel, &excluded) {
            Ok(c) => c,
            // a size target with a file already within it: keep that one
            Err(_) if best.is_some() => break,
            // the choice was made against the f32 sizes, `ratio` times
            // the quantized ones: say the size asked for
            Err(Error::Option { option, reason }) => {
                let reason = match (goal, tightened) {
                    (Target::MaxBytes(b), Target::MaxBytes(t)) => reason.replacen(
                        &format!("fits in {t} bytes: the smallest, "),
                        &format!(
                            "fits in {b} bytes (the sizes here are f32 files', about \
                             {ratio:.1} times a quantized file's): the smallest, "
                        ),
                        1,
                    ),
                    _ => reason,
                };
                return Err(Error::Option { option, reason });
            }
            Err(e) => return Err(e),
        };
        encoded += choice.encoded;
        let model = quantized(choice.index)?;
        let within = match goal {
            Target::MaxBytes(b) => {
                let bytes = cx.size(&model)?;
                ratio = sw.bytes(choice.index)? as f64 / bytes.max(1) as f64;
                bytes <= b
            }
            _ => cx.judge.meets(&model)?,
        };
        excluded.push(choice.index);
        let rmse = model.header.fit.rmse;
        if within && best.as_ref().is_none_or(|(_, m)| m.header.fit.rmse > rmse) {
            best = Some((choice.index, model));
        }
        // an error target: the first file meeting it; a size: a file within
        // it and one more try, at the measured ratio, for a more accurate one
        let enough = match goal {
            Target::MaxBytes(_) => best.is_some() && excluded.len() >= 2,
            _ => best.is_some(),
        };
        if enough {
            break;
        }
    }
    let (index, mut model) = best.expect("the loop ends with a file");
    // a sample's estimates decide to within their spread: the smaller
    // candidates that may meet the target after all are fitted too, the
    // smallest first
    if !sw.sample().is_all() && goal.is_error() {
        // (an error target's tightening does not depend on the ratio)
        let tightened = tighten(ratio);
        let might_meet = |i: usize| {
            let fit = sw.fit(i);
            let limit = match tightened {
                Target::Rmse(x) => x,
                // the RMSE a PSNR asks for, from the candidate's own peak
                Target::Psnr(db) => fit.rmse * 10f64.powf((fit.psnr - db) / 20.0),
                _ => return false,
            };
            sw.rmse_within(i, SAMPLE_SPREAD).0 <= limit
        };
        // at each P, the candidates of fewer terms than the first the
        // estimates say meets the target that may meet it too (of one P,
        // files grow with T)
        let mut maybe: Vec<usize> = Vec::new();
        let mut degrees: Vec<usize> = (0..sw.len()).map(|i| sw.params(i).1).collect();
        degrees.sort_unstable();
        degrees.dedup();
        for p in degrees {
            let mut at_p: Vec<usize> = (0..sw.len()).filter(|&i| sw.params(i).1 == p).collect();
            at_p.sort_by_key(|&i| sw.params(i).0);
            let estimated = |i: usize| match tightened {
                Target::Rmse(x) => sw.fit(i).rmse <= x,
                Target::Psnr(db) => sw.fit(i).psnr >= db,
                _ => true,
            };
            maybe.extend(
                at_p.into_iter()
                    .take_while(|&i| !estimated(i))
                    .filter(|&i| !excluded.contains(&i) && might_meet(i)),
            );
        }
        sw.measure_bytes(&maybe, parallel)?;
        encoded += maybe.len();
        let chosen_bytes = sw.bytes(index)?;
        maybe.retain(|&i| sw.bytes(i).is_ok_and(|b| b < chosen_bytes));
        maybe.sort_by_key(|&i| (sw.bytes(i).unwrap_or(u64::MAX), i));
        let bytes = cx.size(&model)?;
        for i in maybe.into_iter().take(AMBIGUOUS_FITS) {
            let other = quantized(i)?;
            excluded.push(i);
            if cx.judge.meets(&other)? && cx.size(&other)? < bytes {
                model = other;
                break;
            }
        }
    }
    Ok(Chosen {
        model,
        measured: excluded.len(),
        encoded,
        exit_fits: 0,
        exit_measured: 0,
    })
}

/// Standard errors of a sampled candidate's estimate within which it may
/// still meet a target it seems to miss.
const SAMPLE_SPREAD: f64 = 3.0;

/// The most candidates a sample's spread leaves in doubt that are fitted.
const AMBIGUOUS_FITS: usize = 2;
