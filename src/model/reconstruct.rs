//! Reconstruction of one row from the factored model. One function serves the
//! fitting stage (to measure its own error), `eval`, `decode`, the library's
//! evaluation and albedo, so they all compute exactly the same numbers.

use crate::fit::poly;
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
        out.fill(0.0);
        for j in 0..self.terms {
            let coef = self.g[j] * f_row[j] as f64;
            if coef == 0.0 {
                continue;
            }
            for (o, &hk) in out
                .iter_mut()
                .zip(&self.h[j * self.offsets..(j + 1) * self.offsets])
            {
                *o += coef * hk;
            }
        }
    }

    /// x at one aligned offset.
    pub fn mean_at(&self, f_row: &[f32], aligned: usize) -> f64 {
        (0..self.terms)
            .map(|j| self.g[j] * f_row[j] as f64 * self.h[j * self.offsets + aligned])
            .sum()
    }
}

/// Writes the raw-order row (`[dy][dx][c]`) reconstructed from the aligned
/// mean `mean` (see [`Terms::mean_row`]) and the row's colour coefficients
/// `beta` (C x (P+1)). A zero row decodes as zeros.
pub fn colour_row(
    aligner: &Aligner,
    align: RowAlign,
    mean: &[f64],
    beta: &[f32],
    channels: usize,
    out: &mut [f32],
) {
    if align.is_zero() {
        out.fill(0.0);
        return;
    }
    let np = beta.len() / channels;
    let scale = align.max as f64;
    // scale folded into the coefficients once per row
    let coef: Vec<f64> = beta.iter().map(|&b| b as f64 * scale).collect();
    let mut phi = vec![0.0f64; np];
    aligner.for_each_pair(align.shift, |k, o| {
        poly::basis(mean[k], &mut phi);
        for (c, cf) in coef.chunks_exact(np).enumerate() {
            out[o * channels + c] = phi.iter().zip(cf).map(|(p, b)| p * b).sum::<f64>() as f32;
        }
    });
}
