//! `compare-methods`: tucker, peers and nmf on one dataset, every
//! parameter, then the tables at matched size and matched RMSE.

use std::fmt;
use std::path::{Path, PathBuf};
use std::time::Instant;

use serde::Serialize;

use serde_json::json;

use super::baseline::nmf_options;
use super::{compress_options, emit, open_input};
use crate::cli::args::CompareMethodsArgs;
use crate::cli::bars::{Bar, rows_bar};
use sssfactor::dataset::{RowSource, Shape};
use sssfactor::error::{Error, Result};
use sssfactor::model::{Method, Representation};
use sssfactor::pipeline::compare::{self, MatchedRow, MethodPoint};
use sssfactor::pipeline::{self, CompressOptions, nmf_fit};
use sssfactor::render::measure;

pub(super) fn compare_methods(a: &CompareMethodsArgs, quiet: bool) -> Result<()> {
    let start = Instant::now();
    let data = open_input(&a.input, &a.input_layout)?;
    let out_dir = super::OutputDir::create(&a.output)?;
    let dir = out_dir.path();
    let files = ["tables.md", "compare.json"].map(|f| dir.join(f));
    for f in files
        .iter()
        .cloned()
        .chain(["png", "svg"].map(|e| dir.join("rmse_vs_bytes").with_extension(e)))
    {
        sssfactor::output::check_destination(&f, a.force)?;
    }
    check_grid(a)?;
    let mut methods: Vec<Method> = Vec::new();
    for m in &a.methods {
        if !methods.contains(m) {
            methods.push(*m);
        }
    }
    let mut names: Vec<String> = methods.iter().map(|m| m.name().to_string()).collect();
    if let Some(i) = names.iter().position(|n| n == "tucker")
        && a.quantize.budget().is_some()
    {
        names.insert(i + 1, QUANTIZED.to_string());
    }
    let bar = rows_bar(quiet || a.json);
    let points = fit_points(a, &data, &methods, &bar)?;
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
    let mut tables = points_table(&title, data.shape(), &points);
    tables.push('\n');
    tables.push_str(&compare::markdown(&by_size, &by_rmse, &names));
    compare::chart(&points, &names, &title).write(&dir.join("rmse_vs_bytes"), a.force)?;
    let summary = CompareSummary {
        input: &a.input,
        shape: data.shape(),
        methods: &names,
        points: &points,
        rmse_at_size: &by_size,
        size_at_rmse: &by_rmse,
        seconds: start.elapsed().as_secs_f64(),
        files: vec![
            files[0].clone(),
            files[1].clone(),
            dir.join("rmse_vs_bytes.png"),
            dir.join("rmse_vs_bytes.svg"),
        ],
        tables: &tables,
        output: dir,
    };
    let value = serde_json::to_value(&summary).expect("summaries serialize");
    let text = serde_json::to_string_pretty(&value).expect("JSON values serialize");
    sssfactor::output::write_file_atomic(&files[0], a.force, tables.as_bytes())?;
    sssfactor::output::write_file_atomic(&files[1], a.force, text.as_bytes())?;
    emit(&summary, a.json)?;
    Ok(())
}

/// What `compare-methods` reports (and writes as compare.json).
#[derive(Serialize)]
struct CompareSummary<'a> {
    input: &'a Path,
    #[serde(serialize_with = "super::shape_array")]
    shape: Shape,
    methods: &'a [String],
    points: &'a [MethodPoint],
    rmse_at_size: &'a [MatchedRow],
    size_at_rmse: &'a [MatchedRow],
    seconds: f64,
    /// tables.md, compare.json, the plot as PNG and SVG.
    files: Vec<PathBuf>,
    /// tables.md's text, the human summary.
    #[serde(skip)]
    tables: &'a str,
    #[serde(skip)]
    output: &'a Path,
}

impl fmt::Display for CompareSummary<'_> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}", self.tables)?;
        writeln!(
            f,
            "\n{} points in {:.1} s; wrote {}",
            self.points.len(),
            self.seconds,
            self.output.display()
        )
    }
}

/// The ranks and numbers of terms compared, checked before any fit.
fn check_grid(a: &CompareMethodsArgs) -> Result<()> {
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
    Ok(())
}

/// Every method's fits at every parameter, each measured as a point.
fn fit_points(
    a: &CompareMethodsArgs,
    data: &dyn RowSource,
    methods: &[Method],
    bar: &Bar,
) -> Result<Vec<MethodPoint>> {
    let budget = a.budget.mem_budget;
    let mut points = Vec::new();
    let spot = measure::builtin("spot").expect("a built-in scene");
    let reference = measure::Reference::new(data, "spot", &spot)?;
    for &m in methods {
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
                        let quantized = a.quantize.budget().map(|b| CompressOptions {
                            quantize: Some(b),
                            ..opts.clone()
                        });
                        for (name, opts) in [("tucker", Some(opts)), (QUANTIZED, quantized)] {
                            let Some(opts) = opts else { continue };
                            let (model, stats) = pipeline::compress(data, &opts, bar)?;
                            points.push(point(
                                &model,
                                name,
                                json!({"T": t, "P": p}),
                                format!("T={t} P={p}"),
                                (stats.seconds, stats.passes),
                                a.repeats,
                                &reference,
                            )?);
                        }
                    }
                }
            }
            Method::Peers | Method::Nmf => {
                for &k in &a.ranks {
                    let mut opts = nmf_options(m, k, &a.nmf, budget);
                    opts.rank_option = "--ranks";
                    let (model, stats) = nmf_fit::fit(data, &opts, bar)?;
                    let exponent = model.header.nmf.as_ref().map(|n| n.weight_exponent);
                    points.push(point(
                        &model,
                        m.name(),
                        json!({"K": k, "weight_exponent": exponent,
                               "iterations": stats.iterations, "converged": stats.converged}),
                        format!("K={k}"),
                        (stats.seconds, stats.passes),
                        a.repeats,
                        &reference,
                    )?);
                }
            }
        }
    }
    Ok(points)
}

/// The method name of tucker's quantized files.
const QUANTIZED: &str = "tucker-quantized";

/// The table of every point, under a heading naming the dataset.
fn points_table(title: &str, shape: Shape, points: &[MethodPoint]) -> String {
    let mut tables = format!(
        "## {title}: {} ({} MB as float32)\n\n",
        shape,
        shape.f32_bytes() / 1_000_000
    );
    tables.push_str(
        "| method | params | bytes | RMSE | PSNR dB | spot dB | compress s | decode s | albedo s | passes |\n",
    );
    tables.push_str("|---|---|---|---|---|---|---|---|---|---|\n");
    for p in points {
        tables.push_str(&format!(
            "| {} | {} | {} | {:.3e} | {:.2} | {:.2} | {:.3} | {:.4} | {:.4} | {} |\n",
            p.method,
            p.label,
            p.bytes,
            p.rmse,
            p.psnr,
            p.spot_psnr,
            p.compress_seconds,
            p.decode_seconds,
            p.albedo_seconds,
            p.passes
        ));
    }
    tables
}

/// Bytes, error, render error and times of one model, compressed in
/// (seconds, passes).
fn point<M: Representation>(
    model: &M,
    method: &str,
    params: serde_json::Value,
    label: String,
    (compress_seconds, passes): (f64, usize),
    repeats: usize,
    reference: &measure::Reference,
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
        spot_psnr: reference.error(model)?.psnr,
        compress_seconds,
        decode_seconds: compare::decode_seconds(model, repeats),
        albedo_seconds: compare::albedo_seconds(model, repeats),
        passes,
    })
}
