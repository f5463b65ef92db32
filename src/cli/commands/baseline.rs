//! `compress --method peers | nmf`, and `compare-methods`.

use std::time::Instant;

use serde_json::json;

use super::{
    DEFAULT_TERMS, checkpoint_path, checkpointer_for, compress_input, compress_options,
    convert_for_compress, open_input, print_fit_line, print_json, reported, start_point,
    write_output,
};
use crate::cli::args::{CompareMethodsArgs, CompressArgs, Method, NmfArgs, PeersWeight};
use crate::cli::bars::rows_bar;
use sssfactor::budget::human;
use sssfactor::dataset::RowSource;
use sssfactor::error::{Error, Result};
use sssfactor::model::Representation;
use sssfactor::pipeline::compare::{self, MethodPoint};
use sssfactor::pipeline::nmf_fit::{self, Baseline, NmfOptions};
use sssfactor::pipeline::{self};

fn method_name(m: Method) -> &'static str {
    match m {
        Method::Tucker => "tucker",
        Method::Peers => "peers",
        Method::Nmf => "nmf",
    }
}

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
    let name = method_name(a.method);
    let refuse = |option, reason: String| Err(Error::Option { option, reason });
    if a.degree.is_some() {
        return refuse("-P", format!("--method {name} has no colour polynomial"));
    }
    let opts = nmf_options(
        a.method,
        a.terms.unwrap_or(DEFAULT_TERMS),
        &a.nmf,
        a.budget.mem_budget,
    );
    let early = checkpoint_path(a);
    if a.resume && !a.force && a.output.exists() && early.exists() && !a.input.is_dir() {
        let data = open_input(&a.input, &a.input_layout)?;
        return finish_completed(a, &data, &opts, &early);
    }
    // before any work: the output may be written, an old checkpoint is
    // resumed or discarded, never silently overwritten
    sssfactor::output::check_destination(&a.output, a.force)?;
    if !a.no_checkpoint && !a.resume && !a.force && early.exists() {
        return Err(Error::CheckpointExists { path: early });
    }
    // a capture folder is converted once into a working dataset, as for tucker
    let capture = if a.input.is_dir() {
        Some(convert_for_compress(a, quiet)?)
    } else {
        None
    };
    let data = compress_input(a, capture.as_ref())?;
    let ckpt = checkpointer_for(a, nmf_fit::identity(&data, &opts), capture.as_ref())?;
    let resume = start_point(a, &ckpt)?;
    let resumed = resume.is_some();
    let bar = rows_bar(quiet || a.json);
    let result = nmf_fit::fit_resumable(&data, &opts, &bar, &ckpt, resume);
    let (model, stats) = reported(result, &bar, a.json)?;
    let factored = write_output(a, &model, &ckpt, capture.as_ref(), &bar)?;
    let h = &model.header;
    let original = data.shape().f32_bytes();
    let info = h.nmf.as_ref().expect("baselines record their fit");
    let summary = json!({
        "input": a.input, "output": a.output, "shape": h.shape, "method": h.method,
        "T": h.terms, "K": h.terms, "weight_exponent": info.weight_exponent,
        "solver": "hals", "passes": stats.passes, "iterations": stats.iterations,
        "converged": stats.converged, "seconds": stats.seconds, "bytes_read": stats.bytes_read,
        "rmse": h.fit.rmse, "psnr": h.fit.psnr, "relative_rmse": h.fit.relative_rmse,
        "max_abs_err": h.fit.max_abs_err, "compression_ratio": original as f64 / factored as f64,
        "original_bytes": original, "factored_bytes": factored,
        "checkpoint": ckpt.path(), "resumed": resumed,
        "checkpoints_written": ckpt.written().0,
    });
    if a.json {
        print_json(&summary);
    } else {
        println!("wrote {} ({})", a.output.display(), human(factored));
        println!(
            "  {name}, rank {} per channel: {} HALS iterations ({}), {} passes, {:.2} s",
            h.terms,
            stats.iterations,
            if stats.converged {
                "converged"
            } else {
                "stopped at --nmf-iterations"
            },
            stats.passes,
            stats.seconds
        );
        print_fit_line(h, original, factored);
    }
    Ok(())
}

/// `--resume` of a run killed after its output was renamed into place and
/// before its checkpoint was removed: the output must be this run's.
fn finish_completed(
    a: &CompressArgs,
    data: &dyn RowSource,
    opts: &NmfOptions,
    checkpoint: &std::path::Path,
) -> Result<()> {
    let exists = || {
        Error::io(
            &a.output,
            std::io::Error::new(
                std::io::ErrorKind::AlreadyExists,
                "already exists (pass --force to overwrite)",
            ),
        )
    };
    let (Ok(model), Ok(saved)) = (
        sssfactor::model::AnyModel::open(&a.output),
        sssfactor::checkpoint::read_header(checkpoint),
    ) else {
        return Err(exists());
    };
    let h = model.header();
    let mut now = nmf_fit::identity(data, opts);
    if let Some(m) = saved["identity"]["input"].get("mtime_ns") {
        now["input"]["mtime_ns"] = m.clone();
    }
    let ours = h.method == opts.method.name()
        && h.terms == opts.rank
        && json!(h.input) == nmf_fit::identity(data, opts)["input"]
        && now
            .as_object()
            .expect("an object")
            .iter()
            .all(|(k, v)| saved["identity"][k] == *v);
    if !ours {
        return Err(exists());
    }
    std::fs::remove_file(checkpoint).map_err(|e| Error::io(checkpoint, e))?;
    println!(
        "{} is complete (the run finished before its checkpoint was removed)",
        a.output.display()
    );
    Ok(())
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
    let names: Vec<String> = methods
        .iter()
        .map(|m| method_name(*m).to_string())
        .collect();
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
                        method_name(m),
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
