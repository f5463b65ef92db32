//! Stage 3, the solve (no pass): u(xo) = G(xo)^-1 p(xo), the least-squares
//! u of each exit point, with G the Gram matrix of v over the offsets whose
//! entry point is on the grid; and the rounding of v and u to codes.

use crate::dataset::Shape;
use crate::quant::dequant;

/// The Gram matrix G(xo) of v over the offsets whose entry point is on the
/// grid, for any exit point: those offsets form a rectangle, so G comes
/// from 2-D prefix sums of each offset's outer products in O(S^2).
pub(super) struct Grams {
    prefix: Vec<f64>,
    terms: usize,
    shape: Shape,
}

impl Grams {
    pub(super) fn new(shape: &Shape, v: &[f64], terms: usize) -> Self {
        let (kh, kw, c) = (shape.kh as usize, shape.kw as usize, shape.channels());
        let s2 = terms * terms;
        // prefix[(y, x)] = sum over dy < y, dx < x of the outer products
        let mut prefix = vec![0.0f64; (kh + 1) * (kw + 1) * s2];
        let cell = |y: usize, x: usize| (y * (kw + 1) + x) * s2;
        let mut outer = vec![0.0f64; s2];
        for dy in 0..kh {
            for dx in 0..kw {
                let d = dy * kw + dx;
                outer.fill(0.0);
                for ch in 0..c {
                    let vs = &v[(d * c + ch) * terms..][..terms];
                    for a in 0..terms {
                        for b in 0..terms {
                            outer[a * terms + b] += vs[a] * vs[b];
                        }
                    }
                }
                for i in 0..s2 {
                    prefix[cell(dy + 1, dx + 1) + i] =
                        outer[i] + prefix[cell(dy, dx + 1) + i] + prefix[cell(dy + 1, dx) + i]
                            - prefix[cell(dy, dx) + i];
                }
            }
        }
        Grams {
            prefix,
            terms,
            shape: *shape,
        }
    }

    /// G of exit point (oy, ox) into `g` (S x S).
    pub(super) fn at(&self, oy: usize, ox: usize, g: &mut [f64]) {
        let (h, w) = (self.shape.h as usize, self.shape.w as usize);
        let (kh, kw) = (self.shape.kh as usize, self.shape.kw as usize);
        let (ry, rx) = (kh / 2, kw / 2);
        let s2 = self.terms * self.terms;
        // offsets dy whose entry oy - dy + ry is on the grid
        let (dy0, dy1) = ((oy + ry + 1).saturating_sub(h), (oy + ry + 1).min(kh));
        let (dx0, dx1) = ((ox + rx + 1).saturating_sub(w), (ox + rx + 1).min(kw));
        let cell = |y: usize, x: usize| (y * (kw + 1) + x) * s2;
        for (i, gi) in g.iter_mut().enumerate().take(s2) {
            *gi = self.prefix[cell(dy1, dx1) + i]
                - self.prefix[cell(dy0, dx1) + i]
                - self.prefix[cell(dy1, dx0) + i]
                + self.prefix[cell(dy0, dx0) + i];
        }
    }

    /// Sum over exit points of dᵀ G d, with d(xo) = `delta`'s S values.
    pub(super) fn quadratic_sum(&self, delta: &[f64]) -> f64 {
        let (h, w, s) = (self.shape.h as usize, self.shape.w as usize, self.terms);
        let mut g = vec![0.0f64; s * s];
        let mut sum = 0.0;
        for oy in 0..h {
            for ox in 0..w {
                self.at(oy, ox, &mut g);
                let d = &delta[(oy * w + ox) * s..][..s];
                for a in 0..s {
                    let row: f64 = (0..s).map(|b| g[a * s + b] * d[b]).sum();
                    sum += d[a] * row;
                }
            }
        }
        sum
    }
}

/// u (N x S): each exit point's least-squares coefficients, G(xo)^-1 p(xo).
pub(super) fn solve(grams: &Grams, p: &[f64]) -> Vec<f64> {
    let (h, w, terms) = (grams.shape.h as usize, grams.shape.w as usize, grams.terms);
    let mut u = vec![0.0f64; h * w * terms];
    let mut g = vec![0.0f64; terms * terms];
    for oy in 0..h {
        for ox in 0..w {
            grams.at(oy, ox, &mut g);
            let r = oy * w + ox;
            let x = &mut u[r * terms..(r + 1) * terms];
            x.copy_from_slice(&p[r * terms..(r + 1) * terms]);
            cholesky_solve(&mut g, x, terms);
            // a point whose solution f32 cannot hold (errors near f32's
            // range over offsets G hardly sees) keeps no exit terms
            if !x
                .iter()
                .all(|v| v.is_finite() && v.abs() <= f32::MAX as f64 / 4.0)
            {
                x.fill(0.0);
            }
        }
    }
    u
}

/// Bits below a term's largest |v| that v's step keeps. v is rounded
/// before u is fitted, so u's least squares absorbs most of its rounding:
/// measured on marble at T = 40, S = 64, 8 bits add 0.008% to the MSE
/// (12 bits: none visible, 6 bits: 0.28%) and save 40% of exit_v's bytes
/// against 12.
pub(super) const V_BITS: u32 = 8;

/// Rounds v (kc x S, offset-channel-major) to codes with one step per
/// term: max |v_s| / 2^V_BITS. Returns the steps and the codes in the
/// file's order (S x K x C).
pub(super) fn quantize_v(v: &mut [f64], kc: usize, terms: usize) -> (Vec<f64>, Vec<i32>) {
    let steps: Vec<f64> = (0..terms)
        .map(|s| {
            let max = (0..kc).fold(0.0f64, |m, i| m.max(v[i * terms + s].abs()));
            (max / (1u64 << V_BITS) as f64).max(f64::MIN_POSITIVE)
        })
        .collect();
    let mut codes = vec![0i32; terms * kc];
    for i in 0..kc {
        for s in 0..terms {
            let q = dequant::code(v[i * terms + s], steps[s]);
            codes[s * kc + i] = q;
            v[i * terms + s] = dequant::h_value(q, steps[s]) as f64;
        }
    }
    (steps, codes)
}

/// Rounds u to codes of one step so that rounding adds about 3/4 of
/// `budget` times `sse` (the error with u unquantized) and never more than
/// `budget`: rounding a least-squares solution adds exactly δuᵀ G δu, which
/// is measured for each step tried. Returns (step, added fraction) and the
/// codes; u becomes the values the codes stand for.
pub(super) fn quantize_u(
    u: &mut [f64],
    grams: &Grams,
    sse: f64,
    budget: f64,
) -> ((f64, f64), Vec<i32>) {
    let max = u.iter().fold(0.0f64, |m, x| m.max(x.abs()));
    let floor = (max / (1u64 << 24) as f64).max(f64::MIN_POSITIVE);
    let target = 0.75 * budget * sse;
    let mut step = ((12.0 * target / u.len().max(1) as f64).sqrt()).max(floor);
    let round = |step: f64| -> (Vec<i32>, f64) {
        let codes: Vec<i32> = u.iter().map(|&x| dequant::code(x, step)).collect();
        let delta: Vec<f64> = codes
            .iter()
            .zip(u.iter())
            .map(|(&q, &x)| dequant::h_value(q, step) as f64 - x)
            .collect();
        (codes, grams.quadratic_sum(&delta))
    };
    let (mut codes, mut added) = round(step);
    for _ in 0..6 {
        if added <= budget * sse || step <= floor {
            break;
        }
        step = (step * (target / added).sqrt() * 0.9).max(floor);
        (codes, added) = round(step);
    }
    for (x, &q) in u.iter_mut().zip(&codes) {
        *x = dequant::h_value(q, step) as f64;
    }
    let fraction = if sse > 0.0 { added / sse } else { 0.0 };
    ((step, fraction), codes)
}

/// Solves G x = b in place (G symmetric positive semi-definite, n x n),
/// with a ridge of 1e-10 of G's mean diagonal: directions G cannot see
/// (an exit point in a corner sees few offsets) get 0, not noise.
pub(super) fn cholesky_solve(g: &mut [f64], b: &mut [f64], n: usize) {
    let trace: f64 = (0..n).map(|i| g[i * n + i]).sum();
    let ridge = 1e-10 * trace / n.max(1) as f64 + f64::MIN_POSITIVE;
    for i in 0..n {
        g[i * n + i] += ridge;
    }
    for j in 0..n {
        let mut d = g[j * n + j];
        for k in 0..j {
            d -= g[j * n + k] * g[j * n + k];
        }
        let d = d.max(ridge).sqrt();
        g[j * n + j] = d;
        for i in j + 1..n {
            let mut s = g[i * n + j];
            for k in 0..j {
                s -= g[i * n + k] * g[j * n + k];
            }
            g[i * n + j] = s / d;
        }
    }
    for i in 0..n {
        let mut s = b[i];
        for k in 0..i {
            s -= g[i * n + k] * b[k];
        }
        b[i] = s / g[i * n + i];
    }
    for i in (0..n).rev() {
        let mut s = b[i];
        for k in i + 1..n {
            s -= g[k * n + i] * b[k];
        }
        b[i] = s / g[i * n + i];
    }
}
