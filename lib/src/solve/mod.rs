//! Factorization of the aligned matrix R'' into T terms g_j f_j(xi) h_j(d).
//!
//! Solvers consume an [`AlignedOperator`] (a streamed matrix) and produce
//! [`Factors`]:
//!
//! * [`rank1`]: the paper's error-modelling solver, one rank-1 Tucker term at a
//!   time fitted to the residual by power iteration (one pass per iteration);
//! * [`gram`]: the Gram matrix in one pass and its eigendecomposition: the
//!   same terms, exactly, in two passes whatever T;
//! * [`krylov`]: block Krylov iteration over the aligned means kept in
//!   memory: one pass over the input whatever T, and a tenth of the Gram
//!   matrix's flops per product for a 31 x 31 kernel;
//! * [`subspace`]: randomized block subspace iteration, for rows so wide that
//!   the K x K Gram matrix does not fit the memory budget.
//!
//! [`Solver::Auto`] picks krylov when the aligned means and its state, with
//! the model being built, fit half the budget (less the process's
//! baseline), else gram when its K x K matrices fit a quarter of it, else
//! subspace.

pub mod gram;
pub mod krylov;
pub mod operator;
pub mod rank1;
mod ritz;
pub mod subspace;
mod tiles;

use serde::{Deserialize, Serialize};

pub use operator::{AlignedChunk, AlignedOperator};

/// Options of the block iterations (the krylov and subspace solvers), with
/// the defaults in [`Default`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BlockOptions {
    /// Extra columns beyond T (Halko et al. recommend 5-10).
    pub oversampling: usize,
    /// Relative change of the captured energy, against the residual energy,
    /// under which the iteration stops.
    pub tolerance: f64,
    pub max_passes: usize,
    pub seed: u64,
}

impl Default for BlockOptions {
    fn default() -> Self {
        BlockOptions {
            oversampling: 10,
            tolerance: 1e-9,
            max_passes: 30,
            seed: 0,
        }
    }
}

/// Which solver `compress` uses.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Solver {
    /// krylov when its state (the aligned means and its basis) and the model
    /// being built fit half of --mem-budget, else gram when its K x K matrices
    /// fit a quarter of it, else subspace.
    #[default]
    Auto,
    /// The paper's error-modelling power iteration: one pass per iteration.
    Rank1,
    /// Gram matrix + eigendecomposition: two passes, exact.
    Gram,
    /// Block Krylov over the aligned means kept in memory: two passes.
    Krylov,
    /// Randomized block subspace iteration: for very wide rows.
    Subspace,
}

impl Solver {
    /// The checkpoint stage of this solver's passes (`auto` resolves first).
    pub fn stage(self) -> crate::checkpoint::Stage {
        use crate::checkpoint::Stage;
        match self {
            Solver::Rank1 => Stage::Rank1,
            Solver::Gram => Stage::Gram,
            Solver::Krylov => Stage::Krylov,
            Solver::Subspace => Stage::Subspace,
            Solver::Auto => unreachable!("auto is resolved before a run starts"),
        }
    }

    /// The solver `Auto` resolves to for `rows` rows of `offsets` values
    /// and `terms` terms under `budget`, for a run that keeps `model` bytes
    /// resident besides the solver (the model being built).
    pub fn resolve(
        self,
        rows: usize,
        offsets: usize,
        terms: usize,
        model: u64,
        budget: u64,
        opts: &BlockOptions,
    ) -> Solver {
        match self {
            Solver::Auto
                if Solver::Krylov.state_bytes(rows, offsets, terms, opts) + model
                    <= budget.saturating_sub(crate::budget::BASELINE) / 2 =>
            {
                Solver::Krylov
            }
            Solver::Auto if gram_fits(offsets, budget) => Solver::Gram,
            Solver::Auto => Solver::Subspace,
            other => other,
        }
    }

    /// The solver for runs that take every T up to T_max from one
    /// factorization (sweeps, target runs): `Auto` is gram whenever gram
    /// fits (only the Gram matrix's eigenvectors are exactly nested), and
    /// otherwise stays `Auto` for [`Solver::resolve`].
    pub fn for_nested_terms(self, offsets: usize, budget: u64) -> Solver {
        match self {
            Solver::Auto if gram_fits(offsets, budget) => Solver::Gram,
            other => other,
        }
    }

    /// Bytes this solver (resolved) keeps resident for `rows` rows of
    /// `offsets` values and `terms` terms: F in f64 and E h for rank1, the
    /// K x K matrices for gram, the aligned means and the Krylov basis for
    /// krylov, K x l blocks for subspace.
    pub fn state_bytes(
        self,
        rows: usize,
        offsets: usize,
        terms: usize,
        opts: &BlockOptions,
    ) -> u64 {
        match self {
            Solver::Rank1 => rows as u64 * (terms as u64 * 8 + 8),
            Solver::Gram => gram::resident_bytes(offsets),
            Solver::Krylov => krylov::resident_bytes(rows, offsets, terms, opts),
            Solver::Subspace | Solver::Auto => subspace::resident_bytes(offsets, terms, opts),
        }
    }
    pub fn name(self) -> &'static str {
        match self {
            Solver::Auto => "auto",
            Solver::Rank1 => "rank1",
            Solver::Gram => "gram",
            Solver::Krylov => "krylov",
            Solver::Subspace => "subspace",
        }
    }
}

/// Whether the Gram solver's K x K matrices fit a quarter of `budget`.
fn gram_fits(offsets: usize, budget: u64) -> bool {
    gram::resident_bytes(offsets) <= budget / 4
}

/// Where each row's coefficients g_j f_j(xi) come from.
#[derive(Clone, Debug, PartialEq)]
pub enum RowCoefficients {
    /// Computed by the solver: rows x T, row-major (f_j, unit norm).
    Stored(Vec<f64>),
    /// Projections: g_j f_j(xi) = a_i . h_j, computed in the fitting pass
    /// (h orthonormal), f_j(xi) = (a_i . h_j) / g_j.
    Project,
}

/// T terms: `h` is T x offsets (term-major), `g` holds the T scalars, and
/// the row coefficients f are stored or projected. h_j has unit norm; a term
/// that was not needed (the data's rank was exhausted) has g_j = 0, h_j = 0.
#[derive(Clone, Debug, PartialEq)]
pub struct Factors {
    pub terms: usize,
    pub rows: usize,
    pub offsets: usize,
    pub coefficients: RowCoefficients,
    pub g: Vec<f64>,
    pub h: Vec<f64>,
    pub report: SolverReport,
}

impl Factors {
    /// Terms from singular pairs computed densely (gram, subspace):
    /// `sigmas` in descending order, `vector(j, d)` the d-th entry of the
    /// j-th right singular vector. Pairs below the rank floor
    /// ([`rank1::RANK_FLOOR`] times `frobenius_norm`) give zero terms; signs
    /// are fixed by [`fix_sign`]; row coefficients are projected.
    pub(crate) fn from_singular_pairs(
        terms: usize,
        rows: usize,
        offsets: usize,
        sigmas: &[f64],
        vector: impl Fn(usize, usize) -> f64,
        term_report: impl Fn(usize) -> TermReport,
        mut report: SolverReport,
    ) -> Factors {
        let floor = rank1::RANK_FLOOR * report.frobenius_norm;
        let mut g = vec![0.0f64; terms];
        let mut h = vec![0.0f64; terms * offsets];
        for j in 0..terms.min(sigmas.len()) {
            if sigmas[j] > floor {
                g[j] = sigmas[j];
                let hj = &mut h[j * offsets..(j + 1) * offsets];
                hj.iter_mut()
                    .enumerate()
                    .for_each(|(d, x)| *x = vector(j, d));
                fix_sign(hj);
            }
        }
        report.terms = (0..terms)
            .map(|j| TermReport {
                sigma: g[j],
                ..term_report(j)
            })
            .collect();
        report.effective_terms = g.iter().filter(|&&x| x > 0.0).count();
        Factors {
            terms,
            rows,
            offsets,
            coefficients: RowCoefficients::Project,
            g,
            h,
            report,
        }
    }
}

/// Makes the sign of a singular vector deterministic: its entry of largest
/// magnitude (the first, on ties) is positive.
pub(crate) fn fix_sign(v: &mut [f64]) {
    let mut best = 0;
    for (i, x) in v.iter().enumerate() {
        if x.abs() > v[best].abs() {
            best = i;
        }
    }
    if v.get(best).is_some_and(|&x| x < 0.0) {
        v.iter_mut().for_each(|x| *x = -*x);
    }
}

/// How a solver ran, for the summary and the file header.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct SolverReport {
    /// The solver that ran (`auto` resolved).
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
