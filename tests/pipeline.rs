//! The core pipeline against independent computations.

mod common;

use common::*;
use sssfactor::dataset::{MemoryDataset, NpyDataset, RowSource, Shape};
use sssfactor::model::Model;
use sssfactor::pipeline::{self, CompressOptions, ModelRows};
use sssfactor::solve::Solver;
use sssfactor::synth::{Pattern, Synthetic};

/// The synthetic veins material with a little deterministic noise.
fn noisy_veins(grid: usize, k: usize) -> MemoryDataset {
    let synth = Synthetic::new((grid, grid), (k, k), 3, Pattern::Veins(7.0));
    let mut data = read_all(&synth);
    let mut rng = Rng(3);
    for v in data.iter_mut() {
        *v += (rng.next() * 2e-4) as f32;
    }
    MemoryDataset::new(synth.shape(), data).unwrap()
}

#[test]
fn exact_low_rank_structure_is_recovered() {
    let data = low_rank_dataset(12, 10, 9, 3);
    let model = compress(&data, 3, 2);
    let decoded = read_all(&ModelRows(&model));
    let truth = data.data();
    let rel = rmse(&decoded, truth) / rmse(truth, &vec![0.0; truth.len()]);
    assert!(rel < 1e-5, "relative error {rel:e}");
    // T larger than the rank stops at the rank and stays exact
    let model = compress(&data, 8, 2);
    assert_eq!(
        model.header.solver.effective_terms, 3,
        "{:?}",
        model.header.solver
    );
    let decoded = read_all(&ModelRows(&model));
    assert!(rmse(&decoded, truth) / rmse(truth, &vec![0.0; truth.len()]) < 1e-5);
}

#[test]
fn rmse_is_within_two_percent_of_an_exact_f64_implementation() {
    let data = noisy_veins(20, 9);
    for (t, p) in [(2, 1), (5, 3), (10, 4)] {
        let model = compress(&data, t, p);
        let ours = rmse(&read_all(&ModelRows(&model)), data.data());
        let reference = rmse(
            &reference_model(&data.shape(), data.data(), t, p),
            data.data(),
        );
        eprintln!(
            "T={t} P={p}: ours {ours:e} reference {reference:e} ratio {:.4}",
            ours / reference
        );
        // docs/method.md: equal to four digits (measured ratios 1.0000)
        assert!(
            (ours / reference - 1.0).abs() <= 1e-4,
            "T={t} P={p}: ours {ours:e} vs reference {reference:e}"
        );
        // and the header's measured RMSE is the decoded one
        assert!(
            (model.header.fit.rmse - ours).abs() <= 1e-9 + 1e-6 * ours,
            "{} vs {ours}",
            model.header.fit.rmse
        );
    }
}

#[test]
fn eval_agrees_with_an_independent_measurement_of_the_decoded_file() {
    let dir = tempfile::tempdir().unwrap();
    let data = noisy_veins(16, 7);
    let npy = dir.path().join("d.npy");
    data.save(&npy, false).unwrap();
    let src = NpyDataset::open(&npy).unwrap();
    let model = compress(&src, 4, 2);
    let sssf = dir.path().join("m.sssf");
    model.save(&sssf, false).unwrap();
    let reopened = Model::open(&sssf).unwrap();
    let out = dir.path().join("decoded.npy");
    pipeline::decode(&reopened, &out, false, 1 << 30, &hidden()).unwrap();
    let decoded = read_all(&NpyDataset::open(&out).unwrap());
    let independent = rmse(&decoded, data.data());
    let bytes = std::fs::metadata(&sssf).unwrap().len();
    let report = pipeline::evaluate(&reopened, &src, bytes, 1 << 30, &[], &hidden()).unwrap();
    // the same f32 values summed in another order: equal to rounding
    assert!(
        (report.accuracy.rmse - independent).abs() <= 1e-9 * independent,
        "{} vs {independent}",
        report.accuracy.rmse
    );
    let peak = data.data().iter().cloned().fold(f32::MIN, f32::max) as f64;
    assert!((report.accuracy.psnr - 20.0 * (peak / independent).log10()).abs() < 1e-7);
    assert_eq!(report.size.original_bytes, data.shape().f32_bytes());
    assert_eq!(report.size.factored_bytes, bytes);
}

fn round_trip(data: &MemoryDataset, t: usize, p: usize) -> Vec<f32> {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("m.sssf");
    compress(data, t, p).save(&path, false).unwrap();
    let model = Model::open(&path).unwrap();
    assert_eq!(model.shape(), data.shape());
    read_all(&ModelRows(&model))
}

#[test]
fn zero_dataset_round_trips_to_zeros() {
    let data = MemoryDataset::new(Shape::new(4, 5, 3, 3, 3), vec![0.0; 4 * 5 * 27]).unwrap();
    let out = round_trip(&data, 15, 4);
    assert!(out.iter().all(|&v| v == 0.0));
}

#[test]
fn one_row_dataset_round_trips() {
    let full = Synthetic::new((1, 1), (7, 7), 3, Pattern::Uniform);
    let data = MemoryDataset::new(full.shape(), read_all(&full)).unwrap();
    let out = round_trip(&data, 3, 2);
    let rel = rmse(&out, data.data()) / rmse(data.data(), &vec![0.0; out.len()]);
    assert!(rel < 1e-3, "{rel}");
}

#[test]
fn one_by_one_kernel_round_trips() {
    let shape = Shape::new(6, 7, 1, 1, 3);
    let mut rng = Rng(11);
    let values: Vec<f32> = (0..42 * 3)
        .map(|_| (rng.next().abs() + 0.1) as f32)
        .collect();
    let data = MemoryDataset::new(shape, values).unwrap();
    let out = round_trip(&data, 2, 4);
    // one offset per row: the max and P=0 term already give every channel exactly
    assert!(
        rmse(&out, data.data()) < 1e-6,
        "{}",
        rmse(&out, data.data())
    );
}

#[test]
fn mapped_and_in_memory_sources_give_identical_files_for_any_budget_and_threads() {
    let dir = tempfile::tempdir().unwrap();
    let data = noisy_veins(24, 9);
    let npy = dir.path().join("d.npy");
    data.save(&npy, false).unwrap();
    let mapped = NpyDataset::open(&npy).unwrap();
    for solver in [Solver::Gram, Solver::Krylov] {
        let bytes_of = |src: &dyn RowSource, budget: u64, threads: usize, name: &str| {
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap();
            let opts = CompressOptions {
                terms: 4,
                degree: 3,
                mem_budget: budget,
                solver,
                ..Default::default()
            };
            let (model, stats) = pool
                .install(|| pipeline::compress(src, &opts, &hidden()))
                .unwrap();
            let path = dir.path().join(format!("{solver:?}-{name}"));
            model.save(&path, false).unwrap();
            (std::fs::read(&path).unwrap(), stats.block_rows)
        };
        let (reference, big_blocks) = bytes_of(&data, 1 << 30, 2, "a.sssf");
        let (mapped_bytes, _) = bytes_of(&mapped, 1 << 30, 2, "b.sssf");
        assert_eq!(
            reference, mapped_bytes,
            "memory-mapped and in-memory sources differ"
        );
        let (small, small_blocks) = bytes_of(&mapped, 15 << 20, 1, "c.sssf");
        assert!(
            small_blocks < big_blocks,
            "{solver:?}: the small budget should split the data into more blocks"
        );
        assert_eq!(
            reference, small,
            "{solver:?}: results depend on the block size or thread count"
        );
    }
}

#[test]
fn float16_and_float64_inputs_are_read_as_float32() {
    let dir = tempfile::tempdir().unwrap();
    let shape = Shape::new(3, 4, 3, 3, 2);
    let n = shape.element_count().unwrap() as usize;
    let values: Vec<f32> = (0..n).map(|i| (i % 17) as f32 * 0.25).collect();
    for (descr, size) in [("<f2", 2usize), ("<f8", 8)] {
        let mut bytes = Vec::new();
        for v in &values {
            match size {
                2 => bytes.extend_from_slice(&half::f16::from_f32(*v).to_le_bytes()),
                _ => bytes.extend_from_slice(&(*v as f64).to_le_bytes()),
            }
        }
        let path = dir.path().join(format!("d{size}.npy"));
        write_raw_npy(&path, descr, [3, 4, 3, 3, 2], &bytes);
        let src = NpyDataset::open(&path).unwrap();
        assert_eq!(read_all(&src), values, "{descr}");
    }
}

#[test]
fn non_finite_input_is_an_error_naming_row_offset_and_channel() {
    let shape = Shape::new(3, 4, 3, 3, 3);
    let mut values = vec![0.5f32; shape.element_count().unwrap() as usize];
    // row (iy=2, ix=1) = 9, offset (dy=0, dx=2) = 2, channel 1
    values[9 * 27 + 2 * 3 + 1] = f32::INFINITY;
    let data = MemoryDataset::new(shape, values).unwrap();
    let err = pipeline::compress(&data, &CompressOptions::default(), &hidden())
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("infinite")
            && err.contains("iy=2, ix=1")
            && err.contains("dy=0, dx=2")
            && err.contains("channel 1"),
        "{err}"
    );
}

#[test]
fn truncated_or_corrupted_files_are_refused_with_a_reason() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("m.sssf");
    compress(&noisy_veins(8, 5), 3, 2)
        .save(&path, false)
        .unwrap();
    let good = std::fs::read(&path).unwrap();
    let name = std::path::Path::new("bad.sssf");
    assert!(Model::from_bytes(name, &good).is_ok());
    // every truncation
    for cut in 0..good.len() {
        let err = Model::from_bytes(name, &good[..cut])
            .expect_err("a truncated file must not open")
            .to_string();
        assert!(err.contains("bad.sssf"), "{err}");
    }
    // every single-bit flip, anywhere
    let mut flipped = good.clone();
    for at in 0..good.len() {
        for bit in 0..8 {
            flipped[at] ^= 1 << bit;
            assert!(
                Model::from_bytes(name, &flipped).is_err(),
                "a flip of bit {bit} of byte {at} went unnoticed"
            );
            flipped[at] ^= 1 << bit;
        }
    }
    // trailing bytes
    let mut longer = good.clone();
    longer.push(0);
    assert!(Model::from_bytes(name, &longer).is_err());
}

#[test]
fn point_queries_equal_decoded_rows_bit_for_bit() {
    let data = noisy_veins(7, 5);
    let model = compress(&data, 4, 3);
    let s = data.shape();
    let (h, w, kh, kw, c) = (
        s.h as usize,
        s.w as usize,
        s.kh as usize,
        s.kw as usize,
        s.channels(),
    );
    for iy in 0..h {
        for ix in 0..w {
            let row = model.decode_row(iy, ix);
            for dy in 0..kh {
                for dx in 0..kw {
                    let xo = (
                        iy as i64 + dy as i64 - (kh / 2) as i64,
                        ix as i64 + dx as i64 - (kw / 2) as i64,
                    );
                    for ch in 0..c {
                        assert_eq!(
                            model.rd((iy, ix), xo, ch).to_bits(),
                            row[[dy, dx, ch]].to_bits()
                        );
                    }
                }
            }
        }
    }
    // outside the window, the grid or the channels: zero
    assert_eq!(model.rd((0, 0), (0, 9), 0), 0.0);
    assert_eq!(model.rd((h, 0), (h as i64, 0), 0), 0.0);
    assert_eq!(model.rd((0, 0), (0, 0), c), 0.0);
}

/// A library user asks the search directly for the smallest file at an
/// RMSE: it returns the very file `compress --target-rmse` writes, and
/// that file meets the target, measured here from its decoded values.
#[test]
fn the_library_s_search_is_the_one_compress_runs() {
    use sssfactor::dataset::NpyDataset;
    use sssfactor::model::Representation;
    use sssfactor::pipeline::CompressOptions;
    use sssfactor::pipeline::nmf_fit::NmfOptions;
    use sssfactor::pipeline::target::{Target, TargetOptions, search};

    let tmp = tempfile::tempdir().unwrap();
    let data = tmp.path().join("vm.npy").display().to_string();
    common::cli::simulate("veined-marble", &data, 20, 9);
    // a target between the files of T = 2 and T = 6 at P = 2
    let probe = tmp.path().join("probe.sssf");
    common::cli::ok(&common::cli::run(&[
        "compress",
        &data,
        "-o",
        &common::cli::s(&probe),
        "-T",
        "4",
        "-P",
        "2",
        "-q",
    ]));
    let x = common::cli::eval_json(&probe, &data)["rmse"]
        .as_f64()
        .unwrap();
    let cli = tmp.path().join("cli.sssf");
    common::cli::ok(&common::cli::run(&[
        "compress",
        &data,
        "-o",
        &common::cli::s(&cli),
        "--target-rmse",
        &format!("{x:e}"),
        "-T",
        "6",
        "-P",
        "3",
        "-q",
    ]));

    let _quiet = common::hidden();
    let source = NpyDataset::open(std::path::Path::new(&data)).unwrap();
    let compress = CompressOptions {
        quantize: Some(sssfactor::quant::DEFAULT_BUDGET),
        ..CompressOptions::default()
    };
    let opts = TargetOptions::new(
        Target::Rmse(x),
        None,
        (Some(6), Some(3)),
        compress,
        NmfOptions::default(),
    );
    let spill = tempfile::tempdir_in(tmp.path()).unwrap();
    let found = search(&source, &opts, spill.path(), &sssfactor::progress::Quiet).unwrap();
    let lib = tmp.path().join("lib.sssf");
    found.model.save(&lib, false).unwrap();
    assert_eq!(
        std::fs::read(&lib).unwrap(),
        std::fs::read(&cli).unwrap(),
        "the library's choice ({:?}) is not the file compress wrote",
        found.why
    );
    // the target met, from the decoded values against the data's
    let decoded = tmp.path().join("decoded.npy");
    common::cli::ok(&common::cli::run(&[
        "decode",
        &common::cli::s(&lib),
        "-o",
        &common::cli::s(&decoded),
        "-q",
    ]));
    let got = common::rmse(
        &common::read_all(&NpyDataset::open(&decoded).unwrap()),
        &common::read_all(&source),
    );
    assert!(
        got <= x * (1.0 + 1e-6),
        "RMSE {got:e} over the target {x:e}"
    );
}

/// `stages` accounts for the run: its stages' wall seconds add up to no
/// more than the run's, the fitting passes are the passes after the
/// solver's, a stage that did not run took no time, and the work inside
/// the passes was counted.
#[test]
fn stage_times_account_for_the_run() {
    let data = Synthetic::new((32, 32), (9, 9), 3, Pattern::Veins(3.0));
    for exit_terms in [0, 4] {
        let opts = CompressOptions {
            terms: 4,
            degree: 2,
            exit_terms,
            quantize: Some(0.02),
            solver: Solver::Gram,
            ..Default::default()
        };
        let (_, stats) = pipeline::compress(&data, &opts, &hidden()).unwrap();
        let st = &stats.stages;
        let parts = st.solve
            + st.choose_steps
            + st.fit
            + st.exit_basis
            + st.exit_projection
            + st.exit_measure;
        assert!(
            parts <= stats.seconds * 1.001 + 1e-4,
            "{parts} of {} s",
            stats.seconds
        );
        // gram: one solver pass; the exit stage's own passes (its
        // measuring pass: the fitting pass projects) after the fitting ones
        assert_eq!(
            st.fitting_passes,
            stats.passes - 1 - st.exit_passes,
            "S = {exit_terms}"
        );
        assert_eq!(st.exit_passes > 0, exit_terms > 0, "S = {exit_terms}");
        assert!(st.exit_passes <= st.fitting_passes, "S = {exit_terms}");
        assert!(st.fit > 0.0 && st.solve > 0.0 && st.passes.read_thread_seconds > 0.0);
        if exit_terms == 0 {
            assert_eq!(st.exit_projection + st.exit_measure, 0.0);
        } else {
            assert!(st.exit_projection > 0.0 && st.exit_measure > 0.0);
        }
    }
}
