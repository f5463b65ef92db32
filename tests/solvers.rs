//! The three solvers against the exact truncated SVD (Eckart–Young) of the
//! aligned matrix, computed independently in f64.

mod common;

use common::*;
use faer::Mat;
use sssfactor::dataset::{MemoryDataset, RowSource};
use sssfactor::model::Model;
use sssfactor::pipeline::{self, CompressOptions, ModelRows};
use sssfactor::solve::BlockOptions;
use sssfactor::solve::{Solver, krylov};
use sssfactor::synth::{Pattern, Synthetic};

fn dataset() -> MemoryDataset {
    let synth = Synthetic::new((22, 18), (9, 11), 3, Pattern::Veins(6.0));
    let mut data = read_all(&synth);
    let mut rng = Rng(17);
    for v in data.iter_mut() {
        *v += (rng.next() * 1e-4) as f32;
    }
    MemoryDataset::new(synth.shape(), data).unwrap()
}

/// The aligned normalized mean matrix, computed here (2-D shift).
fn aligned(data: &MemoryDataset) -> Mat<f64> {
    let s = data.shape();
    let (n, kh, kw, c) = (s.rows(), s.kh as usize, s.kw as usize, s.channels());
    let k = kh * kw;
    let mut a = Mat::<f64>::zeros(n, k);
    for i in 0..n {
        let row = &data.data()[i * k * c..(i + 1) * k * c];
        let mean: Vec<f64> = (0..k)
            .map(|d| (0..c).map(|ch| row[d * c + ch] as f64).sum::<f64>() / c as f64)
            .collect();
        let best = (0..k).fold(0, |b, d| if mean[d] > mean[b] { d } else { b });
        let mx = mean[best] as f32 as f64;
        if mx <= 0.0 {
            continue;
        }
        let (sy, sx) = (best / kw, best % kw);
        for ay in 0..kh {
            for ax in 0..kw {
                a[(i, ay * kw + ax)] = mean[((ay + sy) % kh) * kw + (ax + sx) % kw] / mx;
            }
        }
    }
    a
}

/// ||A - sum_j g_j f_j h_j^T||_F from a model's stored terms.
fn factorization_error(a: &Mat<f64>, model: &Model) -> f64 {
    let (n, k, t) = (a.nrows(), a.ncols(), model.header.terms);
    let mut err = 0.0;
    for i in 0..n {
        for d in 0..k {
            let x: f64 = (0..t)
                .map(|j| model.g[j] * model.f[i * t + j] as f64 * model.h[j * k + d] as f64)
                .sum();
            err += (a[(i, d)] - x).powi(2);
        }
    }
    err.sqrt()
}

fn optimal_error(a: &Mat<f64>, t: usize) -> f64 {
    let s = a.thin_svd().unwrap();
    let sv = s.S().column_vector();
    (t..sv.nrows()).map(|j| sv[j] * sv[j]).sum::<f64>().sqrt()
}

fn run(data: &MemoryDataset, solver: Solver, t: usize) -> Model {
    let opts = CompressOptions {
        terms: t,
        degree: 3,
        solver,
        ..Default::default()
    };
    pipeline::compress(data, &opts, &hidden()).unwrap().0
}

#[test]
fn each_solver_reaches_the_eckart_young_optimum() {
    let data = dataset();
    let a = aligned(&data);
    for t in [1, 4, 10] {
        let best = optimal_error(&a, t);
        // 10x the excess docs/method.md states (measured 2026-12-15 on these
        // data at T = 1, 4, 10: gram 3.3e-14, krylov 3.9e-14, subspace
        // 8.3e-13, rank1 4.7e-13)
        for (solver, tol) in [
            (Solver::Gram, 4e-13),
            (Solver::Krylov, 4e-13),
            (Solver::Subspace, 1e-11),
            (Solver::Rank1, 5e-12),
        ] {
            let model = run(&data, solver, t);
            let err = factorization_error(&a, &model);
            eprintln!(
                "{solver:?} T={t}: excess {:e} passes {}",
                err / best - 1.0,
                model.header.passes
            );
            assert!(
                err <= best * (1.0 + tol),
                "{solver:?} T={t}: {err:e} vs optimum {best:e}"
            );
            assert_eq!(model.header.solver.name, solver.name());
        }
    }
}

#[test]
fn gram_krylov_and_subspace_take_the_passes_they_promise() {
    let data = dataset();
    let gram = run(&data, Solver::Gram, 10);
    assert_eq!(
        gram.header.passes, 2,
        "gram: one Gram pass and one fitting pass"
    );
    let krylov = run(&data, Solver::Krylov, 10);
    assert_eq!(
        krylov.header.passes, 2,
        "krylov: one pass keeping the aligned means, one fitting pass"
    );
    assert_eq!(krylov.header.solver.passes, 1);
    let sub = run(&data, Solver::Subspace, 10);
    // docs/method.md: 5-9 passes on these data (9 at T = 10)
    assert!(
        (5..=9).contains(&sub.header.passes),
        "{}",
        sub.header.passes
    );
    let rank1 = run(&data, Solver::Rank1, 10);
    assert!(rank1.header.passes > 10);
}

#[test]
fn all_solvers_decode_to_the_same_data() {
    let data = dataset();
    let decoded: Vec<Vec<f32>> = [
        Solver::Gram,
        Solver::Krylov,
        Solver::Subspace,
        Solver::Rank1,
    ]
    .into_iter()
    .map(|s| read_all(&ModelRows(&run(&data, s, 8))))
    .collect();
    let scale = rmse(data.data(), &vec![0.0; data.data().len()]);
    let truth = rmse(&decoded[0], data.data());
    for d in &decoded[1..] {
        assert!(
            rmse(d, &decoded[0]) <= 1e-3 * scale,
            "solvers disagree by {:e}",
            rmse(d, &decoded[0])
        );
        assert!((rmse(d, data.data()) - truth).abs() <= 0.01 * truth);
    }
}

#[test]
fn exact_low_rank_data_is_recovered_by_every_solver() {
    let data = low_rank_dataset(10, 9, 7, 2);
    let scale = rmse(data.data(), &vec![0.0; data.data().len()]);
    for solver in [
        Solver::Gram,
        Solver::Krylov,
        Solver::Subspace,
        Solver::Rank1,
    ] {
        let model = run(&data, solver, 6);
        assert_eq!(model.header.solver.effective_terms, 2, "{solver:?}");
        let err = rmse(&read_all(&ModelRows(&model)), data.data()) / scale;
        assert!(err < 1e-5, "{solver:?}: {err:e}");
    }
}

#[test]
fn auto_resolves_by_size_kernel_and_budget() {
    let o = BlockOptions::default();
    let gib = 1u64 << 30;
    let model = 30 << 20;
    // 350 464 rows of 961 offsets: 1.35 GB of aligned means
    let resolve = |rows, k, model, budget| Solver::Auto.resolve(rows, k, 15, model, budget, &o);
    assert_eq!(resolve(350_464, 961, model, 4 * gib), Solver::Krylov);
    assert_eq!(resolve(350_464, 961, model, gib), Solver::Gram);
    assert_eq!(resolve(1 << 20, 65536, model, gib), Solver::Subspace);
    assert_eq!(
        Solver::Rank1.resolve(100, 441, 15, model, gib, &o),
        Solver::Rank1
    );
    let data = dataset();
    let m = run(&data, Solver::Auto, 3);
    assert_eq!(m.header.solver.name, "krylov");
    // the rule's edge: krylov's state and the model at exactly half the
    // budget left after the baseline
    let need =
        (krylov::resident_bytes(350_464, 961, 15, &o) + model) * 2 + sssfactor::budget::BASELINE;
    assert_eq!(resolve(350_464, 961, model, need), Solver::Krylov);
    assert_eq!(resolve(350_464, 961, model, need - 2), Solver::Gram);
    // a small kernel with many rows: the model, larger than the means,
    // decides (5 M rows of 5 x 5 offsets under 1 GiB)
    let opts = CompressOptions {
        terms: 15,
        degree: 4,
        ..Default::default()
    };
    let shape = sssfactor::dataset::Shape::new(2500, 2000, 5, 5, 3);
    assert_eq!(opts.resolved_solver(&shape), Solver::Gram);
    let small = sssfactor::dataset::Shape::new(250, 200, 5, 5, 3);
    assert_eq!(opts.resolved_solver(&small), Solver::Krylov);
}
