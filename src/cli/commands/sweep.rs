//! `sweep`: every candidate (T, P) in one pass after the solver's, ranked
//! by size, error and time (CSV, JSON, plots, report.html). The target
//! modes of `compress`, which run the same sweep, are in `target.rs`.

use std::fmt;
use std::path::{Path, PathBuf};
use std::time::Instant;

use serde::Serialize;

use super::driver;
use super::files::open_input;
use super::job::compress_options;
use super::report;
use super::summary::emit;
use crate::cli::args::SweepArgs;
use crate::cli::bars::rows_bar;
use sssfactor::budget::human;
use sssfactor::checkpoint::Checkpointer;
use sssfactor::checkpoint::journal::Journal;
use sssfactor::dataset::{RowSource, Shape};
use sssfactor::error::{Error, Result};
use sssfactor::model::Model;
use sssfactor::pipeline::sweep::{SampleRows, SweepOptions, Timing};
use sssfactor::pipeline::sweep_report::{self, QuantizedFront, RankedPoint};
use sssfactor::pipeline::{self};
use sssfactor::render::image::FloatImage;
use sssfactor::render::measure;

pub(super) fn sweep(a: &SweepArgs, quiet: bool) -> Result<()> {
    let start = Instant::now();
    let data = open_input(&a.input, &a.input_layout)?;
    let mut copts = compress_options(1, 0, a.budget.mem_budget, &a.solver)?;
    copts.terms = *a.terms.iter().max().unwrap_or(&1);
    let out_dir = super::files::OutputDir::create(&a.output)?;
    let dir = out_dir.path();
    let (files, report_path, models_dir) = destinations(a, dir)?;
    let opts = SweepOptions {
        terms: a.terms.clone(),
        degrees: a.degrees.clone(),
        compress: copts.clone(),
        exact: true,
        rows: SampleRows::Every,
    };
    let journal = journal(a, dir, &data, &opts)?;
    let _journal_goes = RemovedUnlessStopped(&journal);
    // every file or none: staged until the report is written
    let batch = sssfactor::output::Batch::open()?;
    pipeline::sweep::remove_stale_spill_dirs(&files[0])?;
    let spill = pipeline::sweep::spill_dir(&files[0])?;
    let bar = rows_bar(quiet || a.json);
    let sw = pipeline::sweep::sweep_stopped_by(&data, &opts, &bar, spill.path(), &journal.inner());
    let sw = driver::reported(journal.saved(sw), &bar, a.json)?;
    bar.set_message("encoding candidates");
    let all: Vec<usize> = (0..sw.len()).collect();
    let encode_start = Instant::now();
    sw.measure_bytes(&all, sw.encode_parallelism(copts.mem_budget))?;
    let encode_seconds = encode_start.elapsed().as_secs_f64();
    if a.keep_models {
        for i in 0..sw.len() {
            let (t, p) = sw.params(i);
            let path = models_dir.join(format!("T{t}_P{p}.sssf"));
            sw.model(i)?.save(&path, a.force)?;
        }
    }
    // every file's spot render against the data's (the data rendered once)
    bar.set_message("rendering the spot scene");
    let spot = measure::builtin("spot").expect("a built-in scene");
    let reference = measure::Reference::new(&data, "spot", &spot)?;
    // the fronts need no render: ranked first, the renders the report shows
    // are kept as they are made (each candidate's model built and rendered
    // once)
    let mut points = sweep_report::rank((0..sw.len()).map(|i| sw.point(i)).collect::<Result<_>>()?);
    let show = sweep_report::front_to_render(&points);
    let mut kept = Vec::with_capacity(show.len());
    for &i in &all {
        let (error, image) = reference.render(&sw.model(i)?)?;
        points[i].point.spot_psnr = Some(error.psnr);
        if show.contains(&i) {
            kept.push((i, image));
        }
    }
    let quantize_start = Instant::now();
    let front = match a.quantize.budget() {
        Some(budget) => {
            bar.set_message("quantizing the front");
            let mut keep = |i: usize, model: &Model| {
                if !a.keep_models {
                    return Ok(());
                }
                let (t, p) = sw.params(i);
                let path = models_dir.join(format!("T{t}_P{p}.quantized.sssf"));
                model.save(&path, a.force)
            };
            let budgets = (a.budget.mem_budget, budget);
            let front = sweep_report::quantized_front(
                &sw, &points, &data, budgets, &reference, &bar, &journal, &mut keep,
            );
            driver::reported(journal.saved(front), &bar, a.json)?
        }
        None => QuantizedFront::default(),
    };
    let (quantized, quantized_renders) = (front.points, front.renders);
    let quantize_seconds = quantize_start.elapsed().as_secs_f64();
    let title = a
        .input
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default();
    bar.set_message("plots");
    let charts = sweep_report::charts(&points, &quantized, &title);
    for (stem, chart) in &charts {
        chart.write(&dir.join(stem), a.force)?;
    }
    let shown = shown(&points, &show, kept, &quantized, quantized_renders);
    // a stop asked for during the encodings, renders and plots; once the
    // files are being written, the sweep finishes them
    driver::reported(journal.stop_requested(), &bar, a.json)?;
    bar.finish_and_clear();
    let mut files: Vec<PathBuf> = files.to_vec();
    if quantized.is_empty() {
        files.remove(2);
    }
    files.extend(
        (charts.iter())
            .flat_map(|(stem, _)| ["png", "svg"].map(|ext| dir.join(stem).with_extension(ext))),
    );
    files.push(report_path.clone());
    let summary = SweepSummary {
        input: &a.input,
        output: dir,
        shape: data.shape(),
        solver: sw.solver(),
        passes: sw.passes + quantized.len(),
        bytes_read: sw.bytes_read + sw.original_bytes * quantized.len() as u64,
        seconds: start.elapsed().as_secs_f64(),
        solver_seconds: sw.solver_seconds,
        pass_seconds: sw.pass_seconds,
        encode_seconds,
        quantize_seconds,
        quantize_budget: a.quantize.budget(),
        quantized_points: &quantized,
        original_bytes: sw.original_bytes,
        candidates: points.len(),
        timing: &sw.timing,
        points: &points,
        files,
        plots: charts.len(),
    };
    let value = serde_json::to_value(&summary).expect("summaries serialize");
    let text = serde_json::to_string_pretty(&value).expect("JSON values serialize");
    sssfactor::output::write_file_atomic(
        &summary.files[0],
        a.force,
        sweep_report::csv(&points).as_bytes(),
    )?;
    sssfactor::output::write_file_atomic(&summary.files[1], a.force, text.as_bytes())?;
    if !quantized.is_empty() {
        sssfactor::output::write_file_atomic(
            &summary.files[2],
            a.force,
            sweep_report::csv(&quantized).as_bytes(),
        )?;
    }
    sweep_page(&summary, &title, &charts, reference.image(), &shown)?
        .write(&report_path, a.force)?;
    batch.commit()?;
    journal.remove()?;
    emit(&summary, a.json)?;
    Ok(())
}

/// Removes a journal when it is dropped, unless a stop was requested: a
/// sweep that failed (an error, not an interruption) would fail again,
/// and one that succeeded has removed it already.
struct RemovedUnlessStopped<'a>(&'a Journal);

impl Drop for RemovedUnlessStopped<'_> {
    fn drop(&mut self) {
        if !self.0.stop_was_requested() {
            let _ = self.0.remove();
        }
    }
}

/// The sweep's journal (DIR/sweep.ckpt: its quantized fits, read back on
/// resume), with SIGINT and SIGTERM turned into a stop at the next unit of
/// work; an earlier run's checkpoint resumed (`--resume`), discarded
/// (`--force`) or refused.
fn journal(
    a: &SweepArgs,
    dir: &Path,
    data: &dyn RowSource,
    opts: &SweepOptions,
) -> Result<Journal> {
    let path = dir.join("sweep.ckpt");
    if path.exists() && !sssfactor::checkpoint::is_checkpoint(&path) {
        return Err(Error::io(
            &path,
            std::io::Error::new(
                std::io::ErrorKind::AlreadyExists,
                "exists and is not a sweep's checkpoint: it is never replaced or removed",
            ),
        ));
    }
    if sssfactor::checkpoint::in_use(&path) {
        return Err(Error::CheckpointInUse { path });
    }
    if path.exists() && !a.resume && !a.force {
        return Err(Error::CheckpointExists { path });
    }
    let mut identity = sssfactor::pipeline::identity(data, &opts.compress);
    identity.reading = driver::reading(&a.input, &a.input_layout, None)?;
    let mut identity = identity.to_json();
    identity["sweep"] = serde_json::json!({
        "T": opts.terms,
        "P": opts.degrees,
        "quantize": a.quantize.budget(),
    });
    let ckpt = Checkpointer::new(
        path.clone(),
        identity,
        std::time::Duration::ZERO,
        driver::stop_on_signals(),
    )
    .reading(data.read_digest());
    let resume = match path.exists() {
        true if a.resume => Some(ckpt.load()?),
        true => {
            ckpt.remove()?;
            None
        }
        false => None,
    };
    if let Some(r) = &resume {
        driver::same_content(data, r, &path)?;
    }
    sssfactor::output::remove_stale_temps(&path)?;
    Journal::new(ckpt, resume)
}

/// The files a sweep writes into `dir` (sweep.csv, sweep.json,
/// sweep_quantized.csv), its report and its models' folder, each checked
/// before any work (the models' folder made with --keep-models).
fn destinations(a: &SweepArgs, dir: &Path) -> Result<(Vec<PathBuf>, PathBuf, PathBuf)> {
    let files: Vec<PathBuf> = ["sweep.csv", "sweep.json", "sweep_quantized.csv"]
        .iter()
        .map(|f| dir.join(f))
        .collect();
    let report_path = dir.join("report.html");
    for f in files.iter().chain([&report_path]) {
        sssfactor::output::check_destination(f, a.force)?;
    }
    for stem in [
        "rmse_vs_T",
        "ratio_vs_T",
        "rmse_vs_P",
        "pareto_bytes",
        "pareto_seconds",
    ] {
        for ext in ["png", "svg"] {
            sssfactor::output::check_destination(&dir.join(stem).with_extension(ext), a.force)?;
        }
    }
    let models_dir = dir.join("models");
    if a.keep_models {
        for t in &a.terms {
            for p in &a.degrees {
                let path = models_dir.join(format!("T{t}_P{p}.sssf"));
                if !a.force && path.exists() {
                    return Err(Error::io(
                        &path,
                        std::io::Error::new(
                            std::io::ErrorKind::AlreadyExists,
                            "already exists (pass --force to overwrite)",
                        ),
                    ));
                }
            }
        }
        std::fs::create_dir_all(&models_dir).map_err(|e| Error::io(&models_dir, e))?;
    }
    Ok((files, report_path, models_dir))
}

/// The renders the report shows: the front's files in order of size
/// (`show`), each beside its quantized file.
fn shown(
    points: &[RankedPoint],
    show: &[usize],
    mut kept: Vec<(usize, FloatImage)>,
    quantized: &[RankedPoint],
    quantized_renders: Vec<(usize, FloatImage)>,
) -> Vec<report::Shown> {
    kept.sort_by_key(|(i, _)| show.iter().position(|j| j == i));
    let mut shown = Vec::new();
    for (i, image) in kept {
        let p = &points[i].point;
        shown.push(report::Shown {
            label: format!("T={} P={}, {}", p.terms, p.degree, human(p.bytes)),
            image,
            psnr: p.spot_psnr.unwrap_or(f64::NAN),
        });
        if let Some(k) = quantized_renders.iter().position(|(j, _)| *j == i) {
            let q = &quantized[k].point;
            shown.push(report::Shown {
                label: format!("T={} P={} quantized, {}", q.terms, q.degree, human(q.bytes)),
                image: quantized_renders[k].1.clone(),
                psnr: q.spot_psnr.unwrap_or(f64::NAN),
            });
        }
    }
    shown
}

/// The sweep's report.html.
fn sweep_page(
    s: &SweepSummary<'_>,
    title: &str,
    charts: &[(&str, sssfactor::plot::Chart)],
    reference: &sssfactor::render::image::FloatImage,
    shown: &[report::Shown],
) -> Result<sssfactor::report::Page> {
    let mut page = report::page(
        &format!("sssfactor sweep: {title}"),
        "Every (T, P) of the grid was fitted in one pass after the solver's; each candidate's \
         file was encoded for its size, its dataset RMSE measured exactly, and its render under \
         the built-in spot scene compared with the same render of the data.",
    );
    let mut facts = report::dataset_facts(s.input, s.shape);
    facts.extend([
        ("solver", s.solver.to_string()),
        ("candidates", s.candidates.to_string()),
        (
            "passes over the data",
            format!("{} ({} read)", s.passes, human(s.bytes_read)),
        ),
        (
            "time",
            format!(
                "{:.2} s in all: solver {:.2} s, sweep pass {:.2} s, encoding {:.2} s, \
                 quantizing {:.2} s",
                s.seconds, s.solver_seconds, s.pass_seconds, s.encode_seconds, s.quantize_seconds
            ),
        ),
    ]);
    page.heading(2, "Run").facts(&facts);
    page.heading(2, "Candidates");
    page.paragraph(&format!(
        "The numbers of sweep.json. RMSE and PSNR are measured over the whole dataset; spot dB \
         is the render's PSNR; the front marks files no other candidate beats in both RMSE and \
         bytes (or seconds). Times are modelled, not measured: {}",
        s.timing.model
    ));
    sweep_report::html_table(&mut page, "points", s.points);
    if !s.quantized_points.is_empty() {
        page.heading(2, "Quantized front");
        page.paragraph(&format!(
            "The candidates of the bytes front written as quantized files (an MSE budget of {}%), \
             each fitted against its codes and measured after quantization \
             (sweep_quantized.csv).",
            s.quantize_budget.unwrap_or(0.0) * 100.0
        ));
        sweep_report::html_table(&mut page, "quantized", s.quantized_points);
    }
    page.heading(2, "Plots");
    let figures = charts
        .iter()
        .map(|(stem, chart)| report::chart(chart, &format!("{stem}.png")))
        .collect::<Result<Vec<_>>>()?;
    page.figures(&figures);
    report::renders(&mut page, "spot", reference, shown)?;
    Ok(page)
}

fn write_table(f: &mut fmt::Formatter<'_>, points: &[RankedPoint]) -> fmt::Result {
    writeln!(
        f,
        "{:>4} {:>3} {:>11} {:>8} {:>8} {:>11} {:>8} {:>10} {:>10}  front",
        "T", "P", "RMSE", "PSNR", "spot dB", "bytes", "ratio", "compress s", "decode s"
    )?;
    for r in points {
        let p = &r.point;
        writeln!(
            f,
            "{:>4} {:>3} {:>11.4e} {:>8.2} {:>8} {:>11} {:>8.1} {:>10.3} {:>10.3}  {}",
            p.terms,
            p.degree,
            p.rmse,
            p.psnr,
            p.spot_psnr.map_or("-".to_string(), |v| format!("{v:.2}")),
            p.bytes,
            p.compression_ratio,
            p.compress_seconds,
            p.decode_seconds,
            r.fronts()
        )?;
    }
    Ok(())
}

/// What `sweep` reports (and writes as sweep.json).
#[derive(Serialize)]
struct SweepSummary<'a> {
    input: &'a Path,
    output: &'a Path,
    #[serde(serialize_with = "super::summary::shape_array")]
    shape: Shape,
    solver: &'a str,
    passes: usize,
    bytes_read: u64,
    seconds: f64,
    solver_seconds: f64,
    pass_seconds: f64,
    encode_seconds: f64,
    /// Seconds of the quantized candidates' fitting passes.
    quantize_seconds: f64,
    quantize_budget: Option<f64>,
    /// The f32 front's candidates quantized (empty with --quantize off),
    /// with their own fronts.
    quantized_points: &'a [RankedPoint],
    original_bytes: u64,
    candidates: usize,
    /// How compress_seconds and decode_seconds are modelled.
    timing: &'a Timing,
    points: &'a [RankedPoint],
    /// sweep.csv, sweep.json (sweep_quantized.csv), each plot as PNG and
    /// SVG, report.html.
    files: Vec<PathBuf>,
    #[serde(skip)]
    plots: usize,
}

impl fmt::Display for SweepSummary<'_> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(
            f,
            "every candidate as an f32 file (`compress -T T -P P --quantize off --exit-terms \
             0`); times are modelled (sweep.json's timing):"
        )?;
        write_table(f, self.points)?;
        if !self.quantized_points.is_empty() {
            writeln!(
                f,
                "the bytes front quantized (budget {}%), as `compress -T T -P P --exit-terms \
                 0` writes it:",
                self.quantize_budget.unwrap_or(0.0) * 100.0
            )?;
            write_table(f, self.quantized_points)?;
        }
        writeln!(
            f,
            "{} candidates in {} passes over the data ({} read), {:.2} s; wrote {}, \
             sweep.json{}, {} plots and report.html",
            self.candidates,
            self.passes,
            human(self.bytes_read),
            self.seconds,
            // joined as a path: `-o sweep/` gives sweep/sweep.csv, not sweep//sweep.csv
            self.output.join("sweep.csv").display(),
            if self.quantized_points.is_empty() {
                ""
            } else {
                ", sweep_quantized.csv"
            },
            self.plots
        )
    }
}
