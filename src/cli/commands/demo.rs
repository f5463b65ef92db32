//! `demo`: the built-in dataset compressed at several (T, P, S), the
//! default last, evaluated, tabulated, rendered, and written up as
//! report.html.

use std::path::{Path, PathBuf};

use super::files::file_len;
use super::report::{self, DIFF_AMPLIFICATION, Shown};
use super::summary::outln;
use crate::cli::args::DemoArgs;
use crate::cli::bars::rows_bar;
use sssfactor::budget::{self, human};
use sssfactor::dataset::{NpyDataset, RowSource};
use sssfactor::error::{Error, Result};
use sssfactor::model::Model;
use sssfactor::npy_out::write_npy;
use sssfactor::pipeline::{self, CompressOptions};
use sssfactor::render::image::{compare, default_png_scale, write_diff};
use sssfactor::render::measure;

/// One row of the demo's table.
struct Row {
    terms: usize,
    degree: usize,
    exit_terms: usize,
    bytes: u64,
    ratio: f64,
    rmse: f64,
    psnr: f64,
    spot_psnr: f64,
    passes: usize,
    seconds: f64,
}

const HEADER: [&str; 10] = [
    "T",
    "P",
    "S",
    "file bytes",
    "ratio",
    "RMSE",
    "PSNR dB",
    "spot dB",
    "passes",
    "seconds",
];

impl Row {
    fn cells(&self) -> Vec<String> {
        vec![
            self.terms.to_string(),
            self.degree.to_string(),
            self.exit_terms.to_string(),
            self.bytes.to_string(),
            format!("{:.1}", self.ratio),
            format!("{:.4e}", self.rmse),
            format!("{:.2}", self.psnr),
            format!("{:.2}", self.spot_psnr),
            self.passes.to_string(),
            format!("{:.2}", self.seconds),
        ]
    }
}

/// The report's plots: each file's bytes against its RMSE and against its
/// spot render's PSNR, the files labelled by (T, P, S).
fn charts(rows: &[Row]) -> Result<Vec<sssfactor::report::Figure>> {
    use sssfactor::plot::{Chart, Series, Unit};
    let series = |y: &dyn Fn(&Row) -> f64| {
        vec![Series {
            name: "demo files".into(),
            points: rows.iter().map(|r| (r.bytes as f64, y(r))).collect(),
            labels: rows
                .iter()
                .map(|r| stem((r.terms, r.degree, r.exit_terms)))
                .collect(),
            // marks: the files are points, not a front
            scatter: true,
        }]
    };
    let rmse = Chart {
        title: "RMSE against file size".into(),
        x_label: "file bytes".into(),
        y_label: "RMSE".into(),
        log_x: true,
        log_y: true,
        x_unit: Unit::Bytes,
        series: series(&|r| r.rmse),
    };
    let spot = Chart {
        title: "spot render PSNR against file size".into(),
        x_label: "file bytes".into(),
        y_label: "spot PSNR (dB)".into(),
        log_x: true,
        x_unit: Unit::Bytes,
        series: series(&|r| r.spot_psnr),
        ..Default::default()
    };
    Ok(vec![
        sssfactor::report::results::chart(&rmse, "each file's RMSE over the dataset")?,
        sssfactor::report::results::chart(
            &spot,
            "each file's render against the data's, spot light",
        )?,
    ])
}

/// The printed table's column widths.
const WIDTHS: [usize; 10] = [3, 3, 3, 11, 9, 11, 9, 9, 7, 8];

fn line(cells: &[String]) -> String {
    cells
        .iter()
        .zip(WIDTHS)
        .map(|(c, w)| format!("{c:>w$}"))
        .collect::<Vec<_>>()
        .join(" ")
}

/// The (T, P, S) the demo compresses at: small files, the paper's
/// T = 15, P = 4, and compress's default (last, the one rendered).
const CONFIGS: [(usize, usize, usize); 4] = [(1, 1, 0), (4, 2, 0), (15, 4, 0), (15, 2, 8)];

/// A configuration's name in file names: T15-P2-S8 (no S without exit
/// terms).
fn stem((t, p, s): (usize, usize, usize)) -> String {
    match s {
        0 => format!("T{t}-P{p}"),
        s => format!("T{t}-P{p}-S{s}"),
    }
}

/// The default's name (the last configuration).
fn default_stem() -> String {
    stem(CONFIGS[CONFIGS.len() - 1])
}

/// The files a demo writes into its folder.
fn outputs() -> Vec<String> {
    let mut names: Vec<String> = ["demo.npy", "spot.toml"].map(String::from).to_vec();
    names.extend(CONFIGS.iter().map(|&c| format!("demo-{}.sssf", stem(c))));
    for stem in [
        "render-reference".to_string(),
        format!("render-{}", default_stem()),
    ] {
        names.extend([format!("{stem}.exr"), format!("{stem}.png")]);
    }
    names.extend(["render-diff.png", "report.html"].map(String::from));
    names
}

pub(super) fn demo(a: &DemoArgs, quiet: bool) -> Result<()> {
    let out_dir = super::files::OutputDir::create(&a.output)?;
    let names = outputs();
    let paths: Vec<PathBuf> = names.iter().map(|n| out_dir.path().join(n)).collect();
    let named: Vec<(&str, &Path)> = names
        .iter()
        .zip(&paths)
        .map(|(n, p)| (n.as_str(), p.as_path()))
        .collect();
    sssfactor::output::check_destinations(&named, a.force)?;
    let force = a.force;
    let data_path = a.output.join("demo.npy");
    let (scene, name) = sssfactor::simulate::load("chessboard4")?;
    let sim = sssfactor::simulate::Simulation::new(&scene, &name)?;
    let bar = rows_bar(quiet);
    bar.set_message("simulating demo.npy");
    write_npy(&data_path, &sim, force, budget::DEFAULT_BUDGET, 0, &bar)?;
    bar.finish_and_clear();
    let data = NpyDataset::open(&data_path)?;
    let about = format!(
        "the chessboard4 preset (marble and skin, Jensen et al. 2001), shape {}",
        data.shape()
    );
    outln!(
        "demo dataset: {} ({}), {about}",
        data_path.display(),
        human(data.shape().f32_bytes()),
    )?;
    outln!("{}", line(&HEADER.map(String::from)))?;
    // the example's spot scene (spot.toml), the data rendered once
    let scene_text = sssfactor::render::scene::EXAMPLE;
    let spot = measure::builtin("spot").expect("a built-in scene");
    sssfactor::output::write_file_atomic(
        &a.output.join("spot.toml"),
        force,
        scene_text.as_bytes(),
    )?;
    let reference = measure::Reference::new(&data, "spot", &spot)?;
    let mut rows = Vec::new();
    let mut shown = Vec::new();
    for (t, p, s) in CONFIGS {
        let opts = CompressOptions {
            terms: t,
            degree: p,
            exit_terms: s,
            quantize: Some(sssfactor::quant::DEFAULT_BUDGET),
            ..Default::default()
        };
        let out = a.output.join(format!("demo-{}.sssf", stem((t, p, s))));
        let (model, stats) = pipeline::compress(&data, &opts, &bar)?;
        model.save(&out, force)?;
        let model = Model::open(&out)?;
        let bytes = file_len(&out)?;
        let eval = pipeline::evaluate(&model, &data, bytes, budget::DEFAULT_BUDGET, &[], &bar)?;
        let (error, image) = reference.render(&model)?;
        bar.finish_and_clear();
        let row = Row {
            terms: t,
            degree: p,
            exit_terms: s,
            bytes: eval.size.factored_bytes,
            ratio: eval.size.compression_ratio,
            rmse: eval.accuracy.rmse,
            psnr: eval.accuracy.psnr,
            spot_psnr: error.psnr,
            passes: stats.passes,
            seconds: stats.seconds,
        };
        outln!("{}", line(&row.cells()))?;
        rows.push(row);
        shown.push(Shown {
            label: match s {
                0 => format!("T={t} P={p}, {}", human(bytes)),
                s => format!("T={t} P={p} S={s}, {}", human(bytes)),
            },
            image,
            psnr: error.psnr,
        });
    }
    // the reference and the default's file as images, one white point
    let (ref_img, test) = (reference.image(), &shown[shown.len() - 1]);
    let (white, scale) = (
        ref_img.peak(),
        default_png_scale(ref_img.width, ref_img.height),
    );
    let shown_stem = format!("render-{}", default_stem());
    for (img, stem) in [
        (ref_img, "render-reference"),
        (&test.image, shown_stem.as_str()),
    ] {
        img.write_exr(&a.output.join(format!("{stem}.exr")), force)?;
        img.write_png(
            &a.output.join(format!("{stem}.png")),
            0.0,
            white,
            scale,
            force,
        )?;
    }
    let diff = a.output.join("render-diff.png");
    write_diff(
        ref_img,
        &test.image,
        (DIFF_AMPLIFICATION, scale),
        "|file - data|",
        &diff,
        force,
    )?;
    let cmp = compare(ref_img, &test.image).map_err(Error::Plot)?;
    let d = default_stem();
    outln!(
        "rendered under a spot light (spot.toml): render-reference.png, render-{d}.png \
         (compress's default), render-diff.png (|{d} - reference|, brightest at \
         peak/{DIFF_AMPLIFICATION}): RMSE {:.3e}, PSNR {:.2} dB",
        cmp.rmse,
        cmp.psnr
    )?;
    let mut page = report::page(
        "sssfactor demo",
        &format!(
            "A simulated dataset, {about}, compressed at four (T, P, S) with quantized \
             factors, compress's default last (T = 15, P = 2, S = 8 exit terms), each file \
             measured against the data and rendered under a spot light."
        ),
    );
    page.heading(2, "Dataset")
        .facts(&report::dataset_facts(&data_path, data.shape()));
    page.heading(2, "Files").paragraph(
        "RMSE and PSNR over the whole dataset; spot dB is the PSNR of the file's render \
         against the data's; passes over the data and seconds as measured.",
    );
    page.table(
        "files",
        &HEADER,
        &rows.iter().map(Row::cells).collect::<Vec<_>>(),
    );
    page.figures(&charts(&rows)?);
    report::renders(&mut page, "spot (spot.toml)", ref_img, &shown)?;
    let report_path = a.output.join("report.html");
    page.write(&report_path, force)?;
    outln!(
        "files are in {}; open {} in a browser; try: sssfactor inspect {}",
        a.output.display(),
        report_path.display(),
        a.output
            .join(format!("demo-{}.sssf", default_stem()))
            .display()
    )?;
    Ok(())
}
