//! Property tests (seeded, a CI-sized number of cases): random small datasets
//! with zero rows, negative noise and wild scales, random T and P, every
//! solver; and parsers fed mutated bytes.

mod common;

use common::*;
use proptest::prelude::*;
use proptest::test_runner::{Config, RngSeed};
use sssfactor::dataset::{MemoryDataset, RowSource, Shape, npy};
use sssfactor::model::Model;
use sssfactor::pipeline::{self, CompressOptions, ModelRows};
use sssfactor::solve::Solver;

fn config(cases: u32) -> Config {
    Config {
        cases,
        rng_seed: RngSeed::Fixed(20261213),
        failure_persistence: None,
        ..Config::default()
    }
}

/// A random dataset: Gaussian-like bumps with per-row scale, some zero rows,
/// some noise.
fn arbitrary_dataset() -> impl Strategy<Value = MemoryDataset> {
    (
        1usize..6,
        1usize..6,
        0usize..3,
        0usize..3,
        1usize..5,
        any::<u64>(),
    )
        .prop_map(|(h, w, a, b, c, seed)| {
            let (kh, kw) = (2 * a + 1, 2 * b + 1);
            let shape = Shape::new(h, w, kh, kw, c);
            let mut rng = Rng(seed);
            let mut data = Vec::with_capacity(shape.rows() * shape.row_len());
            for _ in 0..shape.rows() {
                let zero = rng.next() > 0.8;
                let scale = 10f64.powf(rng.next() * 6.0);
                let width = 0.5 + rng.next().abs() * 2.0;
                for d in 0..kh * kw {
                    let (dy, dx) = ((d / kw) as f64 - a as f64, (d % kw) as f64 - b as f64);
                    for ch in 0..c {
                        let v = if zero {
                            0.0
                        } else {
                            scale
                                * ((-(dy * dy + dx * dx)
                                    / (width * width * (1.0 + ch as f64 * 0.3)))
                                    .exp()
                                    + 0.01 * rng.next())
                        };
                        data.push(v as f32);
                    }
                }
            }
            MemoryDataset::new(shape, data).unwrap()
        })
}

fn solver() -> impl Strategy<Value = Solver> {
    prop_oneof![
        Just(Solver::Gram),
        Just(Solver::Krylov),
        Just(Solver::Subspace),
        Just(Solver::Rank1)
    ]
}

proptest! {
    #![proptest_config(config(200))]

    #[test]
    fn any_dataset_compresses_to_a_finite_near_optimal_model(
        data in arbitrary_dataset(), t in 1usize..8, p in 0usize..6, solver in solver()
    ) {
        let opts = CompressOptions { terms: t, degree: p, solver, ..Default::default() };
        let (model, _) = pipeline::compress(&data, &opts, &hidden()).unwrap();
        let decoded = read_all(&ModelRows(&model));
        prop_assert!(decoded.iter().all(|v| v.is_finite()));
        let err = rmse(&decoded, data.data());
        let reference = rmse(&reference_model(&data.shape(), data.data(), t, p), data.data());
        let scale = rmse(data.data(), &vec![0.0; decoded.len()]);
        // Near interpolation (fewer than 2 (P+1) offsets) the f64 reference
        // fits noise between nearly equal x values with huge cancelling
        // coefficients that f32 cannot store; there the bound is the f64
        // reference at degree 1, which f32 can (docs/numerics.md).
        let bound = if data.shape().offsets() >= 2 * (p + 1) {
            reference
        } else {
            rmse(&reference_model(&data.shape(), data.data(), t, p.min(1)), data.data())
        };
        // hard_cases.rs measures at most 1.0032 for P < 12 (FACTOR there)
        prop_assert!(err <= 1.005 * bound + 1e-6 * scale, "{:?}: {} vs {} (reference {})", solver, err, bound, reference);
    }

    #[test]
    fn results_do_not_depend_on_threads(data in arbitrary_dataset(), t in 1usize..5, solver in solver()) {
        let run = |threads| {
            let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
            let opts = CompressOptions { terms: t, degree: 2, solver, ..Default::default() };
            let model = pool.install(|| pipeline::compress(&data, &opts, &hidden())).unwrap().0;
            (model.f, model.h, model.beta, model.g)
        };
        prop_assert_eq!(run(1), run(2));
    }
}

/// A dataset of several stream chunks: rows of 15 x 15 x 3 values stream
/// 64 to a chunk, and the grid holds 81 to 196 rows.
fn many_chunks_dataset() -> impl Strategy<Value = MemoryDataset> {
    (9usize..15, any::<u64>()).prop_map(|(side, seed)| {
        let (k, c) = (15usize, 3usize);
        let shape = Shape::new(side, side, k, k, c);
        let mut rng = Rng(seed);
        let mut data = Vec::with_capacity(shape.rows() * shape.row_len());
        for _ in 0..shape.rows() {
            let scale = 10f64.powf(rng.next() * 3.0);
            let width = 1.0 + rng.next().abs() * 3.0;
            for d in 0..k * k {
                let (dy, dx) = ((d / k) as f64 - 7.0, (d % k) as f64 - 7.0);
                for ch in 0..c {
                    let r2 = (dy * dy + dx * dx) / (width * width * (1.0 + ch as f64 * 0.4));
                    data.push((scale * ((-r2).exp() + 0.003 * rng.next())) as f32);
                }
            }
        }
        MemoryDataset::new(shape, data).unwrap()
    })
}

proptest! {
    #![proptest_config(config(6))]

    /// Quantized, with exit terms, over several chunks: one and two
    /// threads write the same file.
    #[test]
    fn files_over_many_chunks_do_not_depend_on_threads(data in many_chunks_dataset(), t in 2usize..6, exit in 0usize..3, solver in solver()) {
        prop_assume!(solver != Solver::Rank1);
        let run = |threads| {
            let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
            let opts = CompressOptions {
                terms: t,
                degree: 3,
                solver,
                quantize: Some(sssfactor::quant::DEFAULT_BUDGET),
                exit_terms: exit * 2,
                ..Default::default()
            };
            let model = pool.install(|| pipeline::compress(&data, &opts, &hidden())).unwrap().0;
            let mut bytes = Vec::new();
            model.write_to(&mut bytes).unwrap();
            bytes
        };
        let rows = data.shape().rows();
        prop_assert!(rows > 64, "{rows} rows: more than one chunk");
        prop_assert!(run(1) == run(2));
    }
}

proptest! {
    #![proptest_config(config(400))]

    #[test]
    fn npy_headers_never_panic(bytes in proptest::collection::vec(any::<u8>(), 0..200), len in 0u64..1_000_000) {
        let _ = npy::parse_header(&bytes, len, sssfactor::dataset::Layout::Offset);
    }

    #[test]
    fn mutated_npy_headers_never_panic(at in 0usize..128, byte in any::<u8>(), cut in 0usize..130) {
        let mut h = npy::write_header_f32(&Shape::new(2, 3, 3, 3, 3));
        let n = h.len();
        h[at % n] = byte;
        h.truncate(cut.min(n));
        let _ = npy::parse_header(&h, (n + 2 * 3 * 27 * 4) as u64, sssfactor::dataset::Layout::Offset);
    }
}

#[test]
fn mutated_model_files_are_refused_never_panic() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("m.sssf");
    compress(&low_rank_dataset(4, 4, 3, 2), 2, 2)
        .save(&path, false)
        .unwrap();
    let good = std::fs::read(&path).unwrap();
    let bad = dir.path().join("bad.sssf");
    let mut runner = proptest::test_runner::TestRunner::new(config(300));
    runner
        .run(
            &(0..good.len(), any::<u8>(), 0..good.len() + 1),
            |(at, byte, cut)| {
                let mut m = good.clone();
                if m[at] == byte {
                    return Ok(());
                }
                m[at] = byte;
                m.truncate(cut.max(1));
                std::fs::write(&bad, &m).unwrap();
                prop_assert!(Model::open(&bad).is_err());
                Ok(())
            },
        )
        .unwrap();
}
