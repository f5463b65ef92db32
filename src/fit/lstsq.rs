//! One row's least-squares problem, solved stably: Householder QR of the
//! K x (P+1) design matrix (faer), then an SVD of the small triangular factor
//! for the minimum-norm solution when the design is rank deficient (a row
//! whose reconstructed mean takes fewer than P + 1 distinct values).
//! Never the normal equations.

use faer::Mat;

use super::poly::basis;
use crate::error::{Error, Result};

/// Fits `targets` (K x C, row-major) as degree-`degree` polynomials of `x`
/// (K values). Returns beta (C x (P+1), row-major), f64.
pub fn fit_row(x: &[f64], targets: &[f64], channels: usize, degree: usize) -> Result<Vec<f64>> {
    let k = x.len();
    let np = degree + 1;
    let mut design = Mat::<f64>::zeros(k, np);
    let mut phi = vec![0.0; np];
    for (i, &xi) in x.iter().enumerate() {
        basis(xi, &mut phi);
        for (p, &v) in phi.iter().enumerate() {
            design[(i, p)] = v;
        }
    }
    let rhs = Mat::<f64>::from_fn(k, channels, |i, c| targets[i * channels + c]);
    let qr = design.qr();
    let q = qr.compute_thin_Q();
    let r = qr.thin_R().to_owned();
    let qty = q.transpose() * &rhs;
    let svd = r.thin_svd().map_err(|e| Error::Numeric {
        stage: "colour regression",
        detail: format!("{e:?}"),
    })?;
    let s = svd.S().column_vector();
    let smax = if s.nrows() > 0 { s[0] } else { 0.0 };
    let cutoff = smax * (k.max(np) as f64) * f64::EPSILON * 16.0;
    let uty = svd.U().transpose() * &qty;
    let v = svd.V();
    let mut beta = vec![0.0f64; channels * np];
    for (idx, sv) in s.iter().enumerate() {
        if *sv <= cutoff || *sv == 0.0 {
            continue;
        }
        for c in 0..channels {
            let coef = uty[(idx, c)] / sv;
            for p in 0..np {
                beta[c * np + p] += v[(p, idx)] * coef;
            }
        }
    }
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

    #[test]
    fn rank_deficient_rows_give_finite_minimum_norm_fits() {
        // two distinct x values, degree 12: 13 unknowns, rank 2
        let x: Vec<f64> = (0..30).map(|i| if i % 2 == 0 { 0.0 } else { 1.0 }).collect();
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
