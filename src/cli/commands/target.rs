//! `compress --target-rmse | --target-psnr | --max-bytes`: the smallest
//! file meeting an error, or the most accurate within a size, chosen among
//! the tucker model's (T, P) (run as a [`pipeline::sweep`]), its exit terms,
//! and plain NMF's ranks, and said what was chosen and why.

use std::fmt;
use std::path::Path;
use std::time::Instant;

use serde::Serialize;
use serde_json::json;

use super::capture::{Converted, convert_for_compress};
use super::sweep::{encode_parallelism, spill_dir};
use super::{Accuracy, compress_options, driver, emit, file_len};
use crate::cli::args::{CompressArgs, TargetArgs};
use crate::cli::bars::rows_bar;
use crate::cli::values::Quantize;
use sssfactor::budget::human;
use sssfactor::dataset::RowSource;
use sssfactor::error::{Error, Result};
use sssfactor::model::{AnyModel, FitStats, Header, Method, Model, NmfModel, Representation};
use sssfactor::pipeline::nmf_fit::{self, Baseline};
use sssfactor::pipeline::sweep::{Sweep, SweepOptions};
use sssfactor::pipeline::target::{self, Target};
use sssfactor::pipeline::{self};
use sssfactor::render::measure;

impl TargetArgs {
    pub fn is_set(&self) -> bool {
        self.target_rmse.is_some() || self.target_psnr.is_some() || self.max_bytes.is_some()
    }
}

/// The target the command line names, checked.
fn target(a: &TargetArgs) -> Result<Target> {
    let bad = |option, reason: &str| Error::Option {
        option,
        reason: reason.into(),
    };
    if let Some(x) = a.target_rmse {
        if !(x.is_finite() && x > 0.0) {
            return Err(bad("--target-rmse", "must be a positive number, e.g. 1e-3"));
        }
        return Ok(Target::Rmse(x));
    }
    if let Some(db) = a.target_psnr {
        if !db.is_finite() {
            return Err(bad("--target-psnr", "must be a number of dB, e.g. 45"));
        }
        return Ok(Target::Psnr(db));
    }
    Ok(Target::MaxBytes(a.max_bytes.expect("a target is set")))
}

/// What a target run tries unless -T and -P say otherwise: every P up to 7
/// and these T, a superset of `sweep`'s default grid (so a target that a
/// default sweep shows reachable is reached, at no more bytes), dense where
/// a term matters most. With -T, every T up to it.
const TARGET_TERMS: [usize; 16] = [1, 2, 3, 4, 5, 6, 7, 8, 10, 12, 15, 20, 25, 30, 35, 40];
const TARGET_MAX_TERMS: usize = 40;
const TARGET_MAX_DEGREE: usize = 7;

/// `compress --target-*`: the candidates in one sweep pass after the
/// solver's, the choice measured exactly in one more, then its model
/// (built from the sweep's spill) written: one pass more than a plain
/// compress.
pub(super) fn compress_to_target(a: &CompressArgs, quiet: bool) -> Result<()> {
    let start = Instant::now();
    let goal = target(&a.target)?;
    if a.resume {
        return Err(Error::Option {
            option: "--resume",
            reason: format!(
                "{} runs are not checkpointed yet: run it again without --resume",
                goal.option()
            ),
        });
    }
    let (max_t, max_p) = (
        a.terms.unwrap_or(TARGET_MAX_TERMS),
        a.degree.unwrap_or(TARGET_MAX_DEGREE),
    );
    if max_t == 0 {
        return Err(Error::Option {
            option: "-T",
            reason: "the largest number of terms tried must be at least 1".into(),
        });
    }
    sssfactor::output::check_destination(&a.output, a.force)?;
    // a capture folder is converted once into a working dataset, removed
    // again unless --keep-dataset (a target run does not resume)
    let capture = if a.input.is_dir() {
        Some(convert_for_compress(a, quiet)?)
    } else {
        None
    };
    let result = target_run(a, quiet, goal, capture.as_ref(), start, (max_t, max_p));
    if let Some(c) = capture.as_ref().filter(|c| !c.keep) {
        let _ = std::fs::remove_file(&c.dataset);
    }
    result
}

/// Plain NMF's ranks a target run tries: where its few codes per light
/// point can make the smallest file (docs/results.md: ranks 1-4 beat the
/// quantized tucker file on the presets at their RMSE, from rank 8 up
/// tucker is as small or smaller), or, with `--method nmf`, up to -T.
const BASELINE_RANKS: [usize; 5] = [1, 2, 4, 8, 16];
/// The largest of [`BASELINE_RANKS`] tried beside tucker.
const RANKS_BESIDE_TUCKER: usize = 4;

/// What a target run chooses among: the tucker model (with its exit
/// terms), and a baseline's ranks up to a largest.
struct Methods {
    tucker: bool,
    baseline: Option<(Baseline, usize)>,
}

impl Methods {
    /// The methods' names, as `methods_tried` lists them.
    fn names(&self) -> Vec<&'static str> {
        let mut names = Vec::new();
        if self.tucker {
            names.push("tucker");
        }
        if let Some((b, _)) = self.baseline {
            names.push(b.name());
        }
        names
    }

    /// `--method` unset: tucker and nmf's low ranks; set: that method
    /// alone (a baseline's ranks up to -T).
    fn of(a: &CompressArgs) -> Self {
        let most = a.terms.unwrap_or(BASELINE_RANKS[BASELINE_RANKS.len() - 1]);
        let alone = |b| Some((b, most));
        match a.method {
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
}

/// The tucker half of a target run: its choice, and what it cost.
struct TuckerRun {
    model: Model,
    stats: TuckerStats,
}

struct TuckerStats {
    /// Passes over the data and bytes read: the sweep's, and one pass per
    /// candidate measured exactly.
    passes: usize,
    bytes_read: u64,
    solver_seconds: f64,
    sweep_seconds: f64,
    candidates: usize,
    encoded: usize,
    measured: usize,
    exit_fits: usize,
}

/// The body of [`compress_to_target`], on an opened input.
fn target_run(
    a: &CompressArgs,
    quiet: bool,
    goal: Target,
    capture: Option<&Converted>,
    start: Instant,
    (max_t, max_p): (usize, usize),
) -> Result<()> {
    let data = driver::compress_input(a, capture)?;
    let bar = rows_bar(quiet || a.json);
    let quantize = a
        .quantize
        .unwrap_or(Quantize::Budget(sssfactor::quant::DEFAULT_BUDGET))
        .budget();
    let methods = Methods::of(a);
    let tucker = if methods.tucker {
        match tucker_choice(a, goal, &data, quantize, (max_t, max_p), &bar) {
            Ok(run) => Some(Ok(run)),
            // no tucker file meets the target: a baseline may
            Err(e @ Error::Option { .. }) if methods.baseline.is_some() => Some(Err(e)),
            Err(e) => return Err(e),
        }
    } else {
        None
    };
    let tucker_bytes = match &tucker {
        Some(Ok(run)) => Some(size_of(a, &run.model)?),
        _ => None,
    };
    let baseline = match methods.baseline {
        Some((method, most)) => {
            let ranks: Vec<usize> = BASELINE_RANKS
                .iter()
                .copied()
                .filter(|&k| k <= most)
                .collect();
            // an error target's tucker file: no larger baseline file can win
            let beat = match goal {
                Target::Rmse(_) | Target::Psnr(_) => tucker_bytes,
                Target::MaxBytes(_) => None,
            };
            let search = BaselineSearch {
                method,
                ranks,
                quantize,
                beat,
            };
            Some(baseline_choice(a, goal, &data, &search, &bar)?)
        }
        None => None,
    };
    let (baseline_passes, baseline_bytes, ranks_tried) =
        baseline.as_ref().map_or((0, 0, Vec::new()), |b| {
            (b.passes, b.bytes_read, b.tried.clone())
        });
    // the better of the two: for an error target the smaller file, for a
    // size the lower error
    let better = |b: &BaselineRun, t: &Model| {
        let rmse = |m: Option<&NmfModel>| m.map_or(f64::INFINITY, |m| m.header.fit.rmse);
        let (br, tr) = (rmse(b.model.as_ref()), t.header.fit.rmse);
        match goal {
            Target::MaxBytes(_) => br < tr,
            _ => {
                let tb = tucker_bytes.expect("a tucker file");
                b.bytes < tb || (b.bytes == tb && br < tr)
            }
        }
    };
    let (mut model, tucker_run, why_method): (AnyModel, _, String) = match (tucker, baseline) {
        (Some(Ok(run)), Some(b @ BaselineRun { model: Some(_), .. })) if better(&b, &run.model) => {
            let b = b.model.expect("matched");
            let why = format!(
                "{} rank {} makes {} than the best tucker one",
                b.header.method.name(),
                b.header.terms,
                match goal {
                    Target::MaxBytes(_) => "a more accurate file within the size",
                    _ => "a smaller file meeting the target",
                }
            );
            (b.into(), Some(run.stats), why)
        }
        (Some(Ok(run)), baseline) => {
            let why = match baseline {
                Some(b) => format!(
                    "the best tucker file beats {}'s ranks tried",
                    b.method.name()
                ),
                None => String::new(),
            };
            (run.model.into(), Some(run.stats), why)
        }
        (tucker, Some(BaselineRun { model: Some(b), .. })) => {
            let why = match tucker {
                Some(_) => match goal {
                    Target::MaxBytes(_) => "no tucker file fits in the size".to_string(),
                    _ => "no tucker file meets the target".to_string(),
                },
                None => String::new(),
            };
            (b.into(), None, why)
        }
        (Some(Err(e)), Some(b)) => return Err(unmet(e, goal, &b)),
        (None, Some(b)) => return Err(unmet(unmet_alone(goal), goal, &b)),
        (Some(Err(e)), None) => return Err(e),
        (None, None) => unreachable!("a target run chooses among some method"),
    };
    let (tucker_passes, tucker_bytes) = tucker_run
        .as_ref()
        .map_or((0, 0), |r| (r.passes, r.bytes_read));
    model.header_mut().passes = tucker_passes + baseline_passes;
    bar.set_message("writing");
    model.save(&a.output, a.force)?;
    bar.finish_and_clear();
    let factored = file_len(&a.output)?;
    // the chosen file's spot render against the data's, as eval reports it
    let spot = measure::builtin("spot").expect("a built-in scene");
    let reference = measure::Reference::new(&data, "spot", &spot)?;
    let (spot_error, spot_image) = reference.render(&model)?;
    let spot_psnr = spot_error.psnr;
    let h = model.header();
    let original = data.shape().f32_bytes();
    let seconds = start.elapsed().as_secs_f64();
    let bytes_read = tucker_bytes + baseline_bytes;
    let summary = TargetSummary {
        input: &a.input,
        output: &a.output,
        shape: h.shape,
        terms: h.terms,
        degree: h.degree,
        exit_terms: h.exit_terms,
        method: h.method,
        solver: &h.solver.name,
        passes: h.passes,
        seconds,
        solver_seconds: tucker_run.as_ref().map_or(0.0, |r| r.solver_seconds),
        sweep_seconds: tucker_run.as_ref().map_or(0.0, |r| r.sweep_seconds),
        bytes_read,
        throughput_gb_s: bytes_read as f64 / seconds.max(1e-9) / 1e9,
        accuracy: Accuracy::of(h, original, factored),
        spot_psnr,
        target: TargetValue {
            option: goal.option(),
            value: match goal {
                Target::Rmse(x) | Target::Psnr(x) => json!(x),
                Target::MaxBytes(b) => json!(b),
            },
        },
        candidates: tucker_run.as_ref().map_or(0, |r| r.candidates),
        candidates_encoded: tucker_run.as_ref().map_or(0, |r| r.encoded),
        candidates_measured_exactly: tucker_run.as_ref().map_or(0, |r| r.measured),
        exit_term_fits: tucker_run.as_ref().map_or(0, |r| r.exit_fits),
        methods_tried: methods.names(),
        ranks_tried,
        why_method,
        max_terms: max_t,
        max_degree: max_p,
        checkpoint: None,
    };
    let label = match h.method {
        Method::Tucker => format!(
            "T={} P={} S={}, {}",
            h.terms,
            h.degree,
            h.exit_terms,
            human(factored)
        ),
        m => format!("{} K={}, {}", m.name(), h.terms, human(factored)),
    };
    super::compress::write_report(
        a,
        &summary,
        &data,
        &model,
        &label,
        Some((&reference, spot_error, spot_image)),
    )?;
    emit(&summary, a.json)?;
    Ok(())
}

/// The tucker model's choice: every (T, P) in one sweep, the choice
/// quantized (or measured exactly), with exit terms for error targets where
/// they meet it or make a smaller file.
fn tucker_choice(
    a: &CompressArgs,
    goal: Target,
    data: &dyn RowSource,
    quantize: Option<f64>,
    (max_t, max_p): (usize, usize),
    bar: &crate::cli::bars::Bar,
) -> Result<TuckerRun> {
    let copts = compress_options(max_t, max_p, a.budget.mem_budget, &a.solver)?;
    let terms: Vec<usize> = match a.terms {
        Some(t) => (1..=t).collect(),
        None => TARGET_TERMS.to_vec(),
    };
    let opts = SweepOptions {
        terms,
        degrees: (0..=max_p).collect(),
        compress: copts.clone(),
        exact: false,
    };
    let spill = spill_dir(&a.output)?;
    let sw = pipeline::sweep::sweep(data, &opts, bar, spill.path())?;
    let parallel = encode_parallelism(&sw, copts.mem_budget);
    // exit terms for error targets, unless --exit-terms 0
    let exit_allowed = a.exit_terms.is_none() && !matches!(goal, Target::MaxBytes(_));
    let chosen = match quantize {
        // a size target: the paper's choice, or a more accurate file of
        // fewer terms and exit terms within the same bytes
        Some(budget) if matches!(goal, Target::MaxBytes(_)) && a.exit_terms.is_none() => {
            let chosen = quantized_choice(a, goal, data, &sw, budget, parallel, bar)?;
            more_accurate_with_exit_terms(a, goal, data, &sw, budget, bar, chosen)?
        }
        Some(budget) => match quantized_choice(a, goal, data, &sw, budget, parallel, bar) {
            // an error target below the paper's model: exit terms on the
            // most accurate candidate
            Err(e @ Error::Option { .. }) if exit_allowed => {
                exit_choice(a, goal, data, &sw, budget, bar, e)?
            }
            Ok(chosen) if exit_allowed => {
                smaller_with_exit_terms(a, goal, data, &sw, budget, bar, chosen)?
            }
            other => other?,
        },
        None => f32_choice(goal, data, &sw, copts.mem_budget, parallel, bar)?,
    };
    let original = data.shape().f32_bytes();
    Ok(TuckerRun {
        model: chosen.model,
        stats: TuckerStats {
            passes: sw.passes + chosen.measured,
            bytes_read: sw.bytes_read + original * chosen.measured as u64,
            solver_seconds: sw.solver_seconds,
            sweep_seconds: sw.pass_seconds,
            candidates: sw.len(),
            encoded: chosen.encoded,
            measured: chosen.measured,
            exit_fits: chosen.exit_fits,
        },
    })
}

/// A baseline's fits for a target: the ranks fitted, with their RMSE and
/// bytes, and the best that meets it (None if none does).
struct BaselineRun {
    method: Baseline,
    model: Option<NmfModel>,
    /// The bytes of `model`'s file.
    bytes: u64,
    tried: Vec<RankTried>,
    passes: usize,
    bytes_read: u64,
}

#[derive(Clone, Debug, Serialize)]
struct RankTried {
    #[serde(rename = "K")]
    rank: usize,
    rmse: f64,
    bytes: u64,
}

/// What [`baseline_choice`] searches: a method's ranks (increasing), the
/// files' quantization budget, and, for an error target, the bytes of the
/// file to beat.
struct BaselineSearch {
    method: Baseline,
    ranks: Vec<usize>,
    quantize: Option<f64>,
    beat: Option<u64>,
}

/// A baseline's rank for a target, by bisection over `ranks` (a file's
/// error falls and its size grows with the rank): for an error target the
/// lowest rank meeting it (the smallest file that does), for a size the
/// highest rank within it (the most accurate). Each probe is one fit,
/// quantized like the file (HALS: one pass per iteration). For an error
/// target, a rank that misses it with a file of `beat` bytes or more ends
/// the search (higher ranks make larger files still).
fn baseline_choice(
    a: &CompressArgs,
    goal: Target,
    data: &dyn RowSource,
    search: &BaselineSearch,
    bar: &crate::cli::bars::Bar,
) -> Result<BaselineRun> {
    let BaselineSearch {
        method,
        ref ranks,
        quantize,
        beat,
    } = *search;
    let mut run = BaselineRun {
        method,
        model: None,
        bytes: 0,
        tried: Vec::new(),
        passes: 0,
        bytes_read: 0,
    };
    let (mut lo, mut hi) = (0, ranks.len());
    while lo < hi {
        let mid = (lo + hi) / 2;
        let k = ranks[mid];
        bar.set_message(format!("{} rank {k}", method.name()));
        let mut opts = super::baseline::nmf_options(method.into(), k, &a.nmf, a.budget.mem_budget);
        opts.quantize = quantize;
        let (model, stats) = nmf_fit::fit(data, &opts, bar)?;
        run.passes += stats.passes;
        run.bytes_read += stats.bytes_read;
        let bytes = size_of(a, &model)?;
        run.tried.push(RankTried {
            rank: k,
            rmse: model.header.fit.rmse,
            bytes,
        });
        let ok = match goal {
            Target::MaxBytes(limit) => bytes <= limit,
            _ => meets(goal, &model.header),
        };
        // error: the first rank that meets it; size: the last that fits
        match (goal, ok) {
            (Target::MaxBytes(_), true) => {
                lo = mid + 1;
                run.model = Some(model);
                run.bytes = bytes;
            }
            (Target::MaxBytes(_), false) => hi = mid,
            (_, true) => {
                hi = mid;
                run.model = Some(model);
                run.bytes = bytes;
            }
            (_, false) if beat.is_some_and(|b| bytes >= b) => break,
            (_, false) => lo = mid + 1,
        }
    }
    Ok(run)
}

/// The bytes `model`'s file takes.
fn size_of<M: Representation>(a: &CompressArgs, model: &M) -> Result<u64> {
    model.encoded_len().map_err(|e| Error::io(&a.output, e))
}

/// A baseline run's error for a target no method met: `tucker`'s message
/// (or the baseline's own) with what the baseline's ranks reached.
fn unmet(tucker: Error, goal: Target, b: &BaselineRun) -> Error {
    let reached = b
        .tried
        .iter()
        .map(|t| match goal {
            Target::MaxBytes(_) => format!("K = {}: {} bytes", t.rank, t.bytes),
            _ => format!("K = {}: RMSE {:.4e}", t.rank, t.rmse),
        })
        .collect::<Vec<_>>()
        .join(", ");
    match tucker {
        Error::Option { option, reason } => Error::Option {
            option,
            reason: format!("{reason}; {} reached {reached}", b.method.name()),
        },
        other => other,
    }
}

/// The error of a baseline-only target run that no rank met.
fn unmet_alone(goal: Target) -> Error {
    Error::Option {
        option: goal.option(),
        reason: match goal {
            Target::MaxBytes(_) => "no rank tried fits in that size".into(),
            _ => "no rank tried reaches it (raise -T)".into(),
        },
    }
}

/// A target run's choice: its model, and how many candidates were
/// measured (one pass each) and encoded to make it.
struct Chosen {
    model: Model,
    measured: usize,
    encoded: usize,
    /// Files with exit terms fitted in the search (each two passes).
    exit_fits: usize,
}

/// The choice among the sweep's f32 candidates. The sweep measured them by
/// their residuals; the choice is measured exactly (one more pass) and,
/// should rounding have put it past an error target, the next candidate is
/// tried.
fn f32_choice(
    goal: Target,
    data: &dyn RowSource,
    sw: &Sweep,
    mem_budget: u64,
    parallel: usize,
    bar: &crate::cli::bars::Bar,
) -> Result<Chosen> {
    let mut excluded = Vec::new();
    let mut encoded = 0;
    loop {
        bar.set_message("choosing");
        let choice = target::choose(sw, goal, parallel, &excluded)?;
        encoded += choice.encoded;
        let mut model = sw.model(choice.index)?;
        bar.set_message("measuring the choice");
        let report =
            pipeline::evaluate(&model, data, sw.bytes(choice.index)?, mem_budget, &[], bar)?;
        let met = match goal {
            Target::Rmse(x) => report.rmse <= x,
            Target::Psnr(db) => report.psnr >= db,
            Target::MaxBytes(_) => true,
        };
        excluded.push(choice.index);
        if met {
            let h = &mut model.header;
            h.fit = FitStats {
                rmse: report.rmse,
                psnr: report.psnr,
                relative_rmse: report.relative_rmse,
                max_abs_err: report.max_abs_err,
                data_max: report.data_max,
                data_rms: report.data_rms,
                zero_rows: h.fit.zero_rows,
            };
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
fn quantized_choice(
    a: &CompressArgs,
    goal: Target,
    data: &dyn RowSource,
    sw: &Sweep,
    budget: f64,
    parallel: usize,
    bar: &crate::cli::bars::Bar,
) -> Result<Chosen> {
    let mut excluded = Vec::new();
    let mut encoded = 0;
    let mut ratio = 4.0f64;
    let mut best: Option<Model> = None;
    loop {
        let tightened = match goal {
            Target::Rmse(x) => Target::Rmse(x / (1.0 + budget).sqrt()),
            Target::Psnr(db) => Target::Psnr(db + 10.0 * (1.0 + budget).log10()),
            Target::MaxBytes(b) => Target::MaxBytes((b as f64 * ratio) as u64),
        };
        bar.set_message("choosing");
        let choice = match target::choose(sw, tightened, parallel, &excluded) {
            Ok(c) => c,
            // a size target with a file already within it: keep that one
            Err(_) if best.is_some() => break,
            Err(e) => return Err(e),
        };
        encoded += choice.encoded;
        bar.set_message("quantizing the choice");
        let model = sw.quantized(choice.index, data, a.budget.mem_budget, budget, bar)?;
        let within = match goal {
            Target::MaxBytes(b) => {
                let bytes = size_of(a, &model)?;
                ratio = sw.bytes(choice.index)? as f64 / bytes.max(1) as f64;
                bytes <= b
            }
            _ => meets(goal, &model.header),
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

/// Exit terms a target run tries on a candidate, in turn (the fewest that
/// meet an error target; as many as fit a size target).
const TARGET_EXIT_TERMS: [usize; 9] = [4, 6, 8, 12, 16, 24, 32, 48, 64];

/// Whether `model` meets an error target (`--max-bytes` is a file's
/// matter, not its header's).
fn meets(goal: Target, header: &Header) -> bool {
    let fit = &header.fit;
    match goal {
        Target::Rmse(x) => fit.rmse <= x,
        Target::Psnr(db) => fit.psnr >= db,
        Target::MaxBytes(_) => unreachable!("error targets only"),
    }
}

/// The sweep's candidates an exit-term search starts from, near a choice
/// of T = `t0` and P = `p0`: at P = min(p0, 4) and at P = 2 (exit terms
/// take over what more colour coefficients would add), every candidate
/// with t0/4 to t0 terms, most terms first; for an error target only
/// those whose own RMSE is within [`EXIT_GAIN_AT_MOST`] of it (no more is
/// asked of exit terms).
fn exit_bases(sw: &Sweep, t0: usize, p0: usize, goal: Target) -> Vec<usize> {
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

/// The most an exit-term search asks exit terms to lower a candidate's
/// RMSE by (measured on the presets: 16 exit terms lower it 1.3–1.8×).
const EXIT_GAIN_AT_MOST: f64 = 2.0;

/// The smallest file with exit terms that meets an error target, from
/// `bases` (each quantized to the Tucker terms' share of the budget, one
/// pass, then the fewest exit terms of [`TARGET_EXIT_TERMS`] that meet
/// the target, two passes each, while the file stays smaller than
/// `smaller_than`); and the lowest RMSE any reached.
#[allow(clippy::too_many_arguments)]
fn smallest_with_exit_terms(
    a: &CompressArgs,
    goal: Target,
    data: &dyn RowSource,
    sw: &Sweep,
    budget: f64,
    bar: &crate::cli::bars::Bar,
    bases: &[usize],
    smaller_than: u64,
) -> Result<ExitFound> {
    let size = |m: &Model| size_of(a, m);
    let mut best: Option<(u64, Model)> = None;
    let (mut measured, mut reached, mut fits) = (0, f64::INFINITY, 0);
    for &index in bases {
        let (t, p) = sw.params(index);
        bar.set_message(format!("T = {t}, P = {p} with exit terms"));
        let share = pipeline::tucker_share(budget);
        let base = sw.quantized(index, data, a.budget.mem_budget, share, bar)?;
        measured += 1;
        reached = reached.min(base.header.fit.rmse);
        let limit = best.as_ref().map_or(smaller_than, |b| b.0);
        if size(&base)? >= limit {
            continue;
        }
        for terms in TARGET_EXIT_TERMS {
            let (model, stats) = with_exit_terms(a, data, &base, terms, budget, bar)?;
            measured += stats.passes;
            fits += 1;
            if !within(budget, &model) {
                continue;
            }
            reached = reached.min(model.header.fit.rmse);
            let bytes = size(&model)?;
            if bytes >= best.as_ref().map_or(smaller_than, |b| b.0) {
                break;
            }
            if model.header.exit_terms > 0 && meets(goal, &model.header) {
                best = Some((bytes, model));
                break;
            }
        }
    }
    Ok(ExitFound {
        best,
        measured,
        reached,
        fits,
    })
}

/// What an exit-term search found: the smallest file meeting the target
/// (with its bytes), the passes it measured, the lowest RMSE reached.
struct ExitFound {
    best: Option<(u64, Model)>,
    measured: usize,
    reached: f64,
    fits: usize,
}

/// The paper's choice for an error target, or a smaller file with exit
/// terms that also meets it, from the candidates near the choice
/// ([`exit_bases`], [`smallest_with_exit_terms`]).
fn smaller_with_exit_terms(
    a: &CompressArgs,
    goal: Target,
    data: &dyn RowSource,
    sw: &Sweep,
    budget: f64,
    bar: &crate::cli::bars::Bar,
    chosen: Chosen,
) -> Result<Chosen> {
    let (t0, p0) = (chosen.model.header.terms, chosen.model.header.degree);
    let bytes = size_of(a, &chosen.model)?;
    let bases = exit_bases(sw, t0, p0, goal);
    let found = smallest_with_exit_terms(a, goal, data, sw, budget, bar, &bases, bytes)?;
    let mut best = chosen;
    best.measured += found.measured;
    best.exit_fits += found.fits;
    if let Some((_, model)) = found.best {
        best.model = model;
    }
    Ok(best)
}

/// The paper's choice for a size target, or a more accurate file within
/// the same bytes with exit terms: the candidates near the choice
/// ([`exit_bases`]), each with the exit terms of [`TARGET_EXIT_TERMS`] in
/// turn while the file stays within the bytes (one pass to quantize a
/// candidate, two per exit-term fit).
fn more_accurate_with_exit_terms(
    a: &CompressArgs,
    goal: Target,
    data: &dyn RowSource,
    sw: &Sweep,
    budget: f64,
    bar: &crate::cli::bars::Bar,
    chosen: Chosen,
) -> Result<Chosen> {
    let Target::MaxBytes(max_bytes) = goal else {
        unreachable!("a size target")
    };
    let size = |m: &Model| size_of(a, m);
    let (t0, p0) = (chosen.model.header.terms, chosen.model.header.degree);
    let mut best = chosen;
    for index in exit_bases(sw, t0, p0, goal) {
        let (t, p) = sw.params(index);
        bar.set_message(format!("T = {t}, P = {p} with exit terms"));
        let share = pipeline::tucker_share(budget);
        let base = sw.quantized(index, data, a.budget.mem_budget, share, bar)?;
        best.measured += 1;
        if size(&base)? > max_bytes {
            continue;
        }
        for terms in TARGET_EXIT_TERMS {
            let (model, stats) = with_exit_terms(a, data, &base, terms, budget, bar)?;
            best.measured += stats.passes;
            best.exit_fits += 1;
            if size(&model)? > max_bytes {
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

/// `base` with `terms` exit terms, u rounded within its share of the
/// quantization `budget` (two passes).
fn with_exit_terms(
    a: &CompressArgs,
    data: &dyn RowSource,
    base: &Model,
    terms: usize,
    budget: f64,
    bar: &crate::cli::bars::Bar,
) -> Result<(Model, pipeline::exit_fit::ExitStats)> {
    pipeline::exit_fit::fit(
        base.clone(),
        data,
        terms,
        Some(budget * pipeline::EXIT_U_SHARE),
        a.budget.mem_budget,
        bar,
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

/// An error target no candidate of the paper's model meets: the smallest
/// file with exit terms that does, from the candidates near the most
/// accurate one ([`exit_bases`], [`smallest_with_exit_terms`]);
/// `unreachable` (naming what the paper's model and the exit terms reach)
/// if none does.
fn exit_choice(
    a: &CompressArgs,
    goal: Target,
    data: &dyn RowSource,
    sw: &Sweep,
    budget: f64,
    bar: &crate::cli::bars::Bar,
    unreachable: Error,
) -> Result<Chosen> {
    let most = (0..sw.len())
        .min_by(|&i, &j| sw.fit(i).rmse.total_cmp(&sw.fit(j).rmse))
        .expect("a sweep has candidates");
    let (t0, p0) = sw.params(most);
    let mut bases = vec![most];
    bases.extend(
        exit_bases(sw, t0, p0, goal)
            .into_iter()
            .filter(|&i| i != most),
    );
    let found = smallest_with_exit_terms(a, goal, data, sw, budget, bar, &bases, u64::MAX)?;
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

/// What `compress --target-*` reports.
#[derive(Serialize)]
struct TargetSummary<'a> {
    input: &'a Path,
    output: &'a Path,
    shape: [u64; 5],
    #[serde(rename = "T")]
    terms: usize,
    #[serde(rename = "P")]
    degree: usize,
    /// S, exit terms the choice holds (0 unless the paper's model could
    /// not meet an error target).
    exit_terms: usize,
    method: Method,
    solver: &'a str,
    passes: usize,
    seconds: f64,
    solver_seconds: f64,
    sweep_seconds: f64,
    bytes_read: u64,
    throughput_gb_s: f64,
    #[serde(flatten)]
    accuracy: Accuracy,
    target: TargetValue,
    candidates: usize,
    candidates_encoded: usize,
    candidates_measured_exactly: usize,
    /// Files with exit terms the search fitted (quantized candidates with
    /// 4 to 64 exit terms, docs/guarantees.md).
    exit_term_fits: usize,
    /// The methods chosen among: tucker (its T, P and exit terms) and nmf
    /// (its ranks), or the one `--method` names.
    methods_tried: Vec<&'static str>,
    /// The baseline's ranks fitted, with their RMSE and bytes.
    ranks_tried: Vec<RankTried>,
    /// Why this method (empty when only one was tried).
    why_method: String,
    /// PSNR (dB) of the chosen file's render under the built-in spot scene
    /// against the data's (as `eval` reports it).
    spot_psnr: f64,
    #[serde(rename = "max_T")]
    max_terms: usize,
    #[serde(rename = "max_P")]
    max_degree: usize,
    /// Target runs are not checkpointed.
    checkpoint: Option<&'a Path>,
}

/// The target given: its option and value.
#[derive(Serialize)]
struct TargetValue {
    option: &'static str,
    value: serde_json::Value,
}

impl fmt::Display for TargetSummary<'_> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let exit = match self.exit_terms {
            0 => String::new(),
            s => format!(", S = {s} exit terms"),
        };
        let chose = match self.method {
            Method::Tucker => format!("T = {}, P = {}{exit}", self.terms, self.degree),
            m => format!("{}, rank K = {}", m.name(), self.terms),
        };
        writeln!(
            f,
            "chose {chose} for {} {}: wrote {} ({})",
            self.target.option,
            self.target.value,
            self.output.display(),
            human(self.accuracy.factored_bytes)
        )?;
        let mut tried = Vec::new();
        if self.candidates > 0 {
            tried.push(format!(
                "{} tucker candidates (T up to {}, P up to {})",
                self.candidates, self.max_terms, self.max_degree
            ));
        }
        if self.exit_term_fits > 0 {
            tried.push(format!("{} with exit terms", self.exit_term_fits));
        }
        if !self.ranks_tried.is_empty() {
            let ranks: Vec<String> = self
                .ranks_tried
                .iter()
                .map(|r| r.rank.to_string())
                .collect();
            let name = self.methods_tried.last().copied().unwrap_or("nmf");
            tried.push(format!("{name} ranks {}", ranks.join(", ")));
        }
        writeln!(
            f,
            "  {} in {} passes over the data, {:.2} s",
            tried.join(" and "),
            self.passes,
            self.seconds
        )?;
        if !self.why_method.is_empty() {
            writeln!(f, "  method: {}", self.why_method)?;
        }
        let why = if self.target.option == "--max-bytes" {
            "the most accurate file within the size"
        } else {
            "the smallest file meeting the target"
        };
        if self.method == Method::Tucker {
            writeln!(
                f,
                "  why: {why}; {} candidates encoded for their size, {} measured exactly \
                 (the choice's error is measured, not estimated)",
                self.candidates_encoded, self.candidates_measured_exactly
            )?;
        } else {
            writeln!(
                f,
                "  why: {why}; {} ranks fitted, each measured exactly",
                self.ranks_tried.len()
            )?;
        }
        write!(f, "{}", self.accuracy)?;
        writeln!(
            f,
            "  spot render: PSNR {:.2} dB against the data's",
            self.spot_psnr
        )
    }
}
