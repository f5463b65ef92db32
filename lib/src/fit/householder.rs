//! Householder QR of one tall, narrow matrix (K x (P+1+C), e.g. 961 x 8),
//! laid out for SIMD and for one pass over the matrix per reflector.
//!
//! Rows are stored contiguously, padded to a multiple of eight values, so
//! that every column of a row is updated at once in wide registers. Each
//! reflection is fused with the projection the next one needs: while rows
//! are updated by reflector j, the sums u = sum_i x_i row_i with
//! x_i = row_i[j + 1] accumulate, so reflector j + 1 gets its column norm
//! (u[j + 1]) and its w = v^T A (row_{j+1} + u / (alpha - beta)) without
//! another pass. A row of 961 x 8 f64 does not fit in L1, so passes, not
//! arithmetic, are what costs.
//!
//! Only the first `reflectors` columns (the design matrix) are
//! triangularized; the columns after them (the targets) are carried along,
//! so their top rows are R12 = Q1^T Y and the squared norm of their rows
//! below is the least-squares residual ([`TallQr::tail_norm2`]): the QR of
//! [X | Y] without the reflectors a least-squares fit does not need.
//! Matrices wider than [`MAX_STRIDE`] (many channels) go through faer's QR.
//!
//! Why not faer's QR throughout: on these shapes its column-major
//! Householder spends its time in per-column overhead (docs/benchmarks.md
//! compares the two). Results do not depend on the instruction set chosen
//! at run time: the arithmetic is the same sequence of IEEE operations (Rust
//! never fuses a multiply and an add on its own), only on wider registers.

use multiversion::multiversion;

/// Values per padded chunk of a row.
const LANES: usize = 8;
/// Widest padded row with a register kernel.
pub const MAX_STRIDE: usize = 64;

/// A K x `cols` matrix, row-major with rows padded to `stride` values.
pub struct TallQr {
    rows: usize,
    cols: usize,
    stride: usize,
    a: Vec<f64>,
    /// Squared norms below R of every column, when the last reflection
    /// produced them.
    tails: Vec<f64>,
    tails_ready: bool,
    /// Reflectors applied by the last [`TallQr::factor`].
    done: usize,
}

impl TallQr {
    pub fn new(rows: usize, cols: usize) -> Self {
        let stride = cols.div_ceil(LANES).max(1) * LANES;
        TallQr {
            rows,
            cols,
            stride,
            a: vec![0.0; rows * stride],
            tails: vec![0.0; stride],
            tails_ready: false,
            done: 0,
        }
    }

    pub fn rows(&self) -> usize {
        self.rows
    }

    /// Row `i` to fill (its first `cols` values; the padding stays zero).
    #[cfg(test)]
    pub fn row_mut(&mut self, i: usize) -> &mut [f64] {
        &mut self.a[i * self.stride..i * self.stride + self.cols]
    }

    /// The whole matrix to fill, and its row stride: row i is
    /// `a[i * stride..]`, its first `cols` values (the padding stays zero).
    #[inline]
    pub fn rows_mut(&mut self) -> (&mut [f64], usize) {
        (&mut self.a, self.stride)
    }

    /// Triangularizes the first `reflectors` columns (at most the number of
    /// rows) with Householder reflections applied to every column.
    pub fn factor(&mut self, reflectors: usize) {
        let (k, s) = (self.rows, self.stride);
        let n = reflectors.min(k).min(self.cols);
        self.done = n;
        self.tails_ready = false;
        if n == 0 {
            return;
        }
        if s > MAX_STRIDE {
            return self.factor_dense(n);
        }
        let mut w = [0.0f64; MAX_STRIDE];
        let mut u = [0.0f64; MAX_STRIDE];
        let mut sq = [0.0f64; MAX_STRIDE];
        kernel(Pass::Gather { col: 0 }, &self.a, s, &mut u);
        let mut tail2 = u[0];
        for j in 0..n {
            let alpha = self.a[j * s + j];
            let safe = tail2.is_finite() && tail2 > f64::MIN_POSITIVE * 1e20;
            let tail_norm = if safe {
                tail2.sqrt()
            } else {
                // overflowed, or near underflow: recompute it scaled
                scaled_norm((j + 1..k).map(|i| self.a[i * s + j]))
            };
            let last = j + 1 == n;
            if tail_norm == 0.0 {
                // already triangular in this column: H = I
                if !last {
                    let rows = &self.a[(j + 1) * s..k * s];
                    kernel(Pass::Gather { col: j + 1 }, rows, s, &mut u);
                    tail2 = u[j + 1];
                }
                continue;
            }
            let beta = -(alpha.hypot(tail_norm)).copysign(alpha);
            let inv = 1.0 / (alpha - beta);
            let pivot = &self.a[j * s..(j + 1) * s];
            if safe {
                // w = v^T A with v = [1, x_i inv]: the pivot row plus u scaled
                for l in 0..s {
                    w[l] = pivot[l] + u[l] * inv;
                }
            } else {
                let rows = &self.a[j * s..k * s];
                kernel(Pass::Project { col: j, inv }, rows, s, &mut w);
            }
            let h = Reflect {
                col: j,
                inv,
                tau: (beta - alpha) / beta,
                next: (!last).then_some(j + 1),
            };
            let rows = &mut self.a[j * s..k * s];
            reflect(h, rows, s, &w, &mut u, &mut sq);
            rows[j] = beta;
            if last {
                if k > n {
                    self.tails[..s].copy_from_slice(&sq[..s]);
                    self.tails_ready = true;
                }
            } else {
                tail2 = u[j + 1];
            }
        }
    }

    /// [`TallQr::factor`] for rows too wide for the register kernels:
    /// faer's QR of a column-major copy, R and the residuals written back.
    fn factor_dense(&mut self, n: usize) {
        let (k, s, cols) = (self.rows, self.stride, self.cols);
        let m = faer::Mat::<f64>::from_fn(k, cols, |i, j| self.a[i * s + j]);
        let qr = m.qr();
        let r = qr.thin_R();
        // rows n.. of R hold the targets' parts below the design's R
        for c in 0..cols {
            self.tails[c] = (n..r.nrows()).map(|i| r[(i, c)].powi(2)).sum();
        }
        for i in 0..n {
            for j in 0..cols {
                self.a[i * s + j] = if j >= i { r[(i, j)] } else { 0.0 };
            }
        }
        self.tails_ready = true;
    }

    /// R's entry (i, j) for j >= i: i below the number of reflectors
    /// applied, any column j from i on (R12 for the target columns). Entries
    /// below the diagonal are left as scratch, not zeroed.
    #[inline]
    pub fn r(&self, i: usize, j: usize) -> f64 {
        self.a[i * self.stride + j]
    }

    /// Squared norm of column `j` over the rows below the reflectors
    /// applied: for a target column, the least-squares residual of the fit
    /// on the triangularized columns.
    pub fn tail_norm2(&self, j: usize) -> f64 {
        if self.tails_ready && self.tails[j].is_finite() {
            return self.tails[j];
        }
        let (s, start) = (self.stride, self.done);
        let plain: f64 = (start..self.rows).map(|i| self.a[i * s + j].powi(2)).sum();
        if plain.is_finite() {
            plain
        } else {
            scaled_norm((start..self.rows).map(|i| self.a[i * s + j])).powi(2)
        }
    }
}

/// sqrt(sum x^2) without overflow or underflow, through the largest
/// magnitude.
fn scaled_norm(xs: impl Iterator<Item = f64> + Clone) -> f64 {
    let big = xs.clone().fold(0.0f64, |m, x| m.max(x.abs()));
    if big == 0.0 || !big.is_finite() {
        return big;
    }
    xs.map(|x| (x / big).powi(2)).sum::<f64>().sqrt() * big
}

/// A read-only pass over a block of rows (rows of `s` values; row 0 is the
/// pivot row).
#[derive(Clone, Copy)]
enum Pass {
    /// out = sum_{i >= 1} x_i row_i with x_i = row_i[col].
    Gather { col: usize },
    /// out = row_0 + sum_{i >= 1} (x_i inv) row_i.
    Project { col: usize, inv: f64 },
}

/// One reflection of a block (row 0 the pivot row, v = [1, x_i inv] with
/// x_i = row_i[col]): row_i -= (tau v_i) w. With `next`, u gathers
/// sum_{i >= 2} x'_i row_i of the updated rows, x'_i = row_i[next] (the
/// next reflector's projection); without it (the last reflector), sq
/// gets each column's sum of squares over rows 1.. (the residuals).
#[derive(Clone, Copy)]
struct Reflect {
    col: usize,
    inv: f64,
    tau: f64,
    next: Option<usize>,
}

macro_rules! by_width {
    ($s:expr, $f:ident, $($arg:expr),*) => {
        match $s {
            8 => $f::<8>($($arg),*),
            16 => $f::<16>($($arg),*),
            24 => $f::<24>($($arg),*),
            32 => $f::<32>($($arg),*),
            40 => $f::<40>($($arg),*),
            48 => $f::<48>($($arg),*),
            56 => $f::<56>($($arg),*),
            64 => $f::<64>($($arg),*),
            other => unreachable!("row width {other}"),
        }
    };
}

#[multiversion(targets("x86_64+avx512f+avx512vl+avx2+fma", "x86_64+avx2+fma"))]
fn kernel(pass: Pass, rows: &[f64], s: usize, out: &mut [f64; MAX_STRIDE]) {
    by_width!(s, pass_n, pass, rows, out)
}

#[multiversion(targets("x86_64+avx512f+avx512vl+avx2+fma", "x86_64+avx2+fma"))]
fn reflect(
    h: Reflect,
    rows: &mut [f64],
    s: usize,
    w: &[f64; MAX_STRIDE],
    u: &mut [f64; MAX_STRIDE],
    sq: &mut [f64; MAX_STRIDE],
) {
    by_width!(s, reflect_n, h, rows, w, u, sq)
}

/// [`Pass`] on rows of `S` values: four accumulators over rows i mod 4,
/// combined in a fixed order.
#[inline(always)]
fn pass_n<const S: usize>(pass: Pass, rows: &[f64], out: &mut [f64; MAX_STRIDE]) {
    let (rows, _) = rows.as_chunks::<S>();
    let (col, scale, first) = match pass {
        Pass::Gather { col } => (col, 1.0, [0.0f64; S]),
        Pass::Project { col, inv } => (col, inv, rows[0]),
    };
    let mut acc = [first, [0.0f64; S], [0.0f64; S], [0.0f64; S]];
    let below = &rows[1..];
    let mut quads = below.chunks_exact(4);
    for r in quads.by_ref() {
        for q in 0..4 {
            // x_i inv: exactly the v_i the reflection will use
            let x = r[q][col] * scale;
            for l in 0..S {
                acc[q][l] += x * r[q][l];
            }
        }
    }
    for (q, r) in quads.remainder().iter().enumerate() {
        let x = r[col] * scale;
        for l in 0..S {
            acc[q][l] += x * r[l];
        }
    }
    for l in 0..S {
        out[l] = (acc[0][l] + acc[1][l]) + (acc[2][l] + acc[3][l]);
    }
}

/// [`Reflect`] on rows of `S` values; two accumulators over alternate rows.
#[inline(always)]
fn reflect_n<const S: usize>(
    h: Reflect,
    rows: &mut [f64],
    w: &[f64; MAX_STRIDE],
    u: &mut [f64; MAX_STRIDE],
    sq: &mut [f64; MAX_STRIDE],
) {
    let (rows, _) = rows.as_chunks_mut::<S>();
    let w: &[f64; S] = w[..S].try_into().expect("S <= MAX_STRIDE");
    let update = |r: &mut [f64; S], v: f64| {
        let t = h.tau * v;
        for l in 0..S {
            r[l] -= t * w[l];
        }
    };
    let mut acc = [[0.0f64; S]; 2];
    let (pivot, below) = rows.split_first_mut().expect("a pivot row");
    update(pivot, 1.0);
    match h.next {
        Some(next) => {
            // row 1 is the next pivot: updated, not gathered
            let mut iter = below.iter_mut();
            if let Some(r) = iter.next() {
                let v = r[h.col] * h.inv;
                update(r, v);
            }
            let rest = iter.into_slice();
            let mut pairs = rest.chunks_exact_mut(2);
            for two in pairs.by_ref() {
                for q in 0..2 {
                    let v = two[q][h.col] * h.inv;
                    update(&mut two[q], v);
                    let x = two[q][next];
                    for l in 0..S {
                        acc[q][l] += x * two[q][l];
                    }
                }
            }
            if let [r] = pairs.into_remainder() {
                let v = r[h.col] * h.inv;
                update(r, v);
                let x = r[next];
                for l in 0..S {
                    acc[0][l] += x * r[l];
                }
            }
            for l in 0..S {
                u[l] = acc[0][l] + acc[1][l];
            }
        }
        None => {
            let mut pairs = below.chunks_exact_mut(2);
            for two in pairs.by_ref() {
                for q in 0..2 {
                    let v = two[q][h.col] * h.inv;
                    update(&mut two[q], v);
                    for l in 0..S {
                        acc[q][l] += two[q][l] * two[q][l];
                    }
                }
            }
            if let [r] = pairs.into_remainder() {
                let v = r[h.col] * h.inv;
                update(r, v);
                for l in 0..S {
                    acc[0][l] += r[l] * r[l];
                }
            }
            for l in 0..S {
                sq[l] = acc[0][l] + acc[1][l];
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use faer::Mat;
    use faer::linalg::solvers::SolveLstsq;

    fn matrix(k: usize, n: usize, seed: u64) -> Vec<f64> {
        let mut x = seed;
        (0..k * n)
            .map(|_| {
                x = x
                    .wrapping_mul(6364136223846793005)
                    .wrapping_add(1442695040888963407);
                (x >> 11) as f64 / (1u64 << 53) as f64 - 0.5
            })
            .collect()
    }

    /// R and the residual norms agree with faer's QR of the same matrix
    /// (up to the sign of each row of R).
    #[test]
    fn agrees_with_a_dense_qr() {
        for (k, np, c) in [
            (961, 5, 3),
            (37, 3, 1),
            (8, 5, 3),
            (3, 5, 2),
            (100, 13, 3),
            (90, 30, 12),
            (9, 12, 3),
            (200, 10, 60),
        ] {
            let cols = np + c;
            let data = matrix(k, cols, k as u64);
            let mut qr = TallQr::new(k, cols);
            for i in 0..k {
                qr.row_mut(i)
                    .copy_from_slice(&data[i * cols..(i + 1) * cols]);
            }
            qr.factor(np);
            let m = Mat::<f64>::from_fn(k, np, |i, j| data[i * cols + j]);
            let full = Mat::<f64>::from_fn(k, cols, |i, j| data[i * cols + j]);
            let full_qr = full.qr();
            let r_ref = full_qr.thin_R();
            let top = np.min(k);
            for i in 0..top {
                let sign = (qr.r(i, i) * r_ref[(i, i)]).signum();
                for j in i..cols {
                    let (a, b) = (qr.r(i, j), sign * r_ref[(i, j)]);
                    assert!(
                        (a - b).abs() <= 1e-12 * (1.0 + b.abs()),
                        "{k} {i} {j}: {a} vs {b}"
                    );
                }
            }
            // residual of each target against an independent least squares
            for ch in 0..c {
                let y = Mat::<f64>::from_fn(k, 1, |i, _| data[i * cols + np + ch]);
                let resid = if k > np {
                    let sol = m.qr().solve_lstsq(&y);
                    let fitted = &m * &sol;
                    (0..k)
                        .map(|i| (y[(i, 0)] - fitted[(i, 0)]).powi(2))
                        .sum::<f64>()
                } else {
                    0.0
                };
                let got = qr.tail_norm2(np + ch);
                assert!(
                    (got - resid).abs() <= 1e-10 * (1.0 + resid),
                    "{k}: {got} vs {resid}"
                );
            }
        }
    }

    #[test]
    fn zero_and_dependent_columns_stay_finite() {
        let (k, cols) = (20, 4);
        let mut qr = TallQr::new(k, cols);
        for i in 0..k {
            // column 1 is zero, column 2 repeats column 0
            let x = i as f64 * 0.1;
            qr.row_mut(i).copy_from_slice(&[x, 0.0, x, 1.0]);
        }
        qr.factor(3);
        for i in 0..3 {
            for j in i..cols {
                assert!(qr.r(i, j).is_finite());
            }
        }
        assert!(qr.tail_norm2(3).is_finite());
        // huge values do not overflow the norms
        let mut qr = TallQr::new(k, 2);
        for i in 0..k {
            qr.row_mut(i)
                .copy_from_slice(&[1e200 * (i + 1) as f64, 1.0]);
        }
        qr.factor(1);
        assert!(qr.r(0, 0).is_finite() && qr.r(0, 0).abs() > 1e200);
    }
}
/// A benchmark, not a test (ignored; it asserts nothing): this kernel
/// against faer's unblocked Householder QR on the fitting pass's shape,
/// 961 x 8 with 5 reflectors. Run with
/// `cargo test --release --lib bench_qr_against_faer -- --ignored --nocapture`.
#[cfg(test)]
mod bench {
    use super::*;
    #[test]
    #[ignore]
    fn bench_qr_against_faer() {
        use faer::dyn_stack::{MemBuffer, MemStack};
        use faer::linalg::qr::no_pivoting::factor;
        let (k, cols, np) = (961, 8, 5);
        let data: Vec<f64> = (0..k * cols)
            .map(|i| ((i * 7919) % 1000) as f64 / 1000.0)
            .collect();
        let mut qr = TallQr::new(k, cols);
        let n = 20000;
        let t0 = std::time::Instant::now();
        let mut acc = 0.0;
        for _ in 0..n {
            for i in 0..k {
                qr.row_mut(i)
                    .copy_from_slice(&data[i * cols..(i + 1) * cols]);
            }
            qr.factor(np);
            acc += qr.r(0, 0) + qr.tail_norm2(5);
        }
        let mine = t0.elapsed().as_secs_f64() / n as f64;
        let t0 = std::time::Instant::now();
        for _ in 0..n {
            for i in 0..k {
                qr.row_mut(i)
                    .copy_from_slice(&data[i * cols..(i + 1) * cols]);
            }
            acc += qr.r(3, 3);
        }
        let copy = t0.elapsed().as_secs_f64() / n as f64;
        let mut m = faer::Mat::<f64>::zeros(k, cols);
        let mut coeff = faer::Mat::<f64>::zeros(1, cols);
        let scratch =
            factor::qr_in_place_scratch::<f64>(k, cols, 1, faer::Par::Seq, Default::default());
        let mut buf = MemBuffer::new(scratch);
        let t0 = std::time::Instant::now();
        for _ in 0..n {
            for j in 0..cols {
                for i in 0..k {
                    m[(i, j)] = data[i * cols + j];
                }
            }
            factor::qr_in_place(
                m.as_mut(),
                coeff.as_mut(),
                faer::Par::Seq,
                MemStack::new(&mut buf),
                Default::default(),
            );
            acc += m[(0, 0)];
        }
        let theirs = t0.elapsed().as_secs_f64() / n as f64;
        eprintln!(
            "per 961 x 8 matrix: TallQr {:.2} us, faer {:.2} us (filling the matrix: {:.2} us; checksum {acc})",
            mine * 1e6,
            theirs * 1e6,
            copy * 1e6
        );
    }
}
