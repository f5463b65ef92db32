//! `compress --method peers | nmf`: the baselines as checkpointed fits.

use std::fmt;

use serde::Serialize;

use super::driver::{self, Written};
use super::job::Job;
use super::summary::{Compressed, Cost, QuantizedLine, emit, write_report};
use sssfactor::dataset::RowSource;
use sssfactor::error::Result;
use sssfactor::model::{Method, NmfModel};
use sssfactor::pipeline::nmf_fit::{NmfOptions, NmfStats};

/// `compress --method peers | nmf`: -T is the rank per channel. Checkpoints
/// are taken after HALS iterations (at most one pass is lost to a crash; a
/// signal stops at the end of the pass in progress), and `--resume`
/// continues to the same file.
pub(super) fn compress_baseline(job: &Job, opts: &NmfOptions) -> Result<()> {
    let name = Method::from(opts.method).name();
    if let Some(run) = driver::run(job, opts)? {
        let summary = Summary::new(job, name, &run);
        let label = format!(
            "{name} K={}, {}",
            run.model.header.terms,
            sssfactor::budget::human(run.factored)
        );
        write_report(job, &summary, &run.data, &run.model, &label, None)?;
        emit(&summary, job.json)?;
    }
    Ok(())
}

/// What `compress --method peers | nmf` reports.
#[derive(Serialize)]
struct Summary<'a> {
    #[serde(flatten)]
    run: Compressed<'a>,
    #[serde(rename = "K")]
    rank: usize,
    weight_exponent: f64,
    iterations: usize,
    converged: bool,
    /// Each channel's HALS iterations on the sketch of the data before
    /// the streamed ones (null: the fit started from the mean row).
    sketch_iterations: Option<&'a [usize]>,
    /// How w and h were quantized (null: f32 sections).
    quantization: Option<&'a sssfactor::model::Quantization>,
    resumed: bool,
    checkpoints_written: usize,
    #[serde(skip)]
    name: &'static str,
}

impl<'a> Summary<'a> {
    fn new(job: &'a Job, name: &'static str, run: &'a Written<NmfModel, NmfStats>) -> Self {
        let (h, stats) = (&run.model.header, &run.stats);
        let info = h.nmf.as_ref().expect("baselines record their fit");
        let original = run.data.shape().f32_bytes();
        let cost = Cost {
            passes: stats.passes,
            seconds: stats.seconds,
            bytes_read: stats.bytes_read,
        };
        Summary {
            run: Compressed::new(
                job,
                h,
                "hals",
                (original, run.factored),
                cost,
                run.ckpt.path(),
            ),
            rank: h.terms,
            weight_exponent: info.weight_exponent,
            iterations: stats.iterations,
            converged: stats.converged,
            sketch_iterations: stats.sketch_iterations.as_deref(),
            quantization: h.quantization.as_ref(),
            resumed: run.resumed,
            checkpoints_written: run.ckpt.written().0,
            name,
        }
    }
}

impl fmt::Display for Summary<'_> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(f, "{}", self.run.wrote())?;
        writeln!(
            f,
            "  {}, rank {} per channel: {}{} HALS iterations ({}), {} passes, {:.2} s",
            self.name,
            self.rank,
            match self.sketch_iterations {
                Some(its) => format!(
                    "{} iterations on a sketch of the data (per channel), then ",
                    its.iter()
                        .map(|i| i.to_string())
                        .collect::<Vec<_>>()
                        .join(", ")
                ),
                None => String::new(),
            },
            self.iterations,
            if self.converged {
                "converged"
            } else {
                "stopped at --nmf-iterations"
            },
            self.run.passes,
            self.run.seconds
        )?;
        write!(f, "{}", self.run.accuracy_line())?;
        if let Some(q) = self.quantization {
            writeln!(f, "  {}", QuantizedLine(q, 0))?;
        }
        Ok(())
    }
}
