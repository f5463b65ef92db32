//! Rayleigh–Ritz on a small symmetric matrix, and the stopping rule the
//! block solvers ([`super::subspace`], [`super::krylov`]) share.

use faer::{Mat, Side};

use super::BlockOptions;
use super::{Factors, SolverReport, TermReport};
use crate::error::{Error, Result};

/// The eigenpairs of a symmetric `dim x dim` matrix M = Q^T G Q, largest
/// first: Ritz values (approximations of sigma_j^2, clamped at 0) and the
/// Ritz vectors' coordinates in the basis Q.
pub struct Ritz {
    pub values: Vec<f64>,
    vectors: Mat<f64>,
}

impl Ritz {
    /// The eigendecomposition of `m` (its lower triangle is read); `stage`
    /// names it in an error.
    pub fn of(m: &Mat<f64>, stage: &'static str) -> Result<Ritz> {
        let dim = m.nrows();
        let eig = m
            .self_adjoint_eigen(Side::Lower)
            .map_err(|e| Error::Numeric {
                stage,
                detail: format!("{e:?}"),
            })?;
        // faer's eigenvalues ascend
        let s = eig.S().column_vector();
        let u = eig.U();
        Ok(Ritz {
            values: (0..dim).rev().map(|i| s[i].max(0.0)).collect(),
            vectors: Mat::from_fn(dim, dim, |i, j| u[(i, dim - 1 - j)]),
        })
    }

    /// The energy the top `terms` Ritz pairs capture: sum of their values.
    pub fn energy(&self, terms: usize) -> f64 {
        self.values.iter().take(terms).sum()
    }

    /// The coordinates of the top `count` Ritz vectors (dim x count).
    pub fn top(&self, count: usize) -> Mat<f64> {
        self.vectors.subcols(0, count).to_owned()
    }
}

/// The stopping rule: the top-T energy changed from `previous` by at most
/// `tolerance` times the energy it leaves out of ||A||_F^2 = `frob2` (the
/// squared factorization error).
pub fn settled(previous: Option<f64>, energy: f64, frob2: f64, tolerance: f64) -> bool {
    let residual = (frob2 - energy).max(frob2 * 1e-15);
    previous.is_some_and(|p| (energy - p).abs() <= tolerance * residual)
}

/// The factors of a block solver that stopped: Ritz values `values`
/// (largest first) and vectors `vectors` (offsets x at least as many
/// columns), after `iterations` passes or products. Every term reports the
/// same iterations and convergence.
#[allow(clippy::too_many_arguments)]
pub fn factors(
    name: &str,
    terms: usize,
    rows: usize,
    values: &[f64],
    vectors: &Mat<f64>,
    (iterations, converged): (usize, bool),
    (passes, frob2): (usize, f64),
    opts: &BlockOptions,
) -> Factors {
    let sigmas: Vec<f64> = values.iter().map(|v| v.sqrt()).collect();
    let report = SolverReport {
        name: name.into(),
        tolerance: opts.tolerance,
        max_iterations: opts.max_passes,
        seed: opts.seed,
        passes,
        frobenius_norm: frob2.sqrt(),
        ..Default::default()
    };
    Factors::from_singular_pairs(
        terms,
        rows,
        vectors.nrows(),
        &sigmas,
        |j, d| vectors[(d, j)],
        |_| TermReport {
            iterations,
            converged,
            ..Default::default()
        },
        report,
    )
}
