//! `demo`: the built-in dataset compressed at several (T, P), evaluated,
//! tabulated and rendered.

use super::file_len;
use super::outln;
use crate::cli::args::DemoArgs;
use crate::cli::bars::rows_bar;
use sssfactor::budget::{self, human};
use sssfactor::dataset::{NpyDataset, RowSource};
use sssfactor::error::{Error, Result};
use sssfactor::model::{AnyModel, Model};
use sssfactor::npy_out::write_npy;
use sssfactor::pipeline::{self, CompressOptions};

pub(super) fn demo(a: &DemoArgs, quiet: bool) -> Result<()> {
    std::fs::create_dir_all(&a.output).map_err(|e| Error::io(&a.output, e))?;
    let data_path = a.output.join("demo.npy");
    let (scene, name) = sssfactor::simulate::load("chessboard4")?;
    let sim = sssfactor::simulate::Simulation::new(&scene, &name)?;
    let bar = rows_bar(quiet);
    bar.set_message("simulating demo.npy");
    write_npy(&data_path, &sim, true, budget::DEFAULT_BUDGET, 0, &bar)?;
    bar.finish_and_clear();
    let data = NpyDataset::open(&data_path)?;
    outln!(
        "demo dataset: {} ({}), the chessboard4 preset (marble and skin, Jensen et al. 2001), shape {}",
        data_path.display(),
        human(data.shape().f32_bytes()),
        data.shape()
    )?;
    outln!(
        "{:>3} {:>3} {:>11} {:>9} {:>11} {:>9} {:>9} {:>7} {:>8}",
        "T",
        "P",
        "file bytes",
        "ratio",
        "RMSE",
        "PSNR dB",
        "spot dB",
        "passes",
        "seconds"
    )?;
    let spot = [(
        "spot".to_string(),
        sssfactor::render::measure::builtin("spot").expect("a built-in scene"),
    )];
    for (t, p) in [(1, 1), (4, 2), (8, 4), (15, 4)] {
        let opts = CompressOptions {
            terms: t,
            degree: p,
            quantize: Some(sssfactor::quant::DEFAULT_BUDGET),
            ..Default::default()
        };
        let out = a.output.join(format!("demo-T{t}-P{p}.sssf"));
        let (model, stats) = pipeline::compress(&data, &opts, &bar)?;
        model.save(&out, true)?;
        let report = pipeline::evaluate(
            &Model::open(&out)?,
            &data,
            file_len(&out)?,
            budget::DEFAULT_BUDGET,
            &spot,
            &bar,
        )?;
        bar.finish_and_clear();
        outln!(
            "{t:>3} {p:>3} {:>11} {:>9.1} {:>11.4e} {:>9.2} {:>9.2} {:>7} {:>8.2}",
            report.factored_bytes,
            report.compression_ratio,
            report.rmse,
            report.psnr,
            report.renders[0].psnr,
            stats.passes,
            stats.seconds
        )?;
    }
    // the reference and the T = 15, P = 4 file under the example's spot
    let scene = sssfactor::render::RenderScene::parse(
        &a.output.join("spot.toml"),
        sssfactor::render::scene::EXAMPLE,
    )?;
    std::fs::write(
        a.output.join("spot.toml"),
        sssfactor::render::scene::EXAMPLE,
    )
    .map_err(|e| Error::io(a.output.join("spot.toml"), e))?;
    let reference = sssfactor::render::render(&sssfactor::render::Material::Data(data), &scene)?;
    let model = AnyModel::open(&a.output.join("demo-T15-P4.sssf"))?;
    let test = sssfactor::render::render(&sssfactor::render::Material::Model(model), &scene)?;
    use sssfactor::render::image::{FloatImage, compare, diff_path, write_diff};
    let image =
        |r: sssfactor::render::Rendered| FloatImage::new(r.width, r.height, r.channels, r.pixels);
    let (ref_img, test_img) = (image(reference), image(test));
    let white = ref_img.peak();
    for (img, stem) in [(&ref_img, "render-reference"), (&test_img, "render-T15-P4")] {
        img.write_exr(&a.output.join(format!("{stem}.exr")), true)?;
        img.write_png(&a.output.join(format!("{stem}.png")), 0.0, white, true)?;
    }
    let diff = diff_path(&a.output.join("render-diff.png"), 20.0);
    write_diff(&ref_img, &test_img, 20.0, &diff, true)?;
    let cmp = compare(&ref_img, &test_img).map_err(Error::Plot)?;
    outln!(
        "rendered under a spot light (spot.toml): render-reference.png, render-T15-P4.png, {}: \
         RMSE {:.3e}, PSNR {:.2} dB",
        diff.file_name().unwrap_or_default().to_string_lossy(),
        cmp.rmse,
        cmp.psnr
    )?;
    outln!(
        "files are in {}; try: sssfactor inspect {}",
        a.output.display(),
        a.output.join("demo-T15-P4.sssf").display()
    )?;
    Ok(())
}
