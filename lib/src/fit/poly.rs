//! The polynomial basis: Chebyshev polynomials of the first kind on [0, 1],
//! phi_p(x) = T_p(2x - 1).
//!
//! The reconstructed normalized mean lies (up to fitting error) in [0, 1],
//! where monomials x^p become nearly parallel as p grows (the design matrix's
//! condition number explodes around P = 10); Chebyshev polynomials span the
//! same space, so the model is the paper's, and stay well conditioned at
//! P = 12 and beyond. docs/format.md pins the basis for other readers.

/// Writes phi_0(x) .. phi_P(x) into `out` (length P + 1).
#[inline]
pub fn basis(x: f64, out: &mut [f64]) {
    let t = 2.0 * x - 1.0;
    let mut prev = 1.0;
    let mut cur = t;
    for (p, o) in out.iter_mut().enumerate() {
        *o = match p {
            0 => 1.0,
            1 => t,
            _ => {
                let next = 2.0 * t * cur - prev;
                prev = cur;
                cur = next;
                next
            }
        };
    }
}

/// The mean square over `xs` and channels of the slope d/dx of the
/// polynomials `beta` (C x (P+1), row-major): sum_p beta_p phi_p'(x), with
/// phi_p'(x) = 2 p U_{p-1}(2x - 1) (U the Chebyshev polynomials of the
/// second kind). How much an error in x moves the colours.
pub fn mean_square_slope(xs: &[f64], beta: &[f32], channels: usize) -> f64 {
    let np = beta.len() / channels.max(1);
    if np < 2 || xs.is_empty() {
        return 0.0;
    }
    let mut du = vec![0.0f64; np];
    let mut total = 0.0;
    for &x in xs {
        let t = 2.0 * x - 1.0;
        // du[p] = phi_p'(x) = 2 p U_{p-1}(t)
        let (mut u_prev, mut u) = (0.0f64, 1.0f64);
        for (p, d) in du.iter_mut().enumerate().skip(1) {
            *d = 2.0 * p as f64 * u;
            let next = 2.0 * t * u - u_prev;
            (u_prev, u) = (u, next);
        }
        for b in beta.chunks_exact(np) {
            let slope: f64 = b.iter().zip(&du).skip(1).map(|(&b, d)| b as f64 * d).sum();
            total += slope * slope;
        }
    }
    total / xs.len() as f64
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn slopes_are_the_derivatives_of_the_series() {
        // beta = phi_2 = T_2(2x - 1), whose derivative is 4 T_2'(t) / 2...
        // checked against a central difference instead
        let beta = [0.3f32, -0.7, 0.25, 0.125];
        let series = |x: f64| {
            let mut phi = [0.0; 4];
            basis(x, &mut phi);
            phi.iter()
                .zip(&beta)
                .map(|(p, &b)| p * b as f64)
                .sum::<f64>()
        };
        for x in [0.05, 0.4, 0.93] {
            let h = 1e-6;
            let numeric = (series(x + h) - series(x - h)) / (2.0 * h);
            let ms = mean_square_slope(&[x], &beta, 1);
            assert!(
                (ms.sqrt() - numeric.abs()).abs() < 1e-6,
                "{x}: {ms} vs {numeric}"
            );
        }
    }

    #[test]
    fn basis_is_chebyshev_on_unit_interval() {
        let mut phi = [0.0; 4];
        basis(0.75, &mut phi); // t = 0.5
        assert_eq!(phi, [1.0, 0.5, 2.0 * 0.25 - 1.0, 4.0 * 0.125 - 3.0 * 0.5]);
    }
}
