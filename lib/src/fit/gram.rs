//! The same triangular factor as [`super::householder`]'s QR of [X | Y],
//! from the normal equations: the Gram matrix [X | Y]^T [X | Y] (its own
//! dot products: the same bits on any CPU), then its Cholesky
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

use multiversion::multiversion;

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

/// The factor of one matrix: R (cols x cols, row-major; rows below the
/// design's are unused) and the targets' residuals.
pub struct GramFactor {
    cols: usize,
    gram: Vec<f64>,
    /// The design's columns, contiguous (scratch).
    columns: Vec<f64>,
    r: Vec<f64>,
    tails: Vec<f64>,
}

impl GramFactor {
    pub fn new(cols: usize) -> Self {
        GramFactor {
            cols,
            gram: vec![0.0; cols * cols],
            columns: Vec::new(),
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
        let rows = x.len();
        if self.columns.len() != rows * cols {
            self.columns = vec![0.0; rows * cols];
        }
        design_gram(x, targets, np, c, &mut self.columns, &mut self.gram);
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

/// The design's columns into `columns` (the Chebyshev ones, then the
/// targets'), and their Gram matrix into `out`. Compiled for wide
/// registers where the CPU has them: the same operations.
#[multiversion(targets("x86_64+avx512f+avx512vl+avx2+fma", "x86_64+avx2+fma"))]
fn design_gram(
    x: &[f64],
    targets: &[f64],
    np: usize,
    c: usize,
    columns: &mut [f64],
    out: &mut [f64],
) {
    let rows = x.len();
    chebyshev_columns(x, np, columns);
    for ch in 0..c {
        let col = &mut columns[(np + ch) * rows..(np + ch + 1) * rows];
        for (v, y) in col.iter_mut().zip(targets.chunks_exact(c)) {
            *v = y[ch];
        }
    }
    gram(columns, rows, (np + c, np), out);
}

/// The Chebyshev columns phi_0 .. phi_{np-1} of t = 2x - 1 into the
/// first np columns of `columns` (each `x.len()` long), by the recursion
/// phi_p = 2 t phi_{p-1} - phi_{p-2}: the values `RowFitter`'s design
/// matrix holds.
#[inline(always)]
fn chebyshev_columns(x: &[f64], np: usize, columns: &mut [f64]) {
    let rows = x.len();
    for p in 0..np {
        let (before, rest) = columns.split_at_mut(p * rows);
        let col = &mut rest[..rows];
        match p {
            0 => col.fill(1.0),
            1 => {
                for (v, &xi) in col.iter_mut().zip(x) {
                    *v = 2.0 * xi - 1.0;
                }
            }
            _ => {
                let prev = &before[(p - 1) * rows..p * rows];
                let prev2 = &before[(p - 2) * rows..(p - 1) * rows];
                for (i, v) in col.iter_mut().enumerate() {
                    let t = 2.0 * x[i] - 1.0;
                    *v = 2.0 * t * prev[i] - prev2[i];
                }
            }
        }
    }
}

/// out (cols x cols, row-major) = C^T C for the `cols` contiguous columns
/// of `columns` (each `rows` long): each entry one dot product ([`dot`]).
/// sssfactor's own kernel, not a BLAS product: its sums are the same
/// sequence of operations on every CPU, so a file does not depend on the
/// instruction set (tests/portable.rs runs the same binary on a CPU
/// without AVX; faer's product, tried first, sums in another order there).
///
/// Of the products of two target columns only each one's with itself is
/// made (the factor reads no other: [`GramFactor::factor_design`]); the
/// others, past the first `design` columns, are left NaN.
#[inline(always)]
fn gram(columns: &[f64], rows: usize, (cols, design): (usize, usize), out: &mut [f64]) {
    for j in 0..cols {
        let cj = &columns[j * rows..(j + 1) * rows];
        for l in j..cols {
            if j >= design && l > j {
                out[j * cols + l] = f64::NAN;
                out[l * cols + j] = f64::NAN;
                continue;
            }
            let v = dot(cj, &columns[l * rows..(l + 1) * rows]);
            out[j * cols + l] = v;
            out[l * cols + j] = v;
        }
    }
}

/// sum_i a_i b_i as 16 running sums (element i into sum i mod 16, the tail
/// the same way), added pairwise in a fixed order at the end.
#[inline(always)]
fn dot(a: &[f64], b: &[f64]) -> f64 {
    let mut acc = [0.0f64; 16];
    let (ah, at) = a.as_chunks::<16>();
    let (bh, bt) = b.as_chunks::<16>();
    for (x, y) in ah.iter().zip(bh) {
        for l in 0..16 {
            acc[l] += x[l] * y[l];
        }
    }
    for (l, (x, y)) in at.iter().zip(bt).enumerate() {
        acc[l] += x * y;
    }
    let mut width = 16;
    while width > 1 {
        width /= 2;
        for l in 0..width {
            acc[l] += acc[l + width];
        }
    }
    acc[0]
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
    fn a_design_skips_only_its_targets_cross_products() {
        let mut rng = crate::rng::SplitMix64(9);
        let (rows, cols, design) = (33, 6, 3);
        let a: Vec<f64> = (0..rows * cols).map(|_| rng.next_unit() - 0.5).collect();
        let (mut full, mut part) = (vec![0.0; cols * cols], vec![0.0; cols * cols]);
        gram(&a, rows, (cols, cols), &mut full);
        gram(&a, rows, (cols, design), &mut part);
        for j in 0..cols {
            for l in 0..cols {
                let (x, y) = (part[j * cols + l], full[j * cols + l]);
                if j >= design && l >= design && j != l {
                    assert!(x.is_nan(), "({j}, {l}) made: {x}");
                } else {
                    assert_eq!(x.to_bits(), y.to_bits(), "({j}, {l}): {x} vs {y}");
                }
            }
        }
    }

    #[test]
    fn the_product_is_the_plain_sums() {
        let mut rng = crate::rng::SplitMix64(7);
        for cols in [5, 8, 11] {
            let rows = 961;
            let a: Vec<f64> = (0..rows * cols).map(|_| rng.next_unit() - 0.3).collect();
            // row-major copy for the plain loop
            let row_major: Vec<f64> = (0..rows * cols)
                .map(|i| a[(i % cols) * rows + i / cols])
                .collect();
            let mut out = vec![f64::NAN; cols * cols];
            gram(&a, rows, (cols, cols), &mut out);
            let want = plain(&row_major, cols);
            let scale = want.iter().fold(0.0f64, |m, v| m.max(v.abs()));
            for (i, (x, y)) in out.iter().zip(&want).enumerate() {
                assert!(
                    (x - y).abs() <= 1e-13 * scale,
                    "{cols} columns, entry {i}: {x} vs {y}"
                );
            }
        }
    }
}
