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

/// sum_p coef[p] phi_p(x), by Clenshaw's recurrence.
#[inline]
pub fn evaluate(coef: &[f32], x: f64) -> f64 {
    let t = 2.0 * x - 1.0;
    let (mut b1, mut b2) = (0.0f64, 0.0f64);
    for &c in coef.iter().skip(1).rev() {
        let b0 = c as f64 + 2.0 * t * b1 - b2;
        b2 = b1;
        b1 = b0;
    }
    match coef.first() {
        Some(&c0) => c0 as f64 + t * b1 - b2,
        None => 0.0,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn clenshaw_matches_the_basis() {
        let coef = [0.3f32, -1.25, 0.5, 2.0, -0.75, 0.125];
        for i in 0..=20 {
            let x = i as f64 / 20.0 * 1.2 - 0.1;
            let mut phi = [0.0; 6];
            basis(x, &mut phi);
            let direct: f64 = phi.iter().zip(coef).map(|(p, c)| p * c as f64).sum();
            assert!((direct - evaluate(&coef, x)).abs() < 1e-12);
        }
    }

    #[test]
    fn basis_is_chebyshev_on_unit_interval() {
        let mut phi = [0.0; 4];
        basis(0.75, &mut phi); // t = 0.5
        assert_eq!(phi, [1.0, 0.5, 2.0 * 0.25 - 1.0, 4.0 * 0.125 - 3.0 * 0.5]);
    }
}
