//! `compress --max-abs-error EPS` (issue 37, docs/guarantees.md "The
//! point-wise bound"): every decoded value lies within EPS of the data,
//! measured here on the decoded arrays themselves, on presets, noise and
//! hard numerical cases; random access (`Model::rd`) and decode agree bit
//! for bit across blocks of every predictor; the bytes do not depend on
//! the threads or the memory budget; a bound float32 cannot keep is
//! refused naming the least one, and nothing is written.

mod common;

use std::path::Path;

use common::cli::{ok, refused, run, s};
use common::*;
use serde_json::Value;
use sssfactor::dataset::{MemoryDataset, NpyDataset, Shape};
use sssfactor::model::Model;
use sssfactor::pipeline::{self, CompressOptions};

/// The largest |decoded − data| over every value, in f64.
fn worst(decoded: &[f32], data: &[f32]) -> f64 {
    decoded
        .iter()
        .zip(data)
        .map(|(a, b)| (*a as f64 - *b as f64).abs())
        .fold(0.0, f64::max)
}

fn npy(path: &Path) -> Vec<f32> {
    read_all(&NpyDataset::open(path).unwrap())
}

/// `compress DATA -o MODEL --max-abs-error EPS` with `extra`, decoded into
/// `decoded`: the summary and the decoded values.
fn corrected(
    data: &str,
    model: &str,
    decoded: &str,
    eps: &str,
    extra: &[&str],
) -> (Value, Vec<f32>) {
    let mut args = vec![
        "compress",
        data,
        "-o",
        model,
        "-q",
        "--json",
        "--force",
        "--max-abs-error",
        eps,
    ];
    args.extend_from_slice(extra);
    let out = ok(&run(&args));
    ok(&run(&["decode", model, "-o", decoded, "-q", "--force"]));
    (out, npy(Path::new(decoded)))
}

#[test]
fn every_decoded_value_lies_within_the_bound() {
    let tmp = tempfile::tempdir().unwrap();
    let p = |n: &str| s(&tmp.path().join(n));
    for (preset, grid, kernel) in [("veined-marble", 24, 9), ("chessboard8", 32, 7)] {
        let data = p(&format!("{preset}.npy"));
        common::cli::simulate(preset, &data, grid, kernel);
        let x = npy(Path::new(&data));
        let peak = x.iter().fold(0.0f32, |a, b| a.max(b.abs())) as f64;
        let mut sizes = Vec::new();
        for rel in [1e-2, 1e-3, 1e-4] {
            let eps = rel * peak;
            let (model, decoded) = (p("m.sssf"), p("m.npy"));
            let e = format!("{eps:e}");
            let (out, d) = corrected(&data, &model, &decoded, &e, &[]);
            let got = worst(&d, &x);
            assert!(got <= eps, "{preset} at {e}: decoded {got:e} from the data");
            // the pass's own measurement is the decoded values'
            assert_eq!(out["max_abs_err"].as_f64().unwrap(), got, "{preset} at {e}");
            let eval = common::cli::eval_json(Path::new(&model), &data);
            assert_eq!(eval["max_abs_err"].as_f64().unwrap(), got);
            sizes.push(std::fs::metadata(&model).unwrap().len());
        }
        // a tighter bound costs bytes
        assert!(
            sizes[0] < sizes[1] && sizes[1] < sizes[2],
            "{preset}: {sizes:?}"
        );
    }
}

/// A dataset of `shape` from `f(row, value index)`.
fn dataset(shape: Shape, f: impl Fn(usize, usize) -> f32) -> MemoryDataset {
    let n = shape.row_len();
    let data = (0..shape.rows() * n).map(|i| f(i / n, i % n)).collect();
    MemoryDataset::new(shape, data).unwrap()
}

#[test]
fn hard_cases_keep_the_bound() {
    let shape = Shape {
        h: 12,
        w: 10,
        kh: 5,
        kw: 7,
        c: 3,
    };
    let mut rng = Rng(9);
    let noise: Vec<f32> = (0..shape.rows() * shape.row_len())
        .map(|_| rng.next() as f32)
        .collect();
    let n = shape.row_len();
    let cases: Vec<(&str, MemoryDataset)> = vec![
        // values the model cannot hold at all
        ("white noise", dataset(shape, |r, i| noise[r * n + i])),
        // ten decades in one dataset: the bound is absolute
        (
            "dynamic range",
            dataset(shape, |r, i| {
                10f32.powi((r % 11) as i32 - 6) * (1.0 + (i % 5) as f32)
            }),
        ),
        // zero rows beside bright ones
        (
            "zero rows",
            dataset(shape, |r, i| {
                if r % 3 == 0 {
                    0.0
                } else {
                    0.2 / (1 + i % 9) as f32
                }
            }),
        ),
        // negative values and a constant
        (
            "signed",
            dataset(shape, |r, i| ((r * 7 + i) % 13) as f32 * 0.1 - 0.6),
        ),
    ];
    for (name, data) in &cases {
        let x = read_all(data);
        let peak = x.iter().fold(0.0f32, |a, b| a.max(b.abs())) as f64;
        for eps in [1e-2 * peak, 1e-5 * peak] {
            let opts = CompressOptions {
                terms: 3,
                degree: 2,
                quantize: Some(0.02),
                exit_terms: 2,
                max_abs_error: Some(eps),
                ..Default::default()
            };
            let (model, _) = pipeline::compress(data, &opts, &hidden())
                .unwrap_or_else(|e| panic!("{name} at {eps:e}: {e}"));
            let decoded = model.decode_all();
            let got = worst(decoded.as_slice().unwrap(), &x);
            assert!(got <= eps, "{name} at {eps:e}: {got:e}");
            assert_eq!(model.header.fit.max_abs_err, got, "{name}");
        }
    }
}

#[test]
fn random_access_and_reading_back_give_decode_bits_in_every_block() {
    let tmp = tempfile::tempdir().unwrap();
    let p = |n: &str| s(&tmp.path().join(n));
    // 64 x 64 lights of 21 x 21 x 3: several blocks of six light-grid rows
    let data = p("d.npy");
    common::cli::simulate("marble", &data, 64, 21);
    let mut predictors = [0u64; 4];
    // the default model kept at the loosest bound (its blocks predicted
    // from the model), the run's choice at the others
    let given: &[&str] = &["-T", "15", "-P", "2", "--exit-terms", "8"];
    for (eps, opts) in [("1e-3", given), ("1e-4", &[][..]), ("2e-5", &[][..])] {
        let (model, decoded) = (p("m.sssf"), p("m.npy"));
        let (out, d) = corrected(&data, &model, &decoded, eps, opts);
        assert!(out["correction"]["blocks"].as_u64().unwrap() > 4);
        for (n, c) in predictors
            .iter_mut()
            .zip(out["correction"]["predictors"].as_array().unwrap())
        {
            *n += c.as_u64().unwrap();
        }
        let m = Model::open(Path::new(&model)).unwrap();
        let shape = m.shape();
        assert_eq!(m.decode_all().as_slice().unwrap(), &d[..]);
        let (kh, kw, c) = (shape.kh as i64, shape.kw as i64, shape.c as usize);
        let mut rng = Rng(3);
        for _ in 0..3000 {
            let mut pick = |n: u64| ((rng.next() + 1.0) * 0.5 * n as f64) as usize % n as usize;
            let (iy, ix) = (pick(shape.h), pick(shape.w));
            let (dy, dx, ch) = (pick(shape.kh) as i64, pick(shape.kw) as i64, pick(shape.c));
            let xo = (iy as i64 + dy - kh / 2, ix as i64 + dx - kw / 2);
            let row = iy * shape.w as usize + ix;
            let at = row * shape.row_len() + ((dy * kw + dx) as usize) * c + ch;
            assert_eq!(
                m.rd((iy, ix), xo, ch).to_bits(),
                d[at].to_bits(),
                "{eps} ({iy}, {ix})"
            );
        }
    }
    // the blocks met the model's predictor and the neighbours'
    assert!(
        predictors[0] > 0 && predictors[1..].iter().sum::<u64>() > 0,
        "{predictors:?}"
    );
}

#[test]
fn the_file_depends_on_neither_threads_nor_budget() {
    let tmp = tempfile::tempdir().unwrap();
    let p = |n: &str| s(&tmp.path().join(n));
    let data = p("d.npy");
    common::cli::simulate("veined-marble", &data, 64, 11);
    let mut files = Vec::new();
    for (i, extra) in [
        ["--threads", "1"],
        ["--threads", "2"],
        ["--mem-budget", "96M"],
    ]
    .iter()
    .enumerate()
    {
        let model = p(&format!("m{i}.sssf"));
        let mut args = vec![
            "compress",
            &data,
            "-o",
            &model,
            "-q",
            "--max-abs-error",
            "1e-4",
        ];
        args.extend_from_slice(extra);
        ok(&run(&args));
        files.push(std::fs::read(&model).unwrap());
    }
    assert!(files.windows(2).all(|w| w[0] == w[1]));
}

#[test]
fn bounds_the_tool_cannot_keep_are_refused_and_nothing_is_written() {
    let tmp = tempfile::tempdir().unwrap();
    let p = |n: &str| s(&tmp.path().join(n));
    let data = p("d.npy");
    common::cli::simulate("chessboard8", &data, 16, 7);
    let model = p("m.sssf");
    // below what float32 values near the data's peak can be placed at
    let out = run(&["compress", &data, "-o", &model, "--max-abs-error", "1e-12"]);
    refused(&out, "--max-abs-error");
    refused(&out, "at least");
    assert!(!Path::new(&model).exists());
    for bad in ["0", "-1e-3", "nan"] {
        let out = run(&["compress", &data, "-o", &model, "--max-abs-error", bad]);
        assert_eq!(out.status.code(), Some(2), "{bad}: {out:?}");
    }
    let out = run(&[
        "compress",
        &data,
        "-o",
        &model,
        "--max-abs-error",
        "1e-3",
        "--method",
        "nmf",
    ]);
    refused(&out, "--max-abs-error");
    assert!(!Path::new(&model).exists());
}

#[test]
fn error_targets_below_every_model_are_met_by_a_correction_layer() {
    let tmp = tempfile::tempdir().unwrap();
    let p = |n: &str| s(&tmp.path().join(n));
    let data = p("d.npy");
    common::cli::simulate("chessboard8", &data, 24, 9);
    let x = npy(Path::new(&data));
    // the most accurate file the models make here, without a layer
    let far = run(&[
        "compress",
        &data,
        "-o",
        &p("none.sssf"),
        "--no-correction",
        "--target-rmse",
        "1e-5",
    ]);
    refused(&far, "--target-rmse");
    for (flag, value) in [("--target-rmse", "1e-5"), ("--target-psnr", "80")] {
        let file = p("t.sssf");
        let out = ok(&run(&[
            "compress", &data, "-o", &file, "--json", "-q", "--force", flag, value,
        ]));
        assert!(out["correction"].is_object(), "{out}");
        let eval = common::cli::eval_json(Path::new(&file), &data);
        let decoded = p("t.npy");
        ok(&run(&["decode", &file, "-o", &decoded, "-q", "--force"]));
        let d = npy(Path::new(&decoded));
        let sse: f64 = d
            .iter()
            .zip(&x)
            .map(|(a, b)| (*a as f64 - *b as f64).powi(2))
            .sum();
        let rmse = (sse / x.len() as f64).sqrt();
        assert!((rmse - eval["rmse"].as_f64().unwrap()).abs() <= 1e-9 * rmse);
        match flag {
            "--target-rmse" => assert!(rmse <= 1e-5, "{rmse}"),
            _ => assert!(eval["psnr"].as_f64().unwrap() >= 80.0, "{eval}"),
        }
        // and the layer's own bound holds
        let eps = out["correction"]["max_abs_error"].as_f64().unwrap();
        assert!(worst(&d, &x) <= eps);
    }
}

#[test]
fn blocks_that_do_not_start_a_light_grid_row_decode_alike() {
    let tmp = tempfile::tempdir().unwrap();
    let data = s(&tmp.path().join("d.npy"));
    common::cli::simulate("veined-marble", &data, 16, 7);
    let source = NpyDataset::open(Path::new(&data)).unwrap();
    let x = read_all(&source);
    let opts = CompressOptions {
        terms: 2,
        degree: 1,
        quantize: Some(0.02),
        ..Default::default()
    };
    let (model, _) = pipeline::compress(&source, &opts, &hidden()).unwrap();
    let never = || Ok(());
    // blocks of 16 + 5 rows (rows with a left neighbour and one above but
    // none above-left), blocks of one row, and one block; each predictor
    // alone
    use sssfactor::model::correction::Predictor;
    let cases = [(1e-4, 21), (3e-5, 1), (1e-4, 256)]
        .into_iter()
        .flat_map(|(e, r)| Predictor::ALL.map(|p| (e, r, p)));
    for (eps, rows, pred) in cases {
        let blocks = pipeline::correct::Blocks {
            rows,
            predictors: &[pred],
        };
        let (m, stats) = pipeline::correct::correct_in_blocks(
            model.clone(),
            &source,
            eps,
            blocks,
            1 << 30,
            &hidden(),
            &never,
        )
        .unwrap();
        assert_eq!(stats.predictors[pred as usize], stats.blocks, "{stats:?}");
        let decoded = m.decode_all();
        let d = decoded.as_slice().unwrap();
        assert!(worst(d, &x) <= eps);
        // read back, and single values, as decoded
        let file = tmp.path().join(format!("m{rows}-{pred:?}.sssf"));
        sssfactor::model::Representation::save(&m, &file, true).unwrap();
        let back = Model::open(&file).unwrap();
        assert_eq!(back.decode_all().as_slice().unwrap(), d);
        let shape = back.shape();
        for row in (0..shape.rows()).step_by(7) {
            let (iy, ix) = (row / 16, row % 16);
            let at = row * shape.row_len() + (2 * 7 + 5) * 3 + 1;
            let xo = (iy as i64 + 2 - 3, ix as i64 + 5 - 3);
            assert_eq!(back.rd((iy, ix), xo, 1).to_bits(), d[at].to_bits());
        }
    }
}

#[test]
fn a_layer_estimated_from_every_block_is_the_layer_s_frames() {
    let tmp = tempfile::tempdir().unwrap();
    let data = s(&tmp.path().join("c.npy"));
    // three blocks of 16 light-grid rows
    common::cli::simulate("chessboard8", &data, 48, 15);
    let source = NpyDataset::open(Path::new(&data)).unwrap();
    let opts = CompressOptions {
        terms: 2,
        degree: 1,
        ..Default::default()
    };
    let (model, _) = pipeline::compress(&source, &opts, &hidden()).unwrap();
    let never = || Ok(());
    use pipeline::correct::{correct, estimate};
    for eps in [1e-3, 1e-5] {
        let e = estimate::estimate(&model, &source, eps, 1 << 30, &never).unwrap();
        let (m, stats) = correct(model.clone(), &source, eps, 1 << 30, &hidden(), &never).unwrap();
        assert_eq!(e.blocks, stats.blocks);
        assert_eq!(e.values as usize, read_all(&source).len());
        // the estimate codes each block as the pass does: its bytes are
        // the layer's frames
        let frames = m.header.correction.as_ref().unwrap().data_bytes;
        assert_eq!(e.bytes, frames as f64, "at {eps:e}");
        // and within any budget the pass accepts, the same
        let small = estimate::estimate(&model, &source, eps, 96 << 20, &never).unwrap();
        assert_eq!(small.bytes, e.bytes);
        // its RMSE is the decoded layer's, measured here
        let x = read_all(&source);
        let decoded = m.decode_all();
        let measured = rmse(decoded.as_slice().unwrap(), &x);
        assert!(
            (e.rmse() - measured).abs() <= 1e-9 * measured,
            "{} {measured}",
            e.rmse()
        );
    }
    // several models from one read of each block: each model's own estimate
    let tiny = CompressOptions {
        terms: 1,
        degree: 0,
        ..Default::default()
    };
    let (other, _) = pipeline::compress(&source, &tiny, &hidden()).unwrap();
    let both = estimate::estimate_each(&[&model, &other], &source, 1e-4, 1 << 30, &never).unwrap();
    for (m, e) in [&model, &other].into_iter().zip(&both) {
        let alone = estimate::estimate(m, &source, 1e-4, 1 << 30, &never).unwrap();
        assert_eq!(
            (e.bytes, e.sse, e.values),
            (alone.bytes, alone.sse, alone.values)
        );
    }
    assert_ne!(
        both[0].bytes, both[1].bytes,
        "the two models' layers differ"
    );
}
