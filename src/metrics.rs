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
    pub fn add_row(&mut self, data: &[f32], recon: &[f32]) {
        let [sse, sq, mx, me] = row_sums(data, recon);
        self.sse += sse;
        self.sumsq += sq;
        self.data_max = self.data_max.max(mx);
        self.max_abs_err = self.max_abs_err.max(me);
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

/// (sum of squared errors, sum of squares, maximum, maximum |error|) of one
/// row, in four fixed lanes; compiled for wide registers where the CPU has
/// them (the same operations in the same order).
#[multiversion::multiversion(targets("x86_64+avx512f+avx512vl+avx2+fma", "x86_64+avx2+fma"))]
fn row_sums(data: &[f32], recon: &[f32]) -> [f64; 4] {
    let mut sse = [0.0f64; 4];
    let mut sq = [0.0f64; 4];
    let mut mx = [f64::NEG_INFINITY; 4];
    let mut me = [0.0f64; 4];
    let (cd, cr) = (data.chunks_exact(4), recon.chunks_exact(4));
    let (td, tr) = (cd.remainder(), cr.remainder());
    for (x, y) in cd.zip(cr) {
        for l in 0..4 {
            let (xv, e) = (x[l] as f64, y[l] as f64 - x[l] as f64);
            sse[l] += e * e;
            sq[l] += xv * xv;
            mx[l] = mx[l].max(xv);
            me[l] = me[l].max(e.abs());
        }
    }
    for (x, y) in td.iter().zip(tr) {
        let (xv, e) = (*x as f64, *y as f64 - *x as f64);
        sse[0] += e * e;
        sq[0] += xv * xv;
        mx[0] = mx[0].max(xv);
        me[0] = me[0].max(e.abs());
    }
    [
        (sse[0] + sse[1]) + (sse[2] + sse[3]),
        (sq[0] + sq[1]) + (sq[2] + sq[3]),
        mx[0].max(mx[1]).max(mx[2].max(mx[3])),
        me[0].max(me[1]).max(me[2].max(me[3])),
    ]
}
