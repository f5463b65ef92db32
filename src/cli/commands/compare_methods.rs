//! `compare-methods`: tucker, peers and nmf on one dataset, every
//! parameter, then the tables at matched size and matched RMSE.

use std::fmt;
use std::path::{Path, PathBuf};
use std::time::Instant;

use serde::Serialize;

use serde_json::json;

use super::files::open_input;
use super::job::compress_options;
use super::job::nmf_options;
use super::report;
use super::summary::emit;
use crate::cli::args::CompareMethodsArgs;
use crate::cli::bars::{Bar, rows_bar};
use sssfactor::budget::human;
use sssfactor::dataset::{RowSource, Shape};
use sssfactor::error::{Error, Result};
use sssfactor::model::{Method, Representation};
use sssfactor::pipeline::compare::{self, MatchedRow, MethodPoint};
use sssfactor::pipeline::{self, CompressOptions, nmf_fit};
use sssfactor::render::image::FloatImage;
use sssfactor::render::measure;

pub(super) fn compare_methods(a: &CompareMethodsArgs, quiet: bool) -> Result<()> {
    let start = Instant::now();
    let data = open_input(&a.input, &a.input_layout)?;
    let out_dir = super::files::OutputDir::create(&a.output)?;
    let dir = out_dir.path();
    let files = ["tables.md", "compare.json", "report.html"].map(|f| dir.join(f));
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
    let spot = measure::builtin("spot").expect("a built-in scene");
    let reference = measure::Reference::new(&data, "spot", &spot)?;
    let (points, images) = fit_points(a, &data, &methods, &reference, &bar)?;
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
    let chart = compare::chart(&points, &names, &title);
    chart.write(&dir.join("rmse_vs_bytes"), a.force)?;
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
            files[2].clone(),
        ],
        tables: &tables,
        output: dir,
    };
    let value = serde_json::to_value(&summary).expect("summaries serialize");
    let text = serde_json::to_string_pretty(&value).expect("JSON values serialize");
    sssfactor::output::write_file_atomic(&files[0], a.force, tables.as_bytes())?;
    sssfactor::output::write_file_atomic(&files[1], a.force, text.as_bytes())?;
    let shown = at_matched_size(&points, images, &names, &sizes);
    let page = compare_page(
        &summary,
        &title,
        [&by_size, &by_rmse],
        &chart,
        reference.image(),
        &shown,
    )?;
    page.write(&files[2], a.force)?;
    emit(&summary, a.json)?;
    Ok(())
}

/// The renders a report shows: for each method, its most accurate point
/// of at most the middle matched size (its smallest when none is that
/// small), so the methods are seen at about equal bytes.
fn at_matched_size(
    points: &[MethodPoint],
    mut images: Vec<Option<FloatImage>>,
    methods: &[String],
    sizes: &[f64],
) -> Vec<report::Shown> {
    let middle = sizes.get(sizes.len() / 2).copied().unwrap_or(f64::INFINITY);
    let mut shown = Vec::new();
    for m in methods {
        let mine: Vec<usize> = (0..points.len())
            .filter(|&i| &points[i].method == m)
            .collect();
        let within = mine
            .iter()
            .copied()
            .filter(|&i| points[i].bytes as f64 <= middle)
            .min_by(|&i, &j| points[i].rmse.total_cmp(&points[j].rmse));
        let pick = within.or_else(|| mine.iter().copied().min_by_key(|&i| points[i].bytes));
        if let Some(i) = pick
            && let Some(image) = images[i].take()
        {
            let p = &points[i];
            shown.push(report::Shown {
                label: format!("{} {}, {}", p.method, p.label, human(p.bytes)),
                image,
                psnr: p.spot_psnr,
            });
        }
    }
    shown
}

/// compare-methods' report.html.
fn compare_page(
    s: &CompareSummary<'_>,
    title: &str,
    matched: [&[MatchedRow]; 2],
    chart: &sssfactor::plot::Chart,
    reference: &FloatImage,
    shown: &[report::Shown],
) -> Result<sssfactor::report::Page> {
    let mut page = report::page(
        &format!("sssfactor compare-methods: {title}"),
        &format!(
            "The methods {} fitted to one dataset at every parameter given, each file measured \
             against the data, then compared at matched file size and at matched RMSE along \
             each method's front.",
            s.methods.join(", ")
        ),
    );
    let mut facts = report::dataset_facts(s.input, s.shape);
    facts.push(("time", format!("{:.2} s in all", s.seconds)));
    page.heading(2, "Run").facts(&facts);
    page.heading(2, "Every file").paragraph(
        "The numbers of compare.json. RMSE and PSNR over the whole dataset; spot dB is the \
         render's PSNR against the data's; compress seconds and passes as measured, decode and \
         albedo seconds the median of the repeats.",
    );
    let header = [
        "method",
        "params",
        "bytes",
        "RMSE",
        "PSNR dB",
        "spot dB",
        "compress s",
        "decode s",
        "albedo s",
        "passes",
    ];
    let rows: Vec<Vec<String>> = s
        .points
        .iter()
        .map(|p| {
            vec![
                p.method.clone(),
                p.label.clone(),
                p.bytes.to_string(),
                format!("{:.3e}", p.rmse),
                format!("{:.2}", p.psnr),
                format!("{:.2}", p.spot_psnr),
                format!("{:.3}", p.compress_seconds),
                format!("{:.4}", p.decode_seconds),
                format!("{:.4}", p.albedo_seconds),
                p.passes.to_string(),
            ]
        })
        .collect();
    page.table("points", &header, &rows);
    let [by_size, by_rmse] = compare::tables(matched[0], matched[1], s.methods);
    for (id, t) in [("rmse_at_size", by_size), ("size_at_rmse", by_rmse)] {
        page.heading(2, &t.title);
        if t.rows.is_empty() {
            page.paragraph(&format!("({})", t.empty));
        } else {
            let header: Vec<&str> = t.header.iter().map(String::as_str).collect();
            page.table(id, &header, &t.rows);
        }
    }
    page.heading(2, "Plot");
    page.figures(&[report::chart(chart, "rmse_vs_bytes.png")?]);
    report::renders(&mut page, "spot", reference, shown)?;
    Ok(page)
}

/// What `compare-methods` reports (and writes as compare.json).
#[derive(Serialize)]
struct CompareSummary<'a> {
    input: &'a Path,
    #[serde(serialize_with = "super::summary::shape_array")]
    shape: Shape,
    methods: &'a [String],
    points: &'a [MethodPoint],
    rmse_at_size: &'a [MatchedRow],
    size_at_rmse: &'a [MatchedRow],
    seconds: f64,
    /// tables.md, compare.json, the plot as PNG and SVG, report.html.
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
/// Each point's render under the spot scene is kept for the report.
fn fit_points(
    a: &CompareMethodsArgs,
    data: &dyn RowSource,
    methods: &[Method],
    reference: &measure::Reference,
    bar: &Bar,
) -> Result<(Vec<MethodPoint>, Vec<Option<FloatImage>>)> {
    let budget = a.budget.mem_budget;
    let mut points = Vec::new();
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
                                reference,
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
                        reference,
                    )?);
                }
            }
        }
    }
    Ok(points.into_iter().map(|(p, img)| (p, Some(img))).unzip())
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
) -> Result<(MethodPoint, FloatImage)> {
    let fit = &model.header().fit;
    let (error, image) = reference.render(model)?;
    let point = MethodPoint {
        method: method.into(),
        params,
        label,
        bytes: model
            .encoded_len()
            .map_err(|e| Error::Plot(e.to_string()))?,
        rmse: fit.rmse,
        psnr: fit.psnr,
        relative_rmse: fit.relative_rmse,
        spot_psnr: error.psnr,
        compress_seconds,
        decode_seconds: compare::decode_seconds(model, repeats),
        albedo_seconds: compare::albedo_seconds(model, repeats),
        passes,
    };
    Ok((point, image))
}
