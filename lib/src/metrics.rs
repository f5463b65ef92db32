//! Error sums between data and a reconstruction, accumulated row by row and
//! merged in row order: what the fitting pass records in the file and what
//! `eval` reports, computed by the same code.

use crate::model::FitStats;

/// Sums over entries: squared error, squared data, data maximum, largest
/// absolute error.
#[derive(Clone, Copy, Debug)]
pub struct ErrorSums {
    pub sse: f64,
    pub sumsq: f64,
    pub data_max: f64,
    pub max_abs_err: f64,
}

impl Default for ErrorSums {
    fn default() -> Self {
        ErrorSums {
            sse: 0.0,
            sumsq: 0.0,
            data_max: f64::NEG_INFINITY,
            max_abs_err: 0.0,
        }
    }
}

impl ErrorSums {
    /// Adds one row: `data` against `recon`.
    /// Adds one row's sums; returns the row's (squared error, sum of
    /// squares).
    pub fn add_row(&mut self, data: &[f32], recon: &[f32]) -> (f64, f64) {
        let [sse, sq, mx, me] = row_sums(data, recon);
        self.sse += sse;
        self.sumsq += sq;
        self.data_max = self.data_max.max(mx);
        self.max_abs_err = self.max_abs_err.max(me);
        (sse, sq)
    }

    /// Adds the sums of later rows.
    pub fn merge(&mut self, later: &ErrorSums) {
        self.sse += later.sse;
        self.sumsq += later.sumsq;
        self.data_max = self.data_max.max(later.data_max);
        self.max_abs_err = self.max_abs_err.max(later.max_abs_err);
    }

    /// Statistics over `entries` values.
    pub fn stats(&self, entries: u64, zero_rows: u64) -> FitStats {
        FitStats::from_sums(
            self.sse,
            self.sumsq,
            self.data_max,
            self.max_abs_err,
            entries.max(1) as f64,
            zero_rows,
        )
    }
}

/// Independent accumulators per sum: enough that the adds and maxima of
/// consecutive elements do not wait on each other.
const LANES: usize = 16;

/// (sum of squared errors, sum of squares, maximum, maximum |error|) of one
/// row, in [`LANES`] fixed lanes combined pairwise; compiled for wide
/// registers where the CPU has them (the same operations in the same
/// order).
#[multiversion::multiversion(targets("x86_64+avx512f+avx512vl+avx2+fma", "x86_64+avx2+fma"))]
fn row_sums(data: &[f32], recon: &[f32]) -> [f64; 4] {
    let mut sse = [0.0f64; LANES];
    let mut sq = [0.0f64; LANES];
    let mut mx = [f64::NEG_INFINITY; LANES];
    let mut me = [0.0f64; LANES];
    let (cd, cr) = (data.chunks_exact(LANES), recon.chunks_exact(LANES));
    let (td, tr) = (cd.remainder(), cr.remainder());
    for (x, y) in cd.zip(cr) {
        for l in 0..LANES {
            let (xv, e) = (x[l] as f64, y[l] as f64 - x[l] as f64);
            sse[l] += e * e;
            sq[l] += xv * xv;
            mx[l] = mx[l].max(xv);
            me[l] = me[l].max(e.abs());
        }
    }
    for (l, (x, y)) in td.iter().zip(tr).enumerate() {
        let (xv, e) = (*x as f64, *y as f64 - *x as f64);
        sse[l] += e * e;
        sq[l] += xv * xv;
        mx[l] = mx[l].max(xv);
        me[l] = me[l].max(e.abs());
    }
    [
        pairwise(sse, |a, b| a + b),
        pairwise(sq, |a, b| a + b),
        pairwise(mx, f64::max),
        pairwise(me, f64::max),
    ]
}

/// The squared error of one row, `recon` against `data` (of the same
/// length): `row_sums`'s first figure (the same bits), for a caller that
/// wants only it.
pub fn squared_error(data: &[f32], recon: &[f32]) -> f64 {
    debug_assert_eq!(data.len(), recon.len(), "a row and its reconstruction");
    row_sums(data, recon)[0]
}

/// The sum of squares of `values`, in 16 fixed lanes combined
/// pairwise (a plain f64 sum waits on every addition: over a row of
/// 2 883 values, a few µs); compiled for wide registers where the CPU has
/// them (the same operations in the same order).
#[multiversion::multiversion(targets("x86_64+avx512f+avx512vl+avx2+fma", "x86_64+avx2+fma"))]
pub fn sum_of_squares(values: &[f32]) -> f64 {
    let mut sq = [0.0f64; LANES];
    let chunks = values.chunks_exact(LANES);
    let tail = chunks.remainder();
    for x in chunks {
        for l in 0..LANES {
            sq[l] += x[l] as f64 * x[l] as f64;
        }
    }
    for (l, x) in tail.iter().enumerate() {
        sq[l] += *x as f64 * *x as f64;
    }
    pairwise(sq, |a, b| a + b)
}

/// Combines lanes pairwise: (0+1) + (2+3), ... in a fixed tree.
#[inline(always)]
fn pairwise(mut v: [f64; LANES], op: impl Fn(f64, f64) -> f64) -> f64 {
    let mut n = LANES;
    while n > 1 {
        n /= 2;
        for i in 0..n {
            v[i] = op(v[2 * i], v[2 * i + 1]);
        }
    }
    v[0]
}

/// (SSE quantized) / (SSE unquantized) − 1: what quantizing added, as a
/// fraction. 0 when neither has an error; infinite when only the
/// quantized model has one (an exact model cannot be quantized within a
/// fraction of no error: such a fit is written with f32 sections).
pub fn added_fraction(quantized: &ErrorSums, unquantized: &ErrorSums) -> f64 {
    if unquantized.sse > 0.0 {
        quantized.sse / unquantized.sse - 1.0
    } else if quantized.sse > 0.0 {
        f64::INFINITY
    } else {
        0.0
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::unit;

    /// Lane sums equal a plain f64 sum (to rounding) and the maxima are
    /// exact, for lengths around and far from a whole number of lanes.
    #[test]
    fn row_sums_agree_with_a_plain_loop() {
        let mut i = 0u64;
        let mut next = || {
            i += 1;
            unit(i) as f32
        };
        for len in [0, 1, 5, 15, 16, 17, 31, 33, 2883] {
            let data: Vec<f32> = (0..len).map(|_| next() * 2.0 - 0.5).collect();
            let recon: Vec<f32> = data.iter().map(|&x| x + (next() - 0.5) * 1e-3).collect();
            let [sse, sq, mx, me] = row_sums(&data, &recon);
            let e = |i: usize| recon[i] as f64 - data[i] as f64;
            let plain_sse: f64 = (0..len).map(|i| e(i) * e(i)).sum();
            let plain_sq: f64 = data.iter().map(|&x| (x as f64).powi(2)).sum();
            let plain_mx = data.iter().fold(f64::NEG_INFINITY, |m, &x| m.max(x as f64));
            let plain_me = (0..len).fold(0.0f64, |m, i| m.max(e(i).abs()));
            assert!((sse - plain_sse).abs() <= 1e-12 * plain_sse, "len {len}");
            assert!((sq - plain_sq).abs() <= 1e-12 * plain_sq, "len {len}");
            assert_eq!(mx, plain_mx, "len {len}");
            assert_eq!(me, plain_me, "len {len}");
            // the single figures are the same sums
            assert_eq!(
                squared_error(&data, &recon).to_bits(),
                sse.to_bits(),
                "len {len}"
            );
            assert_eq!(sum_of_squares(&data).to_bits(), sq.to_bits(), "len {len}");
        }
    }
}
