//! What every solver produces and reports: T terms g_j f_j(xi) h_j(d), how
//! the row coefficients are held, and how the solver ran; and the options
//! of the block iterations.

use serde::{Deserialize, Serialize};

/// Relative singular-value floor below which the residual is treated as zero.
pub const RANK_FLOOR: f64 = 1e-7;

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
    /// ([`RANK_FLOOR`] times `frobenius_norm`) give zero terms; signs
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
        let floor = RANK_FLOOR * report.frobenius_norm;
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
