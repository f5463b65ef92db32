//! `compare-methods`: tucker, peers and nmf on one dataset, every
//! parameter, then the tables at matched size and matched RMSE.

use std::fmt;
use std::path::{Path, PathBuf};
use std::time::Instant;

use serde::Serialize;

use super::files::open_input;
use super::job::nmf_options;
use super::report;
use super::summary::emit;
use crate::cli::args::CompareMethodsArgs;
use crate::cli::bars::rows_bar;
use sssfactor::budget::human;
use sssfactor::dataset::{RowSource, Shape};
use sssfactor::error::{Error, Result, Setting};
use sssfactor::model::Method;
use sssfactor::pipeline::compare::{self, MatchedRow, MethodPoint};
use sssfactor::pipeline::methods::{self, MethodGrid};
use sssfactor::pipeline::nmf_fit::NmfOptions;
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
    // every file or none: staged until the report is written
    let batch = sssfactor::output::Batch::open()?;
    let mut methods: Vec<Method> = Vec::new();
    for m in &a.methods {
        if !methods.contains(m) {
            methods.push(*m);
        }
    }
    let grid = MethodGrid {
        methods,
        terms: a.terms.clone(),
        degrees: a.degrees.clone(),
        ranks: a.ranks.clone(),
        quantize: a.quantize.budget(),
        nmf: NmfOptions {
            rank_setting: Setting::Caller("--ranks"),
            ..nmf_options(Method::Nmf, 1, &a.nmf, a.budget.mem_budget)
        },
        mem_budget: a.budget.mem_budget,
        repeats: a.repeats,
    };
    let names = grid.names();
    let bar = rows_bar(quiet || a.json);
    let spot = measure::builtin("spot").expect("a built-in scene");
    let reference = measure::Reference::new(&data, "spot", &spot)?;
    let (points, images) = methods::fit_points(&data, &grid, &reference, &bar)?;
    let mut images: Vec<Option<FloatImage>> = images.into_iter().map(Some).collect();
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
    let mut tables = methods::points_table(&title, data.shape(), &points);
    tables.push('\n');
    tables.push_str(&compare::markdown(&by_size, &by_rmse, &names));
    // the terminal's summary: narrow tables, the times left to tables.md
    let mut terminal = format!(
        "{title}: {} ({} MB as float32)\n\n{}",
        data.shape(),
        data.shape().f32_bytes() / 1_000_000,
        compare::methods_table(&points, &names).aligned()
    );
    for t in compare::narrow_tables(&by_size, &by_rmse, &names) {
        terminal.push('\n');
        terminal.push_str(&t.aligned());
    }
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
        terminal: &terminal,
        output: dir,
    };
    let value = serde_json::to_value(&summary).expect("summaries serialize");
    let text = serde_json::to_string_pretty(&value).expect("JSON values serialize");
    sssfactor::output::write_file_atomic(&files[0], a.force, tables.as_bytes())?;
    sssfactor::output::write_file_atomic(&files[1], a.force, text.as_bytes())?;
    let shown: Vec<report::Shown> = methods::at_matched_size(&points, &names, &sizes)
        .into_iter()
        .map(|i| {
            let p = &points[i];
            report::Shown {
                label: format!("{} {}, {}", p.method, p.label, human(p.bytes)),
                image: images[i].take().expect("a point is shown once"),
                psnr: p.spot_psnr,
            }
        })
        .collect();
    let page = compare_page(
        &summary,
        &title,
        [&by_size, &by_rmse],
        &chart,
        reference.image(),
        &shown,
    )?;
    page.write(&files[2], a.force)?;
    batch.commit()?;
    emit(&summary, a.json)?;
    Ok(())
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
    /// The human summary (tables.md has every point and the times).
    #[serde(skip)]
    terminal: &'a str,
    #[serde(skip)]
    output: &'a Path,
}

impl fmt::Display for CompareSummary<'_> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}", self.terminal)?;
        writeln!(
            f,
            "\n{} points in {:.1} s; wrote {}\n(every point with its times in \
             tables.md, the plot and renders in report.html)",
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
            option: Setting::Caller("--ranks"),
            reason: format!("{bad}: each rank per channel must be between 1 and 1000"),
        });
    }
    if let Some(bad) = a.terms.iter().find(|&&t| t == 0) {
        return Err(Error::Option {
            option: Setting::Terms,
            reason: format!("{bad}: each number of terms must be at least 1"),
        });
    }
    Ok(())
}
