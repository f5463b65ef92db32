//! Factorization of the aligned matrix R'' into T terms g_j f_j(xi) h_j(d).
//!
//! Solvers consume an [`AlignedOperator`] (a streamed matrix) and produce
//! [`Factors`]. [`rank1`] is the paper's error-modelling solver: one rank-1
//! Tucker term at a time, fitted to the residual by power iteration.

pub mod operator;
pub mod rank1;

use serde::{Deserialize, Serialize};

pub use operator::{AlignedChunk, AlignedOperator};

/// T terms: `f` is rows x T (row-major), `h` is T x offsets (term-major),
/// `g` holds the T scalars. f_j and h_j have unit norm; a term that was not
/// needed (the data's rank was exhausted) has g_j = 0 and f_j = h_j = 0.
#[derive(Clone, Debug, PartialEq)]
pub struct Factors {
    pub terms: usize,
    pub rows: usize,
    pub offsets: usize,
    pub f: Vec<f64>,
    pub g: Vec<f64>,
    pub h: Vec<f64>,
    pub report: SolverReport,
}

/// How a solver ran, for the summary and the file header.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct SolverReport {
    pub name: String,
    pub tolerance: f64,
    pub max_iterations: usize,
    pub seed: u64,
    /// Passes over the data the factorization made.
    pub passes: usize,
    /// Terms with g_j > 0.
    pub effective_terms: usize,
    /// Frobenius norm of R''.
    pub frobenius_norm: f64,
    pub terms: Vec<TermReport>,
}

#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct TermReport {
    pub iterations: usize,
    pub converged: bool,
    /// g_j, the term's singular value estimate.
    pub sigma: f64,
    /// ||h_new - h|| at the last iteration.
    pub last_change: f64,
}
