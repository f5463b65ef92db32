//! One row's least-squares problem, solved stably: the triangular factor
//! R of the design matrix with the targets appended, from the normal
//! equations where they are well conditioned ([`super::gram`]: the large
//! majority of rows) and from a Householder QR
//! where they are not ([`super::householder`]), then an SVD (faer) of the
//! small triangular factor for the minimum-norm solution when the design
//! is rank deficient (a row whose reconstructed mean takes fewer than
//! P + 1 distinct values).

use faer::Mat;

use super::gram::GramFactor;
use super::householder::TallQr;
use crate::error::{Error, Result};

/// Scratch for fitting many rows of one shape: the augmented matrix [X | Y]
/// and its factor, allocated once.
pub struct RowFitter {
    channels: usize,
    degree: usize,
    qr: TallQr,
    gram: GramFactor,
    /// The last [`RowFitter::factor`] went through the normal equations.
    by_gram: bool,
    /// Whether the normal equations may be used (the tests compare).
    allow_gram: bool,
}

/// R of the last factorization, whichever way it was computed.
#[derive(Clone, Copy)]
enum Factor<'a> {
    Qr(&'a TallQr),
    Gram(&'a GramFactor),
}

impl Factor<'_> {
    #[inline]
    fn r(&self, i: usize, j: usize) -> f64 {
        match self {
            Factor::Qr(q) => q.r(i, j),
            Factor::Gram(g) => g.r(i, j),
        }
    }

    fn tail_norm2(&self, j: usize) -> f64 {
        match self {
            Factor::Qr(q) => q.tail_norm2(j),
            Factor::Gram(g) => g.tail_norm2(j),
        }
    }
}

impl RowFitter {
    /// A fitter for rows of `offsets` values of `channels` channels at
    /// `degree` (at most 32, as `CompressOptions` checks).
    pub fn new(offsets: usize, channels: usize, degree: usize) -> Self {
        assert!(degree < MAX_COEFFICIENTS, "degree {degree} above 32");
        let cols = degree + 1 + channels;
        RowFitter {
            channels,
            degree,
            qr: TallQr::new(offsets, cols),
            gram: GramFactor::new(cols),
            by_gram: false,
            allow_gram: true,
        }
    }

    /// This fitter with every row through the QR.
    pub fn qr_only(self) -> Self {
        RowFitter {
            allow_gram: false,
            ..self
        }
    }

    /// Whether the last factorization went through the normal equations
    /// (else the QR).
    pub fn used_normal_equations(&self) -> bool {
        self.by_gram
    }

    /// Fits `targets` (K x C, row-major) as degree-P polynomials of `x`
    /// (K values) into `beta` (C x (P+1), row-major); returns the squared
    /// error of the stored (f32-rounded) coefficients over all K x C targets.
    ///
    /// One Householder QR of the augmented matrix [X | Y] gives
    /// R = [[R11, R12], [0, R22]] with R12 = Q1^T Y, so beta = R11^+ R12
    /// without forming Q. Coefficients are stored in f32, and because Q is
    /// orthogonal the error of any stored b is exactly
    /// ||R11 b - R12||^2 + ||R22||^2, cheap to evaluate. When R11's diagonal
    /// spans less than six orders of magnitude and rounding its
    /// back-substitution solution to f32 costs under 1% of the residual,
    /// that solution is kept. Otherwise an SVD of the small factor gives the
    /// truncated-SVD solutions with r = 0 ..= rank directions (singular
    /// values below `16 max(K, P+1) eps s_max` count as zero; r = rank is
    /// the minimum-norm solution) and the one that fits best after rounding
    /// to f32 is kept, among those and the reduced-degree fits (degree
    /// 0 .. P-1, from the leading blocks of the same R): an ill-conditioned
    /// row gets the most accurate representable fit rather than huge
    /// cancelling coefficients.
    pub fn fit(&mut self, x: &[f64], targets: &[f64], beta: &mut [f64]) -> Result<f64> {
        self.factor(x, targets);
        self.solve(self.degree, beta)
    }

    /// [`RowFitter::fit`] for coefficients stored as `round` rounds them
    /// (a quantized file's codes): the candidates are judged after that
    /// rounding, and the back-substitution solution is kept only while
    /// rounding it costs at most `tolerance` of the residual. Returns the
    /// squared error of the coefficients as `round` leaves them, and
    /// leaves the unrounded chosen coefficients in `beta`.
    pub fn fit_rounded(
        &mut self,
        x: &[f64],
        targets: &[f64],
        beta: &mut [f64],
        round: &dyn Fn(f64) -> f64,
        tolerance: f64,
    ) -> Result<f64> {
        self.factor(x, targets);
        self.solve_with(self.degree, beta, round, tolerance)
    }

    /// The QR of [X | Y] at this fitter's degree, for [`RowFitter::solve`].
    pub fn factor(&mut self, x: &[f64], targets: &[f64]) {
        let (c, np) = (self.channels, self.degree + 1);
        assert_eq!(x.len(), self.qr.rows(), "one value of x per offset");
        // the normal equations where they are exact enough: more rows than
        // unknowns, and the guards of `GramFactor::factor_design`
        self.by_gram = self.allow_gram
            && x.len() > np
            && GramFactor::fits(np + c)
            && self.gram.factor_design(x, targets, np, c);
        if !self.by_gram {
            let (a, stride) = self.qr.rows_mut();
            by_shape!(np, c, a, stride, x, targets);
            self.qr.factor(np);
        }
    }

    /// The degree-`degree` fit (at most this fitter's degree) of the last
    /// [`RowFitter::factor`] into `beta` (C x (degree+1)), and its squared
    /// error. Householder QR factors the columns in order, so the leading
    /// (degree+1) block of R is the QR of phi_0 .. phi_degree and the rows
    /// below it in the target columns hold that fit's residual: one QR at
    /// the highest degree serves every lower one (what `sweep` uses), with
    /// the same numbers as a QR at that degree up to rounding.
    ///
    /// (One function of ~130 lines: the back substitution, the
    /// rank-deficient fallback through the SVD of R and the residual read
    /// off the same reflected columns share one view of the QR; split, each
    /// part would re-derive it.)
    pub fn solve(&self, degree: usize, beta: &mut [f64]) -> Result<f64> {
        self.solve_with(degree, beta, &|b| b as f32 as f64, 0.01)
    }

    /// [`RowFitter::solve`] with coefficients stored as `round` leaves
    /// them, the direct solution kept while rounding costs at most
    /// `tolerance` of the residual.
    fn solve_with(
        &self,
        degree: usize,
        beta: &mut [f64],
        round: &dyn Fn(f64) -> f64,
        tolerance: f64,
    ) -> Result<f64> {
        assert!(degree <= self.degree, "degree above the factored one");
        let (c, np, top) = (self.channels, degree + 1, self.degree + 1);
        let qr = if self.by_gram {
            Factor::Gram(&self.gram)
        } else {
            Factor::Qr(&self.qr)
        };
        let k = self.qr.rows();
        // R is the upper triangle of the factored matrix; with K < P + 1
        // rows only its first K rows exist.
        let m = k.min(np);
        beta.fill(0.0);
        // The coefficients are stored in f32. Since Q is orthogonal, the
        // error of stored coefficients b over the K offsets is exactly
        // ||R11 b - R12_c||^2 + ||R22_c||^2, so candidate solutions are
        // judged by that, after rounding, at (P+1)^2 cost each.
        let rounded_misfit = |ch: usize, b: &[f64]| -> f64 {
            // each coefficient rounded once, not once per row of R
            let mut rounded = [0.0f64; MAX_COEFFICIENTS];
            for (r, &x) in rounded.iter_mut().zip(b) {
                *r = round(x);
            }
            (0..m)
                .map(|i| {
                    let fitted: f64 = (i..np).map(|j| qr.r(i, j) * rounded[j]).sum();
                    (fitted - qr.r(i, top + ch)).powi(2)
                })
                .sum()
        };
        // (residual, total ||Y_c||^2) per channel: the residual is R's rows
        // m .. top of the target column plus its norm below R.
        let channel_scale: Vec<(f64, f64)> = (0..c)
            .map(|ch| {
                let fitted: f64 = (0..m).map(|i| qr.r(i, top + ch).powi(2)).sum();
                let resid: f64 = (m..top.min(k))
                    .map(|i| qr.r(i, top + ch).powi(2))
                    .sum::<f64>()
                    + qr.tail_norm2(top + ch);
                (resid, fitted + resid)
            })
            .collect();
        let error = |beta: &[f64]| -> f64 {
            (0..c)
                .map(|ch| rounded_misfit(ch, &beta[ch * np..(ch + 1) * np]) + channel_scale[ch].0)
                .sum()
        };
        let diag_max = (0..m).map(|i| qr.r(i, i).abs()).fold(0.0, f64::max);
        let diag_min = (0..m)
            .map(|i| qr.r(i, i).abs())
            .fold(f64::INFINITY, f64::min);
        let mut direct: Option<Vec<f64>> = None;
        if m == np && diag_min > diag_max * 1e-6 {
            // Well conditioned: back-substitution R11 beta = R12.
            for ch in 0..c {
                for i in (0..np).rev() {
                    let mut acc = qr.r(i, top + ch);
                    for j in i + 1..np {
                        acc -= qr.r(i, j) * beta[ch * np + j];
                    }
                    beta[ch * np + i] = acc / qr.r(i, i);
                }
            }
            // accepted if rounding costs under 1% of the residual, or stays
            // at the level of the output's own f32 rounding
            let fine = (0..c).all(|ch| {
                let (resid, total) = channel_scale[ch];
                rounded_misfit(ch, &beta[ch * np..(ch + 1) * np])
                    <= tolerance * resid + (4.0 * F32_ROUNDING).powi(2) * total
            });
            if fine {
                return Ok(error(beta));
            }
            direct = Some(beta.to_vec());
            beta.fill(0.0);
        }
        let r11 = Mat::<f64>::from_fn(m, np, |i, j| if j >= i { qr.r(i, j) } else { 0.0 });
        let r12 = Mat::<f64>::from_fn(m, c, |i, j| qr.r(i, top + j));
        let svd = r11.thin_svd().map_err(|e| Error::Numeric {
            stage: "colour regression",
            detail: format!("{e:?}"),
        })?;
        let s = svd.S().column_vector();
        let smax = if s.nrows() > 0 { s[0] } else { 0.0 };
        let cutoff = smax * (k.max(np) as f64) * f64::EPSILON * 16.0;
        let uty = svd.U().transpose() * &r12;
        let v = svd.V();
        let usable = s.iter().take_while(|&&sv| sv > cutoff && sv > 0.0).count();
        let mut candidate = vec![0.0f64; np];
        for ch in 0..c {
            // Truncated SVD solutions with r = 0 ..= usable directions (the
            // last is the minimum-norm least-squares solution), and the
            // back-substitution one if there was one: keep whichever fits
            // best once rounded to f32.
            candidate.fill(0.0);
            let out = &mut beta[ch * np..(ch + 1) * np];
            let mut best = rounded_misfit(ch, &candidate);
            for idx in 0..usable {
                let coef = uty[(idx, ch)] / s[idx];
                for p in 0..np {
                    candidate[p] += v[(p, idx)] * coef;
                }
                let misfit = rounded_misfit(ch, &candidate);
                if misfit < best {
                    best = misfit;
                    out.copy_from_slice(&candidate);
                }
            }
            if let Some(d) = &direct {
                let d = &d[ch * np..(ch + 1) * np];
                if rounded_misfit(ch, d) < best {
                    best = rounded_misfit(ch, d);
                    out.copy_from_slice(d);
                }
            }
            // Reduced degrees: R11's leading q x q block is the QR of
            // phi_0 .. phi_{q-1}, and back-substitution on it is the
            // degree q-1 least-squares fit.
            for q in 1..np.min(m) {
                if (0..q).any(|i| qr.r(i, i).abs() <= diag_max * 1e-6) {
                    break;
                }
                candidate.fill(0.0);
                for i in (0..q).rev() {
                    let mut acc = qr.r(i, top + ch);
                    for j in i + 1..q {
                        acc -= qr.r(i, j) * candidate[j];
                    }
                    candidate[i] = acc / qr.r(i, i);
                }
                let misfit = rounded_misfit(ch, &candidate);
                if misfit < best {
                    best = misfit;
                    out.copy_from_slice(&candidate);
                }
            }
        }
        Ok(error(beta))
    }
}

/// Coefficients per channel at most: degree 32 (`CompressOptions::check`).
const MAX_COEFFICIENTS: usize = 33;

/// Unit roundoff of f32, the precision coefficients are stored in.
const F32_ROUNDING: f64 = f32::EPSILON as f64 * 0.5;

/// [`design`] for the shape at hand: fixed sizes for the common ones (up
/// to degree 7 and four channels), so each row is straight-line code and
/// consecutive rows overlap; any other shape through the general loop.
macro_rules! by_shape {
    ($np:expr, $c:expr, $($arg:expr),*) => {
        match ($np, $c) {
            (1, 1) => design::<1, 1>($($arg),*),
            (1, 2) => design::<1, 2>($($arg),*),
            (1, 3) => design::<1, 3>($($arg),*),
            (1, 4) => design::<1, 4>($($arg),*),
            (2, 1) => design::<2, 1>($($arg),*),
            (2, 2) => design::<2, 2>($($arg),*),
            (2, 3) => design::<2, 3>($($arg),*),
            (2, 4) => design::<2, 4>($($arg),*),
            (3, 1) => design::<3, 1>($($arg),*),
            (3, 2) => design::<3, 2>($($arg),*),
            (3, 3) => design::<3, 3>($($arg),*),
            (3, 4) => design::<3, 4>($($arg),*),
            (4, 1) => design::<4, 1>($($arg),*),
            (4, 2) => design::<4, 2>($($arg),*),
            (4, 3) => design::<4, 3>($($arg),*),
            (4, 4) => design::<4, 4>($($arg),*),
            (5, 1) => design::<5, 1>($($arg),*),
            (5, 2) => design::<5, 2>($($arg),*),
            (5, 3) => design::<5, 3>($($arg),*),
            (5, 4) => design::<5, 4>($($arg),*),
            (6, 1) => design::<6, 1>($($arg),*),
            (6, 2) => design::<6, 2>($($arg),*),
            (6, 3) => design::<6, 3>($($arg),*),
            (6, 4) => design::<6, 4>($($arg),*),
            (7, 1) => design::<7, 1>($($arg),*),
            (7, 2) => design::<7, 2>($($arg),*),
            (7, 3) => design::<7, 3>($($arg),*),
            (7, 4) => design::<7, 4>($($arg),*),
            (8, 1) => design::<8, 1>($($arg),*),
            (8, 2) => design::<8, 2>($($arg),*),
            (8, 3) => design::<8, 3>($($arg),*),
            (8, 4) => design::<8, 4>($($arg),*),
            (np, c) => design_any(np, c, $($arg),*),
        }
    };
}
use by_shape;

/// Fills the augmented matrix [X | Y] (rows of `stride` values in `a`): per
/// row i, the Chebyshev polynomials phi_0 .. phi_{NP-1} of t = 2 x_i - 1 by
/// phi_p = 2 t phi_{p-1} - phi_{p-2}, then the row's C targets. The same
/// operations as [`design_any`], in the same order.
#[inline(always)]
fn design<const NP: usize, const C: usize>(
    a: &mut [f64],
    stride: usize,
    x: &[f64],
    targets: &[f64],
) {
    let (targets, _) = targets.as_chunks::<C>();
    for ((row, &xi), y) in a.chunks_exact_mut(stride).zip(x).zip(targets) {
        let t = 2.0 * xi - 1.0;
        let mut phi = [0.0f64; NP];
        phi[0] = 1.0;
        if NP > 1 {
            phi[1] = t;
        }
        for p in 2..NP {
            phi[p] = 2.0 * t * phi[p - 1] - phi[p - 2];
        }
        row[..NP].copy_from_slice(&phi);
        row[NP..NP + C].copy_from_slice(y);
    }
}

/// [`design`] for any shape.
fn design_any(np: usize, c: usize, a: &mut [f64], stride: usize, x: &[f64], targets: &[f64]) {
    for ((row, &xi), y) in a
        .chunks_exact_mut(stride)
        .zip(x)
        .zip(targets.chunks_exact(c))
    {
        // in registers: through the row, each step would wait on the
        // previous store
        let t = 2.0 * xi - 1.0;
        let (mut prev, mut cur) = (1.0, t);
        row[0] = 1.0;
        if np > 1 {
            row[1] = t;
        }
        for r in row.iter_mut().take(np).skip(2) {
            let next = 2.0 * t * cur - prev;
            *r = next;
            prev = cur;
            cur = next;
        }
        row[np..np + c].copy_from_slice(y);
    }
}

/// Fits one row with fresh scratch (see [`RowFitter::fit`]).
pub fn fit_row(x: &[f64], targets: &[f64], channels: usize, degree: usize) -> Result<Vec<f64>> {
    let mut beta = vec![0.0; channels * (degree + 1)];
    RowFitter::new(x.len(), channels, degree).fit(x, targets, &mut beta)?;
    Ok(beta)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::fit::poly::basis;

    #[test]
    fn exact_polynomials_are_recovered() {
        let x: Vec<f64> = (0..40).map(|i| i as f64 / 39.0).collect();
        let truth = [[0.5, -0.25, 0.125], [1.0, 0.0, -0.5]];
        let mut targets = vec![0.0; 80];
        let mut phi = [0.0; 3];
        for (i, &xi) in x.iter().enumerate() {
            basis(xi, &mut phi);
            for c in 0..2 {
                targets[i * 2 + c] = (0..3).map(|p| truth[c][p] * phi[p]).sum();
            }
        }
        let beta = fit_row(&x, &targets, 2, 2).unwrap();
        for c in 0..2 {
            for p in 0..3 {
                assert!((beta[c * 3 + p] - truth[c][p]).abs() < 1e-12, "{beta:?}");
            }
        }
    }

    /// Squared error of f32-rounded `beta` against `targets`, computed
    /// directly from the basis.
    fn direct_error(x: &[f64], targets: &[f64], c: usize, beta: &[f64]) -> f64 {
        let np = beta.len() / c;
        let mut phi = vec![0.0; np];
        let mut sse = 0.0;
        for (i, &xi) in x.iter().enumerate() {
            basis(xi, &mut phi);
            for ch in 0..c {
                let y: f64 = (0..np)
                    .map(|p| phi[p] * (beta[ch * np + p] as f32) as f64)
                    .sum();
                sse += (y - targets[i * c + ch]).powi(2);
            }
        }
        sse
    }

    #[test]
    fn one_factorization_serves_every_lower_degree() {
        // a smooth, non-polynomial target in three channels
        let x: Vec<f64> = (0..61).map(|i| (i as f64 / 60.0).powf(1.5)).collect();
        let c = 3;
        let targets: Vec<f64> = x
            .iter()
            .flat_map(|&v| (0..c).map(move |ch| (v * (1.0 + ch as f64)).sin() + 0.1 * v.exp()))
            .collect();
        let mut top = RowFitter::new(x.len(), c, 7);
        top.factor(&x, &targets);
        let mut previous = f64::INFINITY;
        for degree in 0..=7 {
            let mut nested = vec![0.0; c * (degree + 1)];
            let err = top.solve(degree, &mut nested).unwrap();
            let mut alone = vec![0.0; c * (degree + 1)];
            let err_alone = RowFitter::new(x.len(), c, degree)
                .fit(&x, &targets, &mut alone)
                .unwrap();
            for (a, b) in nested.iter().zip(&alone) {
                assert!(
                    (a - b).abs() <= 1e-9 * (1.0 + b.abs()),
                    "{degree}: {a} vs {b}"
                );
            }
            // the reported error is the stored coefficients' true error
            let direct = direct_error(&x, &targets, c, &nested);
            assert!(
                (err - direct).abs() <= 1e-9 * direct.max(1e-20),
                "{err} vs {direct}"
            );
            assert!((err - err_alone).abs() <= 1e-9 * err.max(1e-20));
            assert!(
                err <= previous * (1.0 + 1e-12),
                "error rose at degree {degree}"
            );
            previous = err;
        }
    }

    /// Rows as the fitting pass sees them: a normalized mean (mostly small
    /// values, the kernel's tail; a peak of 1) and colours that are a
    /// polynomial of it plus noise of relative size `noise`.
    fn row(
        rng: &mut crate::rng::SplitMix64,
        k: usize,
        c: usize,
        noise: f64,
    ) -> (Vec<f64>, Vec<f64>) {
        let spread = 1.0 + 20.0 * rng.next_unit();
        let x: Vec<f64> = (0..k)
            .map(|i| {
                if i == 0 {
                    1.0
                } else {
                    (-(spread * rng.next_unit())).exp()
                }
            })
            .collect();
        let coef: Vec<f64> = (0..c * 3).map(|_| rng.next_unit()).collect();
        let targets = x
            .iter()
            .flat_map(|&v| {
                let coef = &coef;
                (0..c).map(move |ch| {
                    coef[3 * ch] * v + coef[3 * ch + 1] * v * v + coef[3 * ch + 2] * v.sqrt()
                })
            })
            .map(|y| y * (1.0 + noise * (rng.next_unit() - 0.5)))
            .collect();
        (x, targets)
    }

    #[test]
    fn the_normal_equations_agree_with_the_qr_wherever_they_are_used() {
        let mut rng = crate::rng::SplitMix64(11);
        let (k, c) = (961, 3);
        let mut used = 0;
        // (12: the widest design the normal equations take with RGB, its
        // Gram matrix from moments up to phi_24)
        for degree in [1, 2, 4, 7, 12] {
            let mut gram = RowFitter::new(k, c, degree);
            let mut qr = RowFitter::new(k, c, degree).qr_only();
            for (i, noise) in [1e-1, 1e-2, 1e-4, 1e-7, 0.0]
                .into_iter()
                .cycle()
                .take(100)
                .enumerate()
            {
                let (x, targets) = row(&mut rng, k, c, noise);
                let (mut b1, mut b2) = (vec![0.0; c * (degree + 1)], vec![0.0; c * (degree + 1)]);
                let e1 = gram.fit(&x, &targets, &mut b1).unwrap();
                let e2 = qr.fit(&x, &targets, &mut b2).unwrap();
                let direct = direct_error(&x, &targets, c, &b1);
                // the reported error is the stored coefficients' own, and
                // no worse than the QR's fit
                assert!(
                    (e1 - direct).abs() <= 1e-7 * direct + 1e-300,
                    "{degree}/{i}: {e1} vs {direct}"
                );
                assert!(
                    e1 <= e2 * (1.0 + 1e-6) + 1e-30,
                    "{degree}/{i}: {e1} vs {e2}"
                );
                used += gram.used_normal_equations() as usize;
            }
        }
        // the guard lets most rows through (not only the trivial ones)
        assert!(used > 200, "{used} of 500 rows used the normal equations");
    }

    #[test]
    fn rank_deficient_rows_give_finite_minimum_norm_fits() {
        // two distinct x values, degree 12: 13 unknowns, rank 2
        let x: Vec<f64> = (0..30)
            .map(|i| if i % 2 == 0 { 0.0 } else { 1.0 })
            .collect();
        let targets: Vec<f64> = x.iter().map(|&v| 0.2 + 0.6 * v).collect();
        let beta = fit_row(&x, &targets, 1, 12).unwrap();
        assert!(beta.iter().all(|b| b.is_finite()));
        let mut phi = vec![0.0; 13];
        for (&xi, &t) in x.iter().zip(&targets) {
            basis(xi, &mut phi);
            let y: f64 = phi.iter().zip(&beta).map(|(a, b)| a * b).sum();
            assert!((y - t).abs() < 1e-10);
        }
        // fewer offsets than unknowns (a 1x1 kernel)
        let beta = fit_row(&[1.0], &[0.7], 1, 4).unwrap();
        assert!(beta.iter().all(|b| b.is_finite()));
    }
}
