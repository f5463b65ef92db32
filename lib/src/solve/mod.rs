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

mod factors;
pub mod gram;
pub mod krylov;
pub mod operator;
pub mod rank1;
mod ritz;
pub mod subspace;
pub(crate) mod tiles;

use serde::{Deserialize, Serialize};

pub use factors::{BlockOptions, Factors, RANK_FLOOR, RowCoefficients, SolverReport, TermReport};
pub use operator::{AlignedChunk, AlignedOperator};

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
