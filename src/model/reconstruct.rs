//! Reconstruction of one row from the factored model. One function serves the
//! fitting stage (to measure its own error), `eval`, `decode`, the library's
//! evaluation and albedo, so they all compute exactly the same numbers.

use crate::preprocess::{Aligner, RowAlign};

/// The term vectors of a model in the form reconstruction wants: h_j(d)
/// widened to f64, term-major, and the scalars g_j.
#[derive(Clone, Debug)]
pub struct Terms {
    pub terms: usize,
    pub offsets: usize,
    pub h: Vec<f64>,
    pub g: Vec<f64>,
}

impl Terms {
    pub fn new(terms: usize, offsets: usize, h: &[f32], g: &[f64]) -> Self {
        Terms {
            terms,
            offsets,
            h: h.iter().map(|&x| x as f64).collect(),
            g: g.to_vec(),
        }
    }

    /// x(d) = sum_j g_j f_j(xi) h_j(d), the reconstructed normalized mean in
    /// aligned order.
    pub fn mean_row(&self, f_row: &[f32], out: &mut [f64]) {
        sum_terms(&self.g[..self.terms], f_row, &self.h, self.offsets, out);
    }

    /// x at one aligned offset.
    /// (the same operations, in the same order, as [`Terms::mean_row`]).
    pub fn mean_at(&self, f_row: &[f32], aligned: usize) -> f64 {
        let mut x = 0.0f64;
        for j in 0..self.terms {
            let coef = self.g[j] * f_row[j] as f64;
            if coef != 0.0 {
                x += coef * self.h[j * self.offsets + aligned];
            }
        }
        x
    }
}

/// out = sum_j g_j f_j h_j (h term-major, `offsets` values per term),
/// skipping zero coefficients; compiled for wide registers where the CPU
/// has them (element by element the same operations in the same order).
#[multiversion::multiversion(targets("x86_64+avx512f+avx512vl+avx2+fma", "x86_64+avx2+fma"))]
fn sum_terms(g: &[f64], f_row: &[f32], h: &[f64], offsets: usize, out: &mut [f64]) {
    out.fill(0.0);
    for (j, (&gj, &fj)) in g.iter().zip(f_row).enumerate() {
        let coef = gj * fj as f64;
        if coef == 0.0 {
            continue;
        }
        for (o, &hk) in out.iter_mut().zip(&h[j * offsets..(j + 1) * offsets]) {
            *o += coef * hk;
        }
    }
}

/// Scratch for reconstructing rows of one model: the aligned mean and the
/// polynomial basis at every offset.
#[derive(Clone, Debug)]
pub struct RowScratch {
    /// x(a), the reconstructed normalized mean in aligned order.
    pub mean: Vec<f64>,
    phi: Vec<f64>,
    y: Vec<f64>,
}

impl RowScratch {
    pub fn new(offsets: usize, degree: usize) -> Self {
        RowScratch {
            mean: vec![0.0; offsets],
            phi: vec![0.0; (degree + 1) * offsets],
            y: vec![0.0; offsets],
        }
    }
}

/// Writes the raw-order row (`[dy][dx][c]`) reconstructed from the aligned
/// mean in `scratch.mean` (see [`Terms::mean_row`]) and the row's colour
/// coefficients `beta` (C x (P+1)). A zero row decodes as zeros.
///
/// Works offset-parallel (vectorizable): phi_p(x) for every offset by the
/// Chebyshev recurrence, then per channel y = sum_p phi_p (beta_p m) in order
/// p = 0..P starting from 0, rounded to f32 (docs/format.md). Compiled for
/// wide registers where the CPU has them (the same operations per element).
#[multiversion::multiversion(targets("x86_64+avx512f+avx512vl+avx2+fma", "x86_64+avx2+fma"))]
pub fn colour_row(
    aligner: &Aligner,
    align: RowAlign,
    beta: &[f32],
    channels: usize,
    scratch: &mut RowScratch,
    out: &mut [f32],
) {
    if align.is_zero() {
        out.fill(0.0);
        return;
    }
    let k = scratch.mean.len();
    let np = beta.len() / channels;
    let scale = align.max as f64;
    let phi = &mut scratch.phi[..np * k];
    for p in 0..np {
        let (done, rest) = phi.split_at_mut(p * k);
        let cur = &mut rest[..k];
        match p {
            0 => cur.fill(1.0),
            1 => cur
                .iter_mut()
                .zip(&scratch.mean)
                .for_each(|(c, &x)| *c = 2.0 * x - 1.0),
            _ => {
                let (prev2, prev1) = (&done[(p - 2) * k..(p - 1) * k], &done[(p - 1) * k..p * k]);
                for (((c, &x), &a), &b) in cur.iter_mut().zip(&scratch.mean).zip(prev1).zip(prev2) {
                    *c = 2.0 * (2.0 * x - 1.0) * a - b;
                }
            }
        }
    }
    for c in 0..channels {
        let y = &mut scratch.y;
        y.fill(0.0);
        for p in 0..np {
            let coef = beta[c * np + p] as f64 * scale;
            for (yk, &ph) in y.iter_mut().zip(&phi[p * k..(p + 1) * k]) {
                *yk += ph * coef;
            }
        }
        aligner.for_each_run(align.shift, |a, o, len| {
            let dst = out[o * channels..(o + len) * channels].iter_mut().skip(c);
            for (d, &v) in dst.step_by(channels).zip(&y[a..a + len]) {
                *d = v as f32;
            }
        });
    }
}
