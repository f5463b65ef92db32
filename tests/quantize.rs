//! Quantized sections (format version 2): what quantizing costs is what
//! the header says, never more than the budget, and the file decodes to
//! exactly the values that were measured.

mod common;

use common::*;
use sssfactor::dataset::{MemoryDataset, RowSource, Shape};
use sssfactor::model::LimitedBy;
use sssfactor::model::{Model, Representation};
use sssfactor::pipeline::{self, CompressOptions, ModelRows};
use sssfactor::quant::DEFAULT_BUDGET;

fn options(t: usize, p: usize, quantize: Option<f64>) -> CompressOptions {
    CompressOptions {
        terms: t,
        degree: p,
        quantize,
        ..Default::default()
    }
}

/// A dataset of `rank` smooth material profiles mixed per light point,
/// with a multiplicative per-row brightness and noise, seeded.
fn noisy(seed: u64, h: usize, w: usize, k: usize, scale: f64) -> MemoryDataset {
    let shape = Shape {
        h: h as u64,
        w: w as u64,
        kh: k as u64,
        kw: k as u64,
        c: 3,
    };
    let mut rng = Rng(seed);
    let mut data = Vec::with_capacity(shape.rows() * shape.row_len());
    let centre = (k / 2) as f64;
    for iy in 0..h {
        for ix in 0..w {
            let bright = 1.0 + 0.5 * ((iy as f64 * 0.3).sin() * (ix as f64 * 0.2).cos());
            let width = 1.0 + 0.4 * ((iy + 2 * ix) as f64 * 0.15).sin().abs();
            for dy in 0..k {
                for dx in 0..k {
                    let r2 = (dy as f64 - centre).powi(2) + (dx as f64 - centre).powi(2);
                    for c in 0..3 {
                        let profile = (-r2 / (width * (1.0 + 0.3 * c as f64))).exp();
                        let v = bright * profile * (1.0 + 0.02 * rng.next());
                        data.push((v * scale) as f32);
                    }
                }
            }
        }
    }
    MemoryDataset::new(shape, data).unwrap()
}

/// Compresses `data` quantized and not, and checks every promise of the
/// quantized file; returns (quantized, unquantized) models.
fn check(name: &str, data: &MemoryDataset, t: usize, p: usize, budget: f64) -> (Model, Model) {
    let (q, _) = pipeline::compress(data, &options(t, p, Some(budget)), &hidden())
        .unwrap_or_else(|e| panic!("{name}: {e}"));
    let (plain, _) = pipeline::compress(data, &options(t, p, None), &hidden()).unwrap();
    let info = q.header.quantization.as_ref().expect("a quantized header");
    // the unquantized fit measured in the pass is the f32 file's: the same
    // coefficients' error in exact arithmetic, so it differs from the f32
    // file's measured error by no more than the f32 rounding of the
    // reconstruction (2^-24 of each value)
    let fit = &plain.header.fit;
    let rounding = (fit.data_rms + fit.rmse) / (1u64 << 24) as f64;
    assert!(
        (info.unquantized.rmse - fit.rmse).abs() <= 1.01 * rounding,
        "{name}: the quantized pass's unquantized RMSE {} against the f32 file's {}",
        info.unquantized.rmse,
        fit.rmse
    );
    // never more than the budget, unless f32 precision set the steps
    if info.limited_by == LimitedBy::Budget {
        assert!(
            info.added_mse_fraction <= budget,
            "{name}: quantizing added {} of the MSE, budget {budget}",
            info.added_mse_fraction
        );
    } else {
        assert_eq!(info.limited_by, LimitedBy::Precision, "{name}");
        let rms = q.header.fit.data_rms;
        assert!(
            q.header.fit.rmse <= plain.header.fit.rmse + 1e-6 * rms,
            "{name}: at f32 precision, RMSE {} against {} (data RMS {rms})",
            q.header.fit.rmse,
            plain.header.fit.rmse
        );
    }
    // the header's RMSE is the decoded file's, computed independently
    let bytes = {
        let mut v = Vec::new();
        q.write_to(&mut v).unwrap();
        v
    };
    let read = Model::from_bytes(std::path::Path::new(name), &bytes).unwrap();
    let decoded = read_all(&ModelRows(&read));
    assert!(decoded.iter().all(|v| v.is_finite()), "{name}");
    let measured = rmse(&decoded, data.data());
    let header = q.header.fit.rmse;
    assert!(
        (measured - header).abs() <= 1e-9 * header.max(1e-300),
        "{name}: decoded RMSE {measured:e}, header {header:e}"
    );
    // the file holds what was fitted, and writes back to the same bytes
    assert_eq!(
        decoded,
        read_all(&ModelRows(&q)),
        "{name}: decoded as fitted"
    );
    let mut again = Vec::new();
    read.write_to(&mut again).unwrap();
    assert!(
        again == bytes,
        "{name}: a read file writes back identically"
    );
    (q, plain)
}

#[test]
fn quantizing_never_adds_more_than_its_budget_on_random_datasets() {
    for seed in 1..=4u64 {
        let (h, w) = (10 + seed as usize * 3, 12 + seed as usize * 2);
        let k = [5, 7, 9, 11][seed as usize - 1];
        let data = noisy(seed, h, w, k, 10f64.powi(seed as i32 - 2));
        for (t, p) in [(2, 1), (6, 3)] {
            let (q, plain) = check(
                &format!("seed {seed} T={t} P={p}"),
                &data,
                t,
                p,
                DEFAULT_BUDGET,
            );
            let (a, b) = (q.encoded_len().unwrap(), plain.encoded_len().unwrap());
            assert!(a * 2 < b, "seed {seed}: quantized {a} bytes, f32 {b}");
        }
    }
}

#[test]
fn quantizing_hard_cases_stays_within_budget() {
    let base = noisy(9, 12, 12, 7, 1.0);
    let shape = base.shape();
    let len = shape.row_len();
    let scaled = |s: f32| -> MemoryDataset {
        MemoryDataset::new(shape, base.data().iter().map(|v| v * s).collect()).unwrap()
    };
    // zeros, one bright row among zeros, constant rows, the scales
    let zeros = MemoryDataset::new(shape, vec![0.0; base.data().len()]).unwrap();
    let mut one = vec![0.0f32; base.data().len()];
    one[37 * len..38 * len].copy_from_slice(&base.data()[37 * len..38 * len]);
    let one = MemoryDataset::new(shape, one).unwrap();
    let constant = MemoryDataset::new(shape, vec![0.25; base.data().len()]).unwrap();
    let mut mixed = base.data().to_vec();
    for (r, row) in mixed.chunks_exact_mut(len).enumerate() {
        let s = 10f32.powi((r % 9) as i32 * 4 - 16);
        row.iter_mut().for_each(|v| *v *= s);
    }
    let mixed = MemoryDataset::new(shape, mixed).unwrap();
    for (name, data) in [
        ("zeros", zeros),
        ("one bright row", one),
        ("constant rows", constant),
        ("1e-30 scale", scaled(1e-30)),
        ("1e30 scale", scaled(1e30)),
        ("rows from 1e-16 to 1e16", mixed),
    ] {
        let (q, _) = check(name, &data, 4, 2, DEFAULT_BUDGET);
        if name == "zeros" {
            assert_eq!(q.header.fit.zero_rows, shape.rows() as u64);
        }
    }
}

#[test]
fn a_larger_budget_gives_a_smaller_file_within_it() {
    let data = noisy(5, 16, 16, 9, 1.0);
    let sizes: Vec<u64> = [0.005, DEFAULT_BUDGET, 0.2]
        .iter()
        .map(|&b| {
            check(&format!("budget {b}"), &data, 6, 3, b)
                .0
                .encoded_len()
                .unwrap()
        })
        .collect();
    assert!(
        sizes[0] > sizes[1] && sizes[1] > sizes[2],
        "bytes for budgets 0.5%, 2%, 20%: {sizes:?}"
    );
}

#[test]
fn quantized_results_do_not_depend_on_threads_or_memory() {
    let data = noisy(3, 20, 18, 9, 1.0);
    let run = |threads: usize, budget: u64| {
        // one solver (auto's choice depends on the budget)
        let opts = CompressOptions {
            mem_budget: budget,
            solver: sssfactor::solve::Solver::Gram,
            ..options(6, 3, Some(DEFAULT_BUDGET))
        };
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        let model = pool.install(|| pipeline::compress(&data, &opts, &hidden()).unwrap().0);
        let mut bytes = Vec::new();
        model.write_to(&mut bytes).unwrap();
        bytes
    };
    let reference = run(2, 1 << 30);
    assert!(run(1, 1 << 30) == reference, "1 thread against 2");
    assert!(
        run(2, 14 << 20) == reference,
        "a 14 MiB budget against 1 GiB"
    );
}

#[test]
fn quantized_baselines_hold_their_budget_and_decode_to_what_was_measured() {
    use sssfactor::pipeline::nmf_fit::{self, Baseline, NmfOptions};
    let data = noisy(6, 40, 36, 9, 1.0);
    for method in [Baseline::Nmf, Baseline::Peers] {
        for rank in [2, 4] {
            let name = format!("{method:?} K={rank}");
            let opts = |quantize| NmfOptions {
                method,
                rank,
                quantize,
                ..Default::default()
            };
            let (q, _) = nmf_fit::fit(&data, &opts(Some(DEFAULT_BUDGET)), &hidden()).unwrap();
            let (plain, _) = nmf_fit::fit(&data, &opts(None), &hidden()).unwrap();
            let info = q.header.quantization.as_ref().expect("quantized");
            assert_eq!(
                info.unquantized,
                plain.header.fit.clone().into(),
                "{name}: the f32 file's fit"
            );
            assert!(
                info.limited_by == LimitedBy::Precision
                    || info.added_mse_fraction <= DEFAULT_BUDGET,
                "{name}: added {}",
                info.added_mse_fraction
            );
            let mut bytes = Vec::new();
            Representation::write_to(&q, &mut bytes).unwrap();
            let read = sssfactor::model::AnyModel::from_bytes(std::path::Path::new(&name), &bytes)
                .unwrap();
            let decoded = read_all(&ModelRows(&read));
            assert_eq!(
                decoded,
                read_all(&ModelRows(&q)),
                "{name}: decoded as fitted"
            );
            let measured = rmse(&decoded, data.data());
            assert!(
                (measured - q.header.fit.rmse).abs() <= 1e-9 * measured,
                "{name}"
            );
            let mut again = Vec::new();
            read.write_to(&mut again).unwrap();
            assert!(again == bytes, "{name}: written back identically");
            let f32_bytes = plain.encoded_len().unwrap();
            assert!(
                bytes.len() as u64 * 2 < f32_bytes,
                "{name}: {} against {f32_bytes}",
                bytes.len()
            );
        }
    }
}
