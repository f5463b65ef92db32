//! The same triangular factor as [`super::householder`]'s QR of [X | Y],
//! from the normal equations: the Gram matrix [X | Y]^T [X | Y] in one
//! read of the matrix, then its Cholesky factorization over the design
//! columns (R11, R12 = R11^-T X^T Y, and the residuals as the Schur
//! complement's diagonal). About a third of the QR's arithmetic and one
//! pass over the rows instead of one per reflector.
//!
//! The normal equations square the design's condition number, so the
//! factor is used only where that cannot cost accuracy
//! ([`GramFactor::factor`] refuses, and the caller does the QR): every
//! design column must keep at least [`ANGLE`] of its norm outside the
//! span of the columns before it, R11's diagonal must span at most
//! [`SPREAD`], and every target's residual must be at least [`RESIDUAL`]
//! of its squared norm (a residual computed as a difference of squares
//! loses the digits it cancels; a row fitted almost exactly goes to the
//! QR). Within those limits a coefficient differs from the QR's by about
//! kappa^2 eps <= 1e-8 of its size and a residual by less than 1e-7 of
//! itself: `tests` check both against the QR.

use faer::linalg::matmul::matmul;
use faer::{Accum, MatMut, MatRef, Par};

/// Least fraction of a design column's squared norm outside the span of
/// the columns before it (a sine of 1e-4).
pub const ANGLE: f64 = 1e-8;

/// Least ratio of R11's smallest diagonal entry to its largest.
pub const SPREAD: f64 = 1e-4;

/// Least ratio of a target's squared residual to its squared norm.
pub const RESIDUAL: f64 = 1e-8;

/// Rows of at most this many padded values have a Gram kernel.
pub const MAX_STRIDE: usize = 16;

/// The factor of one matrix: R (cols x cols, row-major; rows below the
/// design's are unused) and the targets' residuals.
pub struct GramFactor {
    cols: usize,
    gram: Vec<f64>,
    r: Vec<f64>,
    tails: Vec<f64>,
}

impl GramFactor {
    pub fn new(cols: usize) -> Self {
        GramFactor {
            cols,
            gram: vec![0.0; MAX_STRIDE * MAX_STRIDE],
            r: vec![0.0; cols * cols],
            tails: vec![0.0; cols],
        }
    }

    /// Whether rows padded to `stride` values have a kernel here.
    pub fn fits(stride: usize) -> bool {
        stride == 8 || stride == 16
    }

    /// Factors `a` (rows of `stride` values, the first `cols` used)
    /// over its first `design` columns; false (nothing usable) where the
    /// guards refuse, and the caller factors by QR.
    pub fn factor(&mut self, a: &[f64], stride: usize, design: usize) -> bool {
        let cols = self.cols;
        debug_assert!(Self::fits(stride) && cols <= stride && design <= cols);
        gram(a, stride, cols, &mut self.gram);
        let g = |i: usize, j: usize| self.gram[i * stride + j];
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

/// out (row-major, rows `stride` apart) = a^T a over the first `cols`
/// values of rows of `stride` values, by faer's matrix product (its
/// register-blocked kernels; a loop over rows with 8 x 8 accumulators does
/// not vectorize: measured 2x slower). The padding is left out: at P = 7,
/// RGB, 11 x 11 entries instead of 16 x 16.
fn gram(a: &[f64], stride: usize, cols: usize, out: &mut [f64]) {
    let rows = a.len() / stride;
    let m = MatRef::from_row_major_slice_with_stride(a, rows, cols, stride);
    let o = MatMut::from_row_major_slice_with_stride_mut(out, cols, cols, stride);
    matmul(o, Accum::Replace, m.transpose(), m, 1.0, Par::Seq);
}

#[cfg(test)]
mod tests {
    use super::*;

    /// a^T a by the plain loop.
    fn plain(a: &[f64], s: usize) -> Vec<f64> {
        let rows = a.len() / s;
        let mut g = vec![0.0; s * s];
        for i in 0..s {
            for j in 0..s {
                g[i * s + j] = (0..rows).fold(0.0, |acc, r| acc + a[r * s + i] * a[r * s + j]);
            }
        }
        g
    }

    #[test]
    fn the_product_is_the_plain_sums() {
        let mut rng = crate::rng::SplitMix64(7);
        for s in [8, 16] {
            let a: Vec<f64> = (0..961 * s).map(|_| rng.next_unit() - 0.3).collect();
            let cols = s - 3;
            let mut out = vec![f64::NAN; MAX_STRIDE * MAX_STRIDE];
            gram(&a, s, cols, &mut out);
            let want = plain(&a, s);
            let scale = want.iter().fold(0.0f64, |m, v| m.max(v.abs()));
            for i in 0..cols {
                for j in 0..cols {
                    let (x, y) = (out[i * s + j], want[i * s + j]);
                    assert!(
                        (x - y).abs() <= 1e-13 * scale,
                        "stride {s}, ({i}, {j}): {x} vs {y}"
                    );
                }
            }
        }
    }
}
