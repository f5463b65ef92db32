//! `compress --method peers | nmf`, and `compare-methods`.

use std::fmt;
use std::path::Path;
use std::time::Instant;

use serde::Serialize;
use serde_json::json;

use super::driver::{self, Fit, Written};
use super::{Accuracy, DEFAULT_TERMS, compress_options, emit, open_input, print_json};
use crate::cli::args::{CompareMethodsArgs, CompressArgs, NmfArgs, PeersWeight};
use crate::cli::bars::rows_bar;
use sssfactor::budget::human;
use sssfactor::checkpoint::{Checkpointer, Resume};
use sssfactor::dataset::RowSource;
use sssfactor::error::{Error, Result};
use sssfactor::model::Representation;
use sssfactor::model::{Method, NmfModel};
use sssfactor::pipeline::compare::{self, MethodPoint};
use sssfactor::pipeline::nmf_fit::{self, Baseline, NmfOptions, NmfStats};
use sssfactor::pipeline::{self, Identity};
use sssfactor::progress::Progress;

fn nmf_options(method: Method, rank: usize, a: &NmfArgs, mem_budget: u64) -> NmfOptions {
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
pub(super) fn compress_baseline(a: &CompressArgs, quiet: bool) -> Result<()> {
    let name = a.method.name();
    if a.degree.is_some() {
        return Err(Error::Option {
            option: "-P",
            reason: format!("--method {name} has no colour polynomial"),
        });
    }
    let opts = nmf_options(
        a.method,
        a.terms.unwrap_or(DEFAULT_TERMS),
        &a.nmf,
        a.budget.mem_budget,
    );
    if let Some(run) = driver::run(a, quiet, &Hals(opts))? {
        emit(&Summary::new(a, name, &run), a.json);
    }
    Ok(())
}

/// A baseline as a checkpointed fit.
struct Hals(NmfOptions);

impl Fit for Hals {
    type Model = NmfModel;
    type Stats = NmfStats;
    fn identity(&self, data: &dyn RowSource) -> Identity {
        nmf_fit::identity(data, &self.0)
    }
    fn fit(
        &self,
        data: &dyn RowSource,
        progress: &dyn Progress,
        ckpt: &Checkpointer,
        resume: Option<Resume>,
    ) -> Result<(NmfModel, NmfStats)> {
        nmf_fit::fit_resumable(data, &self.0, progress, ckpt, resume)
    }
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
            checkpoint: run.ckpt.path(),
            resumed: run.resumed,
            checkpoints_written: run.ckpt.written().0,
            name,
        }
    }
}

impl fmt::Display for Summary<'_> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(
            f,
            "wrote {} ({})",
            self.output.display(),
            human(self.accuracy.factored_bytes)
        )?;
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
        write!(f, "{}", self.accuracy)
    }
}

/// Bytes, error and times of one model.
fn point<M: Representation>(
    model: &M,
    method: &str,
    params: serde_json::Value,
    label: String,
    compress_seconds: f64,
    passes: usize,
    repeats: usize,
) -> Result<MethodPoint> {
    let fit = &model.header().fit;
    Ok(MethodPoint {
        method: method.into(),
        params,
        label,
        bytes: model
            .encoded_len()
            .map_err(|e| Error::Plot(e.to_string()))?,
        rmse: fit.rmse,
        psnr: fit.psnr,
        relative_rmse: fit.relative_rmse,
        compress_seconds,
        decode_seconds: compare::decode_seconds(model, repeats),
        albedo_seconds: compare::albedo_seconds(model, repeats),
        passes,
    })
}

pub(super) fn compare_methods(a: &CompareMethodsArgs, quiet: bool) -> Result<()> {
    let start = Instant::now();
    let data = open_input(&a.input, &a.input_layout)?;
    let budget = a.budget.mem_budget;
    let dir = &a.output;
    std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?;
    let files = ["tables.md", "compare.json"].map(|f| dir.join(f));
    for f in files
        .iter()
        .cloned()
        .chain(["png", "svg"].map(|e| dir.join("rmse_vs_bytes").with_extension(e)))
    {
        sssfactor::output::check_destination(&f, a.force)?;
    }
    if let Some(bad) = a.ranks.iter().find(|&&k| k == 0 || k > 1000) {
        return Err(Error::Option {
            option: "--ranks",
            reason: format!("{bad}: each rank per channel must be between 1 and 1000"),
        });
    }
    if let Some(bad) = a.terms.iter().find(|&&t| t == 0) {
        return Err(Error::Option {
            option: "-T",
            reason: format!("{bad}: each number of terms must be at least 1"),
        });
    }
    let mut methods: Vec<Method> = Vec::new();
    for m in &a.methods {
        if !methods.contains(m) {
            methods.push(*m);
        }
    }
    let names: Vec<String> = methods.iter().map(|m| m.name().to_string()).collect();
    let bar = rows_bar(quiet || a.json);
    let mut points = Vec::new();
    for &m in &methods {
        match m {
            Method::Tucker => {
                let solver = crate::cli::args::SolverArgs {
                    solver: sssfactor::solve::Solver::Auto,
                    oversampling: 10,
                    tolerance: 1e-6,
                    max_iterations: 300,
                    seed: 0,
                    shift: Default::default(),
                };
                for &t in &a.terms {
                    for &p in &a.degrees {
                        let opts = compress_options(t, p, a.budget.mem_budget, &solver)?;
                        let (model, stats) = pipeline::compress(&data, &opts, &bar)?;
                        points.push(point(
                            &model,
                            "tucker",
                            json!({"T": t, "P": p}),
                            format!("T={t} P={p}"),
                            stats.seconds,
                            stats.passes,
                            a.repeats,
                        )?);
                    }
                }
            }
            Method::Peers | Method::Nmf => {
                for &k in &a.ranks {
                    let mut opts = nmf_options(m, k, &a.nmf, budget);
                    opts.rank_option = "--ranks";
                    let (model, stats) = nmf_fit::fit(&data, &opts, &bar)?;
                    let exponent = model.header.nmf.as_ref().map(|n| n.weight_exponent);
                    points.push(point(
                        &model,
                        m.name(),
                        json!({"K": k, "weight_exponent": exponent,
                               "iterations": stats.iterations, "converged": stats.converged}),
                        format!("K={k}"),
                        stats.seconds,
                        stats.passes,
                        a.repeats,
                    )?);
                }
            }
        }
    }
    bar.finish_and_clear();
    // matched sizes: given, or six spread over the range every method
    // covers; matched RMSE likewise
    let sizes: Vec<f64> = if a.sizes.is_empty() {
        compare::common_levels(&points, &names, |p| p.bytes as f64)
    } else {
        a.sizes.iter().map(|&b| b as f64).collect()
    };
    let levels = compare::common_levels(&points, &names, |p| p.rmse);
    let by_size = compare::at_sizes(&points, &names, &sizes);
    let by_rmse = compare::at_rmse(&points, &names, &levels);
    let title = a
        .input
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default();
    let mut tables = format!(
        "## {title}: {} ({} MB as float32)\n\n",
        data.shape(),
        data.shape().f32_bytes() / 1_000_000
    );
    tables.push_str("| method | params | bytes | RMSE | PSNR dB | compress s | decode s | albedo s | passes |\n");
    tables.push_str("|---|---|---|---|---|---|---|---|---|\n");
    for p in &points {
        tables.push_str(&format!(
            "| {} | {} | {} | {:.3e} | {:.2} | {:.3} | {:.4} | {:.4} | {} |\n",
            p.method,
            p.label,
            p.bytes,
            p.rmse,
            p.psnr,
            p.compress_seconds,
            p.decode_seconds,
            p.albedo_seconds,
            p.passes
        ));
    }
    tables.push('\n');
    tables.push_str(&compare::markdown(&by_size, &by_rmse, &names));
    compare::chart(&points, &names, &title).write(&dir.join("rmse_vs_bytes"), a.force)?;
    let summary = json!({
        "input": a.input, "shape": data.shape().as_array(), "methods": names,
        "points": points, "rmse_at_size": by_size, "size_at_rmse": by_rmse,
        "seconds": start.elapsed().as_secs_f64(),
        "files": [files[0].clone(), files[1].clone(), dir.join("rmse_vs_bytes.png"), dir.join("rmse_vs_bytes.svg")],
    });
    let text = serde_json::to_string_pretty(&summary).expect("JSON values serialize");
    sssfactor::output::write_file_atomic(&files[0], a.force, tables.as_bytes())?;
    sssfactor::output::write_file_atomic(&files[1], a.force, text.as_bytes())?;
    if a.json {
        print_json(&summary);
    } else {
        print!("{tables}");
        println!(
            "\n{} points in {:.1} s; wrote {}",
            points.len(),
            start.elapsed().as_secs_f64(),
            dir.display()
        );
    }
    Ok(())
}
