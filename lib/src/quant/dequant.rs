//! Values to codes and codes to values, exactly as docs/format.md states
//! them (a reader in any language reproduces them bit for bit: IEEE 754
//! multiplies and divides in f64, one rounding to f32, no libm).

use super::{CODE_LIMIT, ROW_MAX_BITS};

const DROPPED: u32 = 23 - ROW_MAX_BITS;

/// The code of a row maximum m ≥ 0: its f32 bit pattern rounded to
/// [`ROW_MAX_BITS`] mantissa bits (to nearest, ties up). 0 only for m = 0
/// (a zero row); never a code whose value is infinite.
pub fn row_max_code(m: f32) -> u32 {
    if m <= 0.0 {
        return 0;
    }
    let bits = m.to_bits();
    let mut code = (bits + (1 << (DROPPED - 1))) >> DROPPED;
    if code << DROPPED >= f32::INFINITY.to_bits() {
        code -= 1;
    }
    code.max(1)
}

/// The row maximum a code stands for.
pub fn row_max_value(code: u32) -> f32 {
    f32::from_bits(code << DROPPED)
}

/// The nearest code of `v` for `step` (ties away from zero), saturated at
/// ±[`CODE_LIMIT`].
pub fn code(v: f64, step: f64) -> i32 {
    let q = (v / step).round();
    q.clamp(-(CODE_LIMIT as f64), CODE_LIMIT as f64) as i32
}

/// f_j(x_r) from its code: (q · f_step) / (m · g_j); 0 for a zero row or a
/// zero term.
pub fn f_value(q: i32, f_step: f64, m: f32, g: f64) -> f32 {
    if m <= 0.0 || g == 0.0 {
        0.0
    } else {
        ((q as f64 * f_step) / (m as f64 * g)) as f32
    }
}

/// beta from its code: (q · beta_step) / m; 0 for a zero row.
pub fn beta_value(q: i32, beta_step: f64, m: f32) -> f32 {
    if m <= 0.0 {
        0.0
    } else {
        ((q as f64 * beta_step) / m as f64) as f32
    }
}

/// A row's step: the file's `step` times 2^-e (exact: a power of two, for
/// any e ≤ [`super::ROW_EXP_LIMIT`] and step ≥ 2^-700).
pub fn refined(step: f64, e: u32) -> f64 {
    step * f64::from_bits(((1023 - e as u64) & 0x7ff) << 52)
}

/// h_j(a) from its code: q · step_j.
pub fn h_value(q: i32, step: f64) -> f32 {
    (q as f64 * step) as f32
}

/// The values of an nmf H's codes (C·K rows of `kd`, row r's step
/// `steps[r]`), as [`h_value`] gives each.
pub fn h_values(codes: &[i32], steps: &[f64], kd: usize) -> Vec<f32> {
    codes
        .iter()
        .enumerate()
        .map(|(i, &q)| h_value(q, steps[i / kd]))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn row_maxima_keep_their_order_and_precision() {
        let mut last = 0;
        for i in 0..1800 {
            let m = (1.0e-30f64 * 1.07f64.powi(i)) as f32;
            let c = row_max_code(m);
            assert!(c >= last, "codes are monotone");
            last = c;
            let v = row_max_value(c);
            assert!(((v - m) / m).abs() <= 1.0 / 512.0, "{m} -> {v}");
        }
        assert_eq!(row_max_code(0.0), 0);
        assert!(row_max_value(row_max_code(f32::MAX)).is_finite());
        assert!(row_max_value(row_max_code(f32::from_bits(1))) > 0.0);
    }

    #[test]
    fn refined_steps_are_exact_powers_of_two() {
        for e in [0u32, 1, 7, 52, 200, 255] {
            let s = refined(3.0e-7, e);
            assert_eq!(s, 3.0e-7 / 2f64.powi(e as i32), "e = {e}");
        }
    }

    #[test]
    fn codes_round_to_nearest_and_saturate() {
        assert_eq!(code(2.49, 1.0), 2);
        assert_eq!(code(-2.5, 1.0), -3);
        assert_eq!(code(1e300, 1.0), CODE_LIMIT as i32);
        let (m, g, step) = (0.37f32, 3.2f64, 1e-5);
        let q = code(0.123 * m as f64, step);
        let f = f_value(q, step, m, g);
        assert!(((f as f64 * g) - 0.123).abs() <= step / m as f64);
    }
}
