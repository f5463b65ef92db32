//! Hard numerical cases (issue 8). Each case runs every solver and states its
//! bound: every decoded value finite, and the RMSE no worse than
//! `FACTOR` times that of the dense f64 reference implementation
//! (tests/common: exact truncated SVD, per-row least squares by SVD), plus
//! `ABS` times the data's RMS for cases where both are at rounding level.

mod common;

use common::*;
use sssfactor::dataset::{MemoryDataset, RowSource, Shape};
use sssfactor::pipeline::{self, CompressOptions, ModelRows};
use sssfactor::solve::Solver;
use sssfactor::synth::{Pattern, Synthetic};

/// Measured 1.0000 in most cases; worst rank1 on clustered singular values,
/// 1.0032 (docs/numerics.md).
const FACTOR: f64 = 1.005;
const ABS: f64 = 1e-6;
const SOLVERS: [Solver; 4] = [
    Solver::Gram,
    Solver::Krylov,
    Solver::Subspace,
    Solver::Rank1,
];

/// Runs every solver on `data` and checks the bound; returns the RMSEs.
fn check(name: &str, data: &MemoryDataset, t: usize, p: usize) -> Vec<f64> {
    check_within(name, data, t, p, FACTOR)
}

/// [`check`] with an explicit factor.
fn check_within(name: &str, data: &MemoryDataset, t: usize, p: usize, factor: f64) -> Vec<f64> {
    let reference = rmse(
        &reference_model(&data.shape(), data.data(), t, p),
        data.data(),
    );
    let scale = rmse(data.data(), &vec![0.0; data.data().len()]);
    let mut out = Vec::new();
    for solver in SOLVERS {
        let opts = CompressOptions {
            terms: t,
            degree: p,
            solver,
            ..Default::default()
        };
        let (model, _) = pipeline::compress(data, &opts, &hidden())
            .unwrap_or_else(|e| panic!("{name}, {solver:?}: {e}"));
        let decoded = read_all(&ModelRows(&model));
        assert!(
            decoded.iter().all(|v| v.is_finite()),
            "{name}, {solver:?}: non-finite output"
        );
        let err = rmse(&decoded, data.data());
        assert!(
            err <= factor * reference + ABS * scale,
            "{name}, {solver:?}: RMSE {err:e} vs reference {reference:e} (scale {scale:e})"
        );
        assert!(model.header.fit.rmse.is_finite() && model.header.fit.psnr.is_finite());
        // CASES_OUT=FILE collects the measured table for docs/numerics.md
        if let Ok(path) = std::env::var("CASES_OUT") {
            use std::io::Write;
            let ratio = if reference > 0.0 {
                format!("{:.4}", err / reference)
            } else {
                format!("exact (reference {reference:e})")
            };
            let mut f = std::fs::OpenOptions::new()
                .create(true)
                .append(true)
                .open(path)
                .unwrap();
            writeln!(
                f,
                "case {name}: {solver:?} RMSE {err:.3e}, reference {reference:.3e}, ratio {ratio}"
            )
            .unwrap();
        }
        out.push(err);
    }
    out
}

fn base(grid: (usize, usize), kernel: (usize, usize), channels: usize) -> (Shape, Vec<f32>) {
    let s = Synthetic::new(grid, kernel, channels, Pattern::Chessboard(2));
    (s.shape(), read_all(&s))
}

fn dataset(shape: Shape, data: Vec<f32>) -> MemoryDataset {
    MemoryDataset::new(shape, data).unwrap()
}

#[test]
fn zero_dataset_and_single_nonzero_row() {
    let (shape, data) = base((6, 7), (5, 5), 3);
    let zeros = vec![0.0f32; data.len()];
    for e in check("zero dataset", &dataset(shape, zeros.clone()), 4, 2) {
        assert_eq!(e, 0.0);
    }
    let mut one = zeros;
    let len = shape.row_len();
    one[17 * len..18 * len].copy_from_slice(&data[17 * len..18 * len]);
    check("single non-zero row", &dataset(shape, one), 3, 3);
}

#[test]
fn tied_maxima_constant_rows_and_single_entries() {
    let (shape, mut data) = base((6, 6), (5, 5), 3);
    let (len, c) = (shape.row_len(), 3);
    // row 3: a plateau, the maximum shared by five offsets
    for d in [0, 4, 12, 20, 24] {
        for ch in 0..c {
            data[3 * len + d * c + ch] = 0.5;
        }
    }
    // rows 7..12: constant
    for r in 7..12 {
        data[r * len..(r + 1) * len].fill(0.25 + r as f32 * 0.01);
    }
    // row 20: zero except one entry
    data[20 * len..21 * len].fill(0.0);
    data[20 * len + 7 * c + 1] = 2.0;
    check(
        "ties, constant rows, single entries",
        &dataset(shape, data),
        5,
        2,
    );
}

#[test]
fn values_spanning_sixty_orders_of_magnitude_and_subnormals() {
    let (shape, mut data) = base((8, 8), (5, 5), 3);
    let len = shape.row_len();
    for r in 0..shape.rows() {
        // rows scaled from 1e-30 to 1e30
        let scale = 10f32.powf(-30.0 + 60.0 * r as f32 / (shape.rows() - 1) as f32);
        data[r * len..(r + 1) * len]
            .iter_mut()
            .for_each(|v| *v *= scale);
    }
    check("1e-30 .. 1e30", &dataset(shape, data.clone()), 4, 3);
    // The RMSE is the largest rows': check every row. Rows are normalized
    // by their maximum before the factorization and the colour fit
    // absorbs the scale, so each row's relative error is the unscaled
    // row's, to rounding (zeroing the small rows would make theirs 1).
    let (_, unscaled) = base((8, 8), (5, 5), 3);
    let per_row = |values: &[f32]| -> Vec<f64> {
        let opts = CompressOptions {
            terms: 4,
            degree: 3,
            solver: Solver::Gram,
            ..Default::default()
        };
        let data = dataset(shape, values.to_vec());
        let (model, _) = pipeline::compress(&data, &opts, &hidden()).unwrap();
        let decoded = read_all(&ModelRows(&model));
        (decoded.chunks(len).zip(values.chunks(len)))
            .map(|(d, x)| {
                let err: f64 = d
                    .iter()
                    .zip(x)
                    .map(|(a, b)| (*a as f64 - *b as f64).powi(2))
                    .sum();
                let norm: f64 = x.iter().map(|b| (*b as f64).powi(2)).sum();
                (err / norm).sqrt()
            })
            .collect()
    };
    let (scaled, plain) = (per_row(&data), per_row(&unscaled));
    for (r, (s, p)) in scaled.iter().zip(&plain).enumerate() {
        assert!(
            (s - p).abs() <= 0.01 * p + 1e-6,
            "row {r}: relative error {s:e}, unscaled {p:e}"
        );
    }
    let (shape, mut data) = base((5, 5), (3, 3), 3);
    // every value subnormal (below 1.18e-38)
    data.iter_mut().for_each(|v| *v *= 1e-39);
    assert!(data.iter().any(|v| v.is_subnormal()));
    check("subnormal values", &dataset(shape, data), 3, 2);
}

#[test]
fn negative_noise_is_allowed() {
    let (shape, mut data) = base((8, 8), (7, 7), 3);
    let mut rng = Rng(99);
    data.iter_mut()
        .for_each(|v| *v += (rng.next() * 2e-3) as f32);
    assert!(data.iter().any(|&v| v < 0.0));
    check("negative noise", &dataset(shape, data), 6, 3);
}

#[test]
fn more_terms_than_rank_offsets_or_rows() {
    let (shape, data) = base((3, 2), (3, 3), 3); // 6 rows, 9 offsets
    for t in [6, 9, 20] {
        check(
            &format!("T = {t} with 6 rows, 9 offsets"),
            &dataset(shape, data.clone()),
            t,
            2,
        );
    }
    let few = low_rank_dataset(6, 6, 5, 2); // rank 2
    check("T = 10 on rank-2 data", &few, 10, 2);
}

#[test]
fn repeated_and_clustered_singular_values() {
    // Two materials whose aligned means are orthogonal and equally strong:
    // sigma_1 = sigma_2 exactly, the slowest case for power iteration.
    let (kh, kw) = (5usize, 5usize);
    let shape = Shape::new(8, 8, kh, kw, 1);
    let k = kh * kw;
    let mut data = vec![0.0f32; shape.rows() * k];
    for r in 0..shape.rows() {
        let row = &mut data[r * k..(r + 1) * k];
        row[0] = 1.0;
        if r % 2 == 0 {
            row[1..12].fill(0.3);
        } else {
            row[12..23].fill(0.3);
        }
        // clustered third and fourth directions
        row[23] = 0.01 * (1.0 + (r % 3) as f32 * 1e-4);
        row[24] = 0.01 * (1.0 + (r % 5) as f32 * 1e-4);
    }
    check(
        "repeated and clustered singular values",
        &dataset(shape, data),
        3,
        1,
    );
}

/// High degrees: the reference keeps f64 coefficients, the file stores f32.
/// Rounding the reference's own coefficients to f32 makes it 15x worse here
/// (measured); sssfactor trades condition number for representability and
/// stays within 2.2% of the unrounded optimum (worst measured 1.0217, P =
/// 12; the bound leaves rounding on other CPUs a little room).
const HIGH_DEGREE_FACTOR: f64 = 1.03;

#[test]
fn high_degree_and_few_distinct_values() {
    let (shape, data) = base((6, 6), (7, 7), 3);
    check_within(
        "P = 12",
        &dataset(shape, data.clone()),
        6,
        12,
        HIGH_DEGREE_FACTOR,
    );
    check_within("P = 16", &dataset(shape, data), 6, 16, HIGH_DEGREE_FACTOR);
    // a 3x3 kernel with P = 12: 9 values per row for 13 coefficients
    let (shape, data) = base((6, 6), (3, 3), 3);
    check_within(
        "P = 12 on 9 offsets",
        &dataset(shape, data),
        2,
        12,
        HIGH_DEGREE_FACTOR,
    );
}

#[test]
fn degenerate_kernels_and_channel_counts() {
    for (kernel, channels) in [
        ((1, 1), 3),
        ((1, 9), 3),
        ((9, 1), 3),
        ((5, 5), 1),
        ((5, 5), 8),
    ] {
        let (shape, data) = base((6, 5), kernel, channels);
        check(
            &format!("kernel {kernel:?}, {channels} channels"),
            &dataset(shape, data),
            3,
            2,
        );
    }
}

/// The message of compressing the `.npy` at `path`, which must fail.
fn compress_error(path: &std::path::Path) -> String {
    let src = sssfactor::dataset::NpyDataset::open(path).unwrap();
    pipeline::compress(&src, &CompressOptions::default(), &hidden())
        .unwrap_err()
        .to_string()
}

#[test]
fn float16_at_its_limits_and_float64_beyond_float32() {
    use sssfactor::dataset::NpyDataset;
    let dir = tempfile::tempdir().unwrap();
    let (shape, data) = base((4, 4), (3, 3), 3);
    let peak = data.iter().cloned().fold(0.0f32, f32::max);
    // scale so the largest value is f16's largest finite value, 65504
    let scaled: Vec<f32> = data.iter().map(|v| v / peak * 65504.0).collect();
    let mut bytes: Vec<u8> = scaled
        .iter()
        .flat_map(|v| half::f16::from_f32(*v).to_le_bytes())
        .collect();
    // and the smallest f16 subnormal in row 0
    bytes[..2].copy_from_slice(&half::f16::from_bits(1).to_le_bytes());
    let path = dir.path().join("f16.npy");
    write_raw_npy(&path, "<f2", [4, 4, 3, 3, 3], &bytes);
    let src = NpyDataset::open(&path).unwrap();
    let values = read_all(&src);
    assert_eq!(values.iter().cloned().fold(0.0f32, f32::max), 65504.0);
    assert_eq!(values[0], 5.9604645e-8);
    let read = dataset(shape, values);
    check("float16 at its limits", &read, 4, 2);
    // an f16 infinity is a non-finite value: an error naming it
    bytes[2 * 30..2 * 31].copy_from_slice(&half::f16::INFINITY.to_le_bytes());
    write_raw_npy(&path, "<f2", [4, 4, 3, 3, 3], &bytes);
    let err = compress_error(&path);
    assert!(
        err.contains("infinite") && err.contains("iy=0, ix=1"),
        "{err}"
    );
    // f64 beyond f32's range: an error naming the row, not an overflow to inf
    let mut wide: Vec<u8> = data
        .iter()
        .flat_map(|v| (*v as f64).to_le_bytes())
        .collect();
    let at = 5 * 27 + 4 * 3 + 2; // row 5 = (1, 1), offset 4 = (1, 1), channel 2
    wide[at * 8..at * 8 + 8].copy_from_slice(&1e300f64.to_le_bytes());
    let path = dir.path().join("f64.npy");
    write_raw_npy(&path, "<f8", [4, 4, 3, 3, 3], &wide);
    let err = compress_error(&path);
    assert!(
        err.contains("1e300 beyond")
            && err.contains("iy=1, ix=1")
            && err.contains("dy=1, dx=1")
            && err.contains("channel 2"),
        "{err}"
    );
}

#[test]
fn nonfinite_values_can_be_read_as_zero_and_counted() {
    use sssfactor::dataset::ZeroNonFinite;
    let (shape, mut data) = base((5, 5), (3, 3), 3);
    data[3] = f32::NAN;
    data[100] = f32::NEG_INFINITY;
    let zeroed = ZeroNonFinite::new(Box::new(dataset(shape, data)), true);
    let (model, _) = pipeline::compress(
        &zeroed,
        &CompressOptions {
            terms: 3,
            degree: 2,
            ..Default::default()
        },
        &hidden(),
    )
    .unwrap();
    assert_eq!(zeroed.replaced_per_pass(), 2);
    assert!(read_all(&ModelRows(&model)).iter().all(|v| v.is_finite()));
}
