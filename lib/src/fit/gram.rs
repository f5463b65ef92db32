//! The same triangular factor as [`super::householder`]'s QR of [X | Y],
//! from the normal equations: the Gram matrix [X | Y]^T [X | Y] (from the
//! Chebyshev moments, [`super::moments`]: the same bits on any CPU), then its Cholesky
//! factorization over the design columns (R11, R12 = R11^-T X^T Y, and
//! the residuals as the Schur complement's diagonal): one read of the
//! design instead of one per reflector (in a default compress's profile 20.6% of the CPU time
//! against the QR's 24%: docs/benchmarks.md).
//!
//! The normal equations square the design's condition number, so the
//! factor is used only where that cannot cost accuracy
//! ([`GramFactor::factor_design`] refuses, and the caller does the QR): every
//! design column must keep at least [`ANGLE`] of its norm outside the
//! span of the columns before it, R11's diagonal must span at most
//! [`SPREAD`], and every target's residual must be at least [`RESIDUAL`]
//! of its squared norm (a residual computed as a difference of squares
//! loses the digits it cancels; a row fitted almost exactly goes to the
//! QR). Within those limits a coefficient differs from the QR's by about
//! kappa^2 eps <= 1e-8 of its size and a residual by less than 1e-7 of
//! itself: `tests` check both against the QR.

/// Least fraction of a design column's squared norm outside the span of
/// the columns before it (a sine of 1e-4).
pub const ANGLE: f64 = 1e-8;

/// Least ratio of R11's smallest diagonal entry to its largest.
pub const SPREAD: f64 = 1e-4;

/// Least ratio of a target's squared residual to its squared norm.
pub const RESIDUAL: f64 = 1e-8;

/// Designs of at most this many columns (targets included) go through
/// the normal equations.
pub const MAX_COLUMNS: usize = 16;

// every design the normal equations take has room in the moments' sums
const _: () = assert!(MAX_COLUMNS <= super::moments::MOST_DESIGN);

/// The factor of one matrix: R (cols x cols, row-major; rows below the
/// design's are unused) and the targets' residuals.
pub struct GramFactor {
    cols: usize,
    gram: Vec<f64>,
    /// The target channels, each contiguous (scratch).
    column: Vec<f64>,
    r: Vec<f64>,
    tails: Vec<f64>,
}

impl GramFactor {
    pub fn new(cols: usize) -> Self {
        GramFactor {
            cols,
            gram: vec![0.0; cols * cols],
            column: Vec::new(),
            r: vec![0.0; cols * cols],
            tails: vec![0.0; cols],
        }
    }

    /// Whether a design of `cols` columns (targets included) is narrow
    /// enough for the normal equations here.
    pub fn fits(cols: usize) -> bool {
        cols <= MAX_COLUMNS
    }

    /// Factors the Chebyshev design of `x` (np columns, as
    /// `RowFitter`'s QR builds it) beside `targets` (K x c, row-major):
    /// false (nothing usable) where the guards refuse, and the caller
    /// factors by QR.
    pub fn factor_design(&mut self, x: &[f64], targets: &[f64], np: usize, c: usize) -> bool {
        let cols = self.cols;
        debug_assert_eq!(np + c, cols);
        super::moments::design_gram(x, targets, (np, c), &mut self.column, &mut self.gram);
        self.cholesky(np)
    }

    /// The Cholesky factorization of the Gram matrix over its first
    /// `design` columns, under the guards.
    fn cholesky(&mut self, design: usize) -> bool {
        let cols = self.cols;
        let g = |i: usize, j: usize| self.gram[i * cols + j];
        let r = &mut self.r;
        let (mut diag_max, mut diag_min) = (0.0f64, f64::INFINITY);
        for i in 0..design {
            let norm = g(i, i);
            let d = norm - (0..i).map(|l| r[l * cols + i].powi(2)).sum::<f64>();
            if !(norm.is_finite() && d > ANGLE * norm && d > 0.0) {
                return false;
            }
            let rii = d.sqrt();
            r[i * cols + i] = rii;
            diag_max = diag_max.max(rii);
            diag_min = diag_min.min(rii);
            for j in i + 1..cols {
                let dot = g(i, j)
                    - (0..i)
                        .map(|l| r[l * cols + i] * r[l * cols + j])
                        .sum::<f64>();
                r[i * cols + j] = dot / rii;
            }
        }
        if diag_min < SPREAD * diag_max {
            return false;
        }
        for j in design..cols {
            let norm = g(j, j);
            let tail = norm - (0..design).map(|l| r[l * cols + j].powi(2)).sum::<f64>();
            if !(norm.is_finite() && tail >= RESIDUAL * norm) {
                return false;
            }
            self.tails[j] = tail;
        }
        true
    }

    /// R's entry (i, j), j >= i, i below the design columns.
    #[inline]
    pub fn r(&self, i: usize, j: usize) -> f64 {
        self.r[i * self.cols + j]
    }

    /// A target column's squared least-squares residual.
    pub fn tail_norm2(&self, j: usize) -> f64 {
        self.tails[j]
    }
}
