//! The tucker model's part of a search: every (T, P) in one sweep, the
//! choice measured exactly (quantized, or re-measured as f32), with exit
//! terms where they meet an error target or make a better file.

use std::path::Path;

use super::choose::choose;
use super::exit;
use super::judge::Judge;
use super::options::{SearchStats, Target, TargetOptions};
use super::stage::{Chosen, Ctx};
use crate::checkpoint::journal::Journal;
use crate::dataset::RowSource;
use crate::error::{Error, Result};
use crate::model::{FitStats, Model};
use crate::pipeline::replay;
use crate::pipeline::sweep::{self, SweepOptions};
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
    let chosen = match opts.compress.quantize {
        // a size target: the paper's choice, or a more accurate file of
        // fewer terms and exit terms within the same bytes
        Some(budget) if !goal.is_error() && opts.exit_terms => {
            let chosen = quantized_choice(&cx, budget, parallel)?;
            exit::more_accurate(&cx, budget, chosen)?
        }
        Some(budget) => match quantized_choice(&cx, budget, parallel) {
            // an error target below the paper's model: exit terms on the
            // most accurate candidate
            Err(e @ Error::Option { .. }) if opts.exit_terms && goal.is_error() => {
                exit::choice(&cx, budget, e)?
            }
            Ok(chosen) if opts.exit_terms && goal.is_error() => exit::smaller(&cx, budget, chosen)?,
            other => other?,
        },
        None => f32_choice(&cx, parallel)?,
    };
    let original = data.shape().f32_bytes();
    Ok(Run {
        model: chosen.model,
        stats: SearchStats {
            passes: sw.passes + chosen.measured,
            bytes_read: sw.bytes_read + original * chosen.measured as u64,
            solver_seconds: sw.solver_seconds,
            sweep_seconds: sw.pass_seconds,
            candidates: sw.len(),
            encoded: chosen.encoded,
            measured: chosen.measured,
            exit_fits: chosen.exit_fits,
            ranks_tried: Vec::new(),
            ranks_ruled_out: Vec::new(),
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
    let mut best: Option<Model> = None;
    loop {
        let tightened = match goal {
            Target::Rmse(x) => Target::Rmse(x / (1.0 + budget).sqrt()),
            Target::Psnr(db) => Target::Psnr(db + 10.0 * (1.0 + budget).log10()),
            Target::RenderPsnr(db) => Target::RenderPsnr(db + 10.0 * (1.0 + budget).log10()),
            Target::MaxBytes(b) => Target::MaxBytes((b as f64 * ratio) as u64),
        };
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
        cx.progress.stage("quantizing the choice");
        let (t, p) = sw.params(choice.index);
        let key = format!("T = {t}, P = {p} quantized within {budget}");
        let (model, _) = replay::tucker(cx.journal, &key, sw.original_bytes, || {
            let model = sw.quantized(choice.index, cx.data, cx.mem_budget, budget, cx.progress)?;
            Ok((model, 1))
        })?;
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
        if within && best.as_ref().is_none_or(|m| m.header.fit.rmse > rmse) {
            best = Some(model);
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
    Ok(Chosen {
        model: best.expect("the loop ends with a file"),
        measured: excluded.len(),
        encoded,
        exit_fits: 0,
    })
}
