//! A `compress` command line turned once into a typed job: every check and
//! default of the compress family applied here, in the order a user meets
//! them, so the driver, the capture conversion, the methods and the target
//! search each take only what they need and never see clap's struct.
//!
//! A job is three things: the **input** (a dataset, or a capture folder
//! converted first into a working dataset), the run's **paths** (output,
//! checkpoint, working dataset, report), and the **plan** (the tucker model,
//! a baseline method, or a target search).

use std::path::{Path, PathBuf};
use std::time::Duration;

use crate::cli::args::{CompressArgs, InputLayout, NmfArgs, PeersWeight, SolverArgs, TargetArgs};
use crate::cli::values::Quantize;
use sssfactor::capture::OnBadImage;
use sssfactor::error::{Error, Result, Setting};
use sssfactor::model::Method;
use sssfactor::pipeline::CompressOptions;
use sssfactor::pipeline::nmf_fit::{Baseline, NmfOptions};
use sssfactor::pipeline::target::{self, Target, TargetOptions};
use sssfactor::solve::BlockOptions;
use sssfactor::solve::rank1::Rank1Options;

/// What a compress run does.
pub(super) enum Plan {
    /// The paper's model (with `exit_terms` exit terms).
    Tucker(CompressOptions),
    /// `--method peers | nmf`.
    Baseline(NmfOptions),
    /// `--target-rmse | --target-psnr | --target-render-psnr | --max-bytes`.
    Target(Box<TargetOptions>),
}

/// Where a run reads and writes.
pub(super) struct RunPaths {
    pub output: PathBuf,
    /// --checkpoint, or OUTPUT.ckpt (named even with --no-checkpoint: an
    /// earlier run's file there is still refused or finished).
    pub checkpoint: PathBuf,
    /// Whether the run keeps a checkpoint (not --no-checkpoint).
    pub checkpointing: bool,
    /// A capture folder's working dataset: --keep-dataset PATH (kept), or
    /// OUTPUT.dataset.npy (removed when the run succeeds).
    pub dataset: PathBuf,
    pub keep_dataset: bool,
    /// --report.
    pub report: Option<PathBuf>,
}

/// A compress run, checked.
pub(super) struct Job {
    pub input: PathBuf,
    pub layout: InputLayout,
    pub on_bad_image: OnBadImage,
    pub paths: RunPaths,
    pub plan: Plan,
    pub mem_budget: u64,
    pub checkpoint_every: Duration,
    pub resume: bool,
    pub force: bool,
    pub json: bool,
    /// -q (see [`Job::silent`]).
    pub quiet: bool,
}

impl Job {
    /// Checks `a` and applies every default once.
    pub fn new(a: &CompressArgs, quiet: bool) -> Result<Job> {
        if let Some(path) = &a.report {
            sssfactor::output::check_destination(path, a.force)?;
        }
        let exit_terms = a.exit_terms.unwrap_or(0);
        let method = a.method.unwrap_or(Method::Tucker);
        let targeted = a.target.is_set();
        if exit_terms > 0 && (method != Method::Tucker || targeted) {
            return Err(Error::Option {
                option: Setting::Caller("--exit-terms"),
                reason: "exit terms extend the tucker model at a given -T, -P (not --method \
                         peers/nmf); with a --target-* the run chooses them (0 keeps the paper's \
                         model)"
                    .into(),
            });
        }
        if a.max_abs_error.is_some() && (method != Method::Tucker || targeted) {
            return Err(Error::Option {
                option: Setting::MaxAbsError,
                reason: "a correction layer extends the tucker model at a given -T, -P, \
                         --exit-terms (not --method peers/nmf, nor a --target-* yet)"
                    .into(),
            });
        }
        if method != Method::Tucker && a.degree.is_some() {
            return Err(Error::Option {
                option: Setting::Degree,
                reason: format!("--method {} has no colour polynomial", method.name()),
            });
        }
        let quantize = a
            .quantize
            .unwrap_or(Quantize::Budget(sssfactor::quant::DEFAULT_BUDGET))
            .budget();
        let mem_budget = a.budget.mem_budget;
        let plan = if targeted {
            Plan::Target(Box::new(target_options(a, quantize)?))
        } else if method != Method::Tucker {
            Plan::Baseline(NmfOptions {
                quantize,
                ..nmf_options(method, a.terms.unwrap_or(DEFAULT_TERMS), &a.nmf, mem_budget)
            })
        } else {
            Plan::Tucker(CompressOptions {
                quantize,
                exit_terms: a.exit_terms.unwrap_or(DEFAULT_EXIT_TERMS),
                max_abs_error: a.max_abs_error,
                // the model's size is the run's to choose unless given
                shrink_model: a.terms.is_none() && a.degree.is_none() && a.exit_terms.is_none(),
                ..compress_options(
                    a.terms.unwrap_or(DEFAULT_TERMS),
                    a.degree.unwrap_or(DEFAULT_DEGREE),
                    mem_budget,
                    &a.solver,
                )?
            })
        };
        let paths = RunPaths::of(a);
        if let Some(report) = &paths.report {
            for (name, other) in [("-o", &paths.output), ("--checkpoint", &paths.checkpoint)] {
                if sssfactor::output::same_destination(other, report) {
                    return Err(Error::OutputTwice {
                        path: report.clone(),
                        first: name.into(),
                        second: "--report".into(),
                    });
                }
            }
        }
        Ok(Job {
            input: a.input.clone(),
            layout: a.input_layout.clone(),
            on_bad_image: a.capture.on_bad_image,
            paths,
            plan,
            mem_budget,
            checkpoint_every: a.checkpoint_every,
            resume: a.resume,
            force: a.force,
            json: a.json,
            quiet,
        })
    }

    /// No progress bars (-q, or --json).
    pub fn silent(&self) -> bool {
        self.quiet || self.json
    }

    /// The input is a capture folder (converted first).
    pub fn is_capture(&self) -> bool {
        self.input.is_dir()
    }
}

impl RunPaths {
    fn of(a: &CompressArgs) -> Self {
        let with = |suffix: &str| {
            let mut name = a.output.as_os_str().to_owned();
            name.push(suffix);
            PathBuf::from(name)
        };
        let (dataset, keep_dataset) = match &a.keep_dataset {
            Some(p) => (p.clone(), true),
            None => (with(".dataset.npy"), false),
        };
        RunPaths {
            output: a.output.clone(),
            checkpoint: a.checkpoint.clone().unwrap_or_else(|| with(".ckpt")),
            checkpointing: !a.no_checkpoint,
            dataset,
            keep_dataset,
            report: a.report.clone(),
        }
    }

    /// The checkpoint, where the run keeps one.
    pub fn checkpoint(&self) -> Option<&Path> {
        Some(self.checkpoint.as_path()).filter(|_| self.checkpointing)
    }
}

/// The search a `--target-*` command line asks for, checked.
fn target_options(a: &CompressArgs, quantize: Option<f64>) -> Result<TargetOptions> {
    let goal = target_of(&a.target)?;
    if a.terms == Some(0) {
        return Err(Error::Option {
            option: Setting::Terms,
            reason: "the largest number of terms tried must be at least 1".into(),
        });
    }
    let (max_t, max_p) = (
        a.terms.unwrap_or(target::TARGET_MAX_TERMS),
        a.degree.unwrap_or(target::TARGET_MAX_DEGREE),
    );
    let compress = CompressOptions {
        quantize,
        ..compress_options(max_t, max_p, a.budget.mem_budget, &a.solver)?
    };
    let nmf = nmf_options(Method::Nmf, 1, &a.nmf, a.budget.mem_budget);
    let mut opts = TargetOptions::new(goal, a.method, (a.terms, a.degree), compress, nmf);
    // --exit-terms 0 keeps the paper's model (and no correction layer)
    opts.exit_terms = a.exit_terms.is_none();
    opts.correction = a.exit_terms.is_none() && !a.no_correction;
    opts.sweep_rows = a.sweep_rows;
    if let Some(scene) = &a.scene {
        let mut named = sssfactor::render::measure::scenes(std::slice::from_ref(scene))?;
        opts.scene = named.pop().expect("one scene named");
    }
    Ok(opts)
}

/// The target the command line names, checked.
fn target_of(a: &TargetArgs) -> Result<Target> {
    let bad = |option, reason: &str| Error::Option {
        option,
        reason: reason.into(),
    };
    if let Some(x) = a.target_rmse {
        if !(x.is_finite() && x > 0.0) {
            return Err(bad(
                Setting::TargetRmse,
                "must be a positive number, e.g. 1e-3",
            ));
        }
        return Ok(Target::Rmse(x));
    }
    if let Some(db) = a.target_psnr {
        if !db.is_finite() {
            return Err(bad(Setting::TargetPsnr, "must be a number of dB, e.g. 45"));
        }
        return Ok(Target::Psnr(db));
    }
    if let Some(db) = a.target_render_psnr {
        if !db.is_finite() {
            return Err(bad(
                Setting::TargetRenderPsnr,
                "must be a number of dB, e.g. 50",
            ));
        }
        return Ok(Target::RenderPsnr(db));
    }
    Ok(Target::MaxBytes(a.max_bytes.expect("a target is set")))
}

/// A baseline fit's options from the command line's NMF flags.
pub(super) fn nmf_options(method: Method, rank: usize, a: &NmfArgs, mem_budget: u64) -> NmfOptions {
    NmfOptions {
        method: if method == Method::Peers {
            Baseline::Peers
        } else {
            Baseline::Nmf
        },
        rank,
        weight_exponent: match a.peers_weight {
            PeersWeight::None => 0.0,
            PeersWeight::Profile => 1.0,
            PeersWeight::Profile2 => 2.0,
        },
        tolerance: a.nmf_tolerance,
        max_iterations: a.nmf_iterations,
        mem_budget,
        ..Default::default()
    }
}

/// compress's -T, -P and --exit-terms when not given: on the size-error
/// front of every (T, P, S) the target modes build, and sharp under a
/// spot light. On the presets (chessboard4, marble, veined-marble, 64²)
/// `--target-rmse` at this file's RMSE writes a file 0.98–1.03 times its
/// size, where the paper's T = 15, P = 4 is met by files 0.51–0.71 times
/// its; the spot render is 48–54 dB against 35–40 (docs/accuracy.md).
pub(crate) const DEFAULT_TERMS: usize = 15;

pub(crate) const DEFAULT_DEGREE: usize = 2;

pub(crate) const DEFAULT_EXIT_TERMS: usize = 8;

/// The library's options for the command line's -T, -P, budget and solver.
pub(crate) fn compress_options(
    terms: usize,
    degree: usize,
    mem_budget: u64,
    s: &SolverArgs,
) -> Result<CompressOptions> {
    Ok(CompressOptions {
        terms,
        degree,
        mem_budget,
        shift: s.shift,
        solver: s.solver,
        rank1: Rank1Options {
            tolerance: s.tolerance,
            max_iterations: s.max_iterations,
            seed: s.seed,
        },
        subspace: BlockOptions {
            oversampling: s.oversampling,
            seed: s.seed,
            ..Default::default()
        },
        quantize: None,
        exit_terms: 0,
        max_abs_error: None,
        shrink_model: false,
    })
}
