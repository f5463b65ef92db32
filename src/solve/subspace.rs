//! Randomized block subspace iteration (`--solver subspace`), after Halko,
//! Martinsson and Tropp (2011), for rows too wide for a K x K Gram matrix.
//!
//! A block Z of l = T + `oversampling` orthonormal columns (K x l, seeded
//! Gaussian-like start) is refined by passes: each pass computes Y = A Z row
//! by row, and accumulates W = A^T Y = A^T A Z and M = Y^T Y = Z^T A^T A Z.
//! Rayleigh–Ritz on M gives the current top-T approximations (eigenvalues
//! lambda_j ~ sigma_j^2, vectors H = Z V); the next block is orth(W) (faer
//! QR). It stops when the captured energy sum_{j<=T} lambda_j changes by
//! less than `tolerance` times the energy it leaves out (the factorization
//! error squared), after at least two passes, or at `max_passes`. Memory is
//! O(K l), never O(K^2).

use faer::{Accum, Mat, MatMut, MatRef, Par, Side};
use rayon::prelude::*;

use super::rank1::start_vector;
use super::tiles::TileBuffer;
use super::{AlignedOperator, Factors, SolverReport, TermReport};
use crate::error::{Error, Result};

/// Options, with the defaults in [`Default`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SubspaceOptions {
    /// Extra columns beyond T (Halko et al. recommend 5-10).
    pub oversampling: usize,
    /// Relative change of the captured energy, against the residual energy,
    /// under which the iteration stops.
    pub tolerance: f64,
    pub max_passes: usize,
    pub seed: u64,
}

impl Default for SubspaceOptions {
    fn default() -> Self {
        SubspaceOptions {
            oversampling: 10,
            tolerance: 1e-9,
            max_passes: 30,
            seed: 0,
        }
    }
}

/// Bytes resident for `offsets` columns and `terms` terms.
pub fn resident_bytes(offsets: usize, terms: usize, opts: &SubspaceOptions) -> u64 {
    let l = (terms + opts.oversampling) as u64;
    let tile = super::tiles::TILE_ROWS as u64;
    (offsets as u64) * l * 8 * 4 + l * l * 8 * 4 + tile * (offsets as u64 + l) * 8
}

fn orthonormalize(m: &Mat<f64>) -> Mat<f64> {
    m.qr().compute_thin_Q()
}

/// Runs the solver for `terms` terms.
pub fn solve(op: &AlignedOperator<'_>, terms: usize, opts: &SubspaceOptions) -> Result<Factors> {
    let k = op.cols();
    let l = (terms + opts.oversampling).min(k).max(1);
    let start_passes = op.passes();
    let start = Mat::<f64>::from_fn(k, l, {
        let cols: Vec<Vec<f64>> = (0..l)
            .map(|j| start_vector(k, opts.seed ^ 0x5EED, j))
            .collect();
        move |i, j| cols[j][i]
    });
    let mut z = orthonormalize(&start);
    let mut prev_energy = f64::NAN;
    let mut passes = 0;
    let (values, ritz, frob2, converged) = loop {
        passes += 1;
        op.progress().set_message(format!("subspace pass {passes}"));
        // W = A^T A Z, row-major K x l so that row panels are contiguous
        let mut w = vec![0.0f64; k * l];
        let mut m = Mat::<f64>::zeros(l, l);
        let mut frob2 = 0.0f64;
        let mut tile = TileBuffer::new(k);
        {
            let zr = z.as_ref();
            let mut flush = |t: MatRef<'_, f64>| {
                let n = t.nrows();
                let mut y = Mat::<f64>::zeros(n, l);
                faer::linalg::matmul::matmul(y.as_mut(), Accum::Replace, t, zr, 1.0, Par::Seq);
                w.par_chunks_mut(64 * l).enumerate().for_each(|(p, panel)| {
                    let rows = panel.len() / l;
                    let out = MatMut::from_row_major_slice_mut(panel, rows, l);
                    faer::linalg::matmul::matmul(
                        out,
                        Accum::Add,
                        t.subcols(p * 64, rows).transpose(),
                        y.as_ref(),
                        1.0,
                        Par::Seq,
                    );
                });
                faer::linalg::matmul::matmul(
                    m.as_mut(),
                    Accum::Add,
                    y.transpose(),
                    y.as_ref(),
                    1.0,
                    Par::Seq,
                );
            };
            op.pass(
                |chunk| {
                    let f2: f64 = chunk.aligned.iter().map(|x| x * x).sum();
                    Ok((chunk.aligned, f2))
                },
                |(aligned, f2)| {
                    frob2 += f2;
                    tile.push(&aligned, &mut flush);
                    Ok(())
                },
            )?;
            tile.finish(&mut flush);
        }
        let eig = m
            .self_adjoint_eigen(Side::Lower)
            .map_err(|e| Error::Numeric {
                stage: "subspace Rayleigh-Ritz",
                detail: format!("{e:?}"),
            })?;
        let vals: Vec<f64> = (0..l)
            .rev()
            .map(|i| eig.S().column_vector()[i].max(0.0))
            .collect();
        let energy: f64 = vals.iter().take(terms).sum();
        let residual = (frob2 - energy).max(frob2 * 1e-15);
        let settled = passes >= 2 && (energy - prev_energy).abs() <= opts.tolerance * residual;
        if settled || passes >= opts.max_passes || frob2 == 0.0 {
            let v = eig.U();
            // Ritz vectors for the largest values first
            let mut ritz = Mat::<f64>::zeros(k, l);
            let v_desc = Mat::<f64>::from_fn(l, l, |i, j| v[(i, l - 1 - j)]);
            faer::linalg::matmul::matmul(
                ritz.as_mut(),
                Accum::Replace,
                z.as_ref(),
                v_desc.as_ref(),
                1.0,
                Par::Seq,
            );
            break (vals, ritz, frob2, settled || frob2 == 0.0);
        }
        prev_energy = energy;
        let w_mat = Mat::<f64>::from_fn(k, l, |i, j| w[i * l + j]);
        z = orthonormalize(&w_mat);
    };
    let sigmas: Vec<f64> = values.iter().map(|v| v.sqrt()).collect();
    let report = SolverReport {
        name: "subspace".into(),
        tolerance: opts.tolerance,
        max_iterations: opts.max_passes,
        seed: opts.seed,
        passes: op.passes() - start_passes,
        frobenius_norm: frob2.sqrt(),
        ..Default::default()
    };
    Ok(Factors::from_singular_pairs(
        terms,
        op.rows(),
        k,
        &sigmas,
        |j, d| ritz[(d, j)],
        |_| TermReport {
            iterations: passes,
            converged,
            ..Default::default()
        },
        report,
    ))
}
