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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn basis_is_chebyshev_on_unit_interval() {
        let mut phi = [0.0; 4];
        basis(0.75, &mut phi); // t = 0.5
        assert_eq!(phi, [1.0, 0.5, 2.0 * 0.25 - 1.0, 4.0 * 0.125 - 3.0 * 0.5]);
    }
}
