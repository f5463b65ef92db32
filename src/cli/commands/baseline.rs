//! `compress --method peers | nmf`: the baselines as checkpointed fits.

use std::fmt;
use std::path::Path;

use serde::Serialize;

use super::driver::{self, Fit, Written};
use super::{Accuracy, DEFAULT_TERMS, Wrote, emit};
use crate::cli::args::{CompressArgs, NmfArgs, PeersWeight};
use crate::cli::values::Quantize;
use sssfactor::dataset::RowSource;
use sssfactor::error::{Error, Result};
use sssfactor::model::{Method, NmfModel};
use sssfactor::pipeline::nmf_fit::{self, Baseline, NmfOptions, NmfStats};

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

/// `compress --method peers | nmf`: -T is the rank per channel. Checkpoints
/// are taken after HALS iterations (at most one pass is lost to a crash; a
/// signal stops at the end of the pass in progress), and `--resume`
/// continues to the same file.
pub(super) fn compress_baseline(a: &CompressArgs, method: Method, quiet: bool) -> Result<()> {
    let name = method.name();
    if a.degree.is_some() {
        return Err(Error::Option {
            option: "-P",
            reason: format!("--method {name} has no colour polynomial"),
        });
    }
    let opts = NmfOptions {
        quantize: a
            .quantize
            .unwrap_or(Quantize::Budget(sssfactor::quant::DEFAULT_BUDGET))
            .budget(),
        ..nmf_options(
            method,
            a.terms.unwrap_or(DEFAULT_TERMS),
            &a.nmf,
            a.budget.mem_budget,
        )
    };
    let fit = Fit {
        identity: &|data| nmf_fit::identity(data, &opts),
        fit: &|data, progress, ckpt, resume| {
            nmf_fit::fit_resumable(data, &opts, progress, ckpt, resume)
        },
    };
    if let Some(run) = driver::run(a, quiet, fit)? {
        let summary = Summary::new(a, name, &run);
        let label = format!(
            "{name} K={}, {}",
            run.model.header.terms,
            sssfactor::budget::human(run.factored)
        );
        super::compress::write_report(a, &summary, &run.data, &run.model, &label, None)?;
        emit(&summary, a.json)?;
    }
    Ok(())
}

/// What `compress --method peers | nmf` reports.
#[derive(Serialize)]
struct Summary<'a> {
    input: &'a Path,
    output: &'a Path,
    shape: [u64; 5],
    method: Method,
    #[serde(rename = "T")]
    terms: usize,
    #[serde(rename = "K")]
    rank: usize,
    weight_exponent: f64,
    solver: &'static str,
    passes: usize,
    iterations: usize,
    converged: bool,
    seconds: f64,
    bytes_read: u64,
    #[serde(flatten)]
    accuracy: Accuracy,
    /// How w and h were quantized (null: f32 sections).
    quantization: Option<&'a sssfactor::quant::Quantization>,
    checkpoint: Option<&'a Path>,
    resumed: bool,
    checkpoints_written: usize,
    #[serde(skip)]
    name: &'static str,
}

impl<'a> Summary<'a> {
    fn new(a: &'a CompressArgs, name: &'static str, run: &'a Written<NmfModel, NmfStats>) -> Self {
        let (h, stats) = (&run.model.header, &run.stats);
        let info = h.nmf.as_ref().expect("baselines record their fit");
        let original = run.data.shape().f32_bytes();
        Summary {
            input: &a.input,
            output: &a.output,
            shape: h.shape,
            method: h.method,
            terms: h.terms,
            rank: h.terms,
            weight_exponent: info.weight_exponent,
            solver: "hals",
            passes: stats.passes,
            iterations: stats.iterations,
            converged: stats.converged,
            seconds: stats.seconds,
            bytes_read: stats.bytes_read,
            accuracy: Accuracy::of(h, original, run.factored),
            quantization: h.quantization.as_ref(),
            checkpoint: run.ckpt.path(),
            resumed: run.resumed,
            checkpoints_written: run.ckpt.written().0,
            name,
        }
    }
}

impl fmt::Display for Summary<'_> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let wrote = Wrote {
            path: self.output,
            bytes: self.accuracy.factored_bytes,
            shape: None,
        };
        writeln!(f, "{wrote}")?;
        writeln!(
            f,
            "  {}, rank {} per channel: {} HALS iterations ({}), {} passes, {:.2} s",
            self.name,
            self.rank,
            self.iterations,
            if self.converged {
                "converged"
            } else {
                "stopped at --nmf-iterations"
            },
            self.passes,
            self.seconds
        )?;
        write!(f, "{}", self.accuracy)?;
        if let Some(q) = self.quantization {
            writeln!(f, "  {}", super::compress::QuantizedLine(q, 0))?;
        }
        Ok(())
    }
}
