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

/// Scratch for reconstructing rows of one model: the aligned mean, the
/// reconstructed row in aligned order, and the polynomial basis for rows
/// with many channels.
#[derive(Clone, Debug)]
pub struct RowScratch {
    /// x(a), the reconstructed normalized mean in aligned order.
    pub mean: Vec<f64>,
    /// The reconstructed row in aligned order, `[aligned][c]`.
    aligned: Vec<f32>,
    phi: Vec<f64>,
    y: Vec<f64>,
    /// The correction layer's last block decoded.
    pub(crate) corr: super::correction::BlockCache,
}

impl RowScratch {
    pub fn new(offsets: usize, degree: usize) -> Self {
        RowScratch {
            mean: vec![0.0; offsets],
            aligned: Vec::new(),
            phi: vec![0.0; (degree + 1) * offsets],
            y: vec![0.0; offsets],
            corr: Default::default(),
        }
    }
}

/// Offsets reconstructed together, in registers.
const LANES: usize = 8;

/// Writes the raw-order row (`[dy][dx][c]`) reconstructed from the aligned
/// mean in `scratch.mean` (see [`Terms::mean_row`]) and the row's colour
/// coefficients `beta` (C x (P+1)). A zero row decodes as zeros.
///
/// Per offset and channel, phi_p(x) by the Chebyshev recurrence and
/// y = sum_p phi_p (beta_p m), summed in order p = 0..P starting from 0,
/// rounded to f32 (docs/format.md). For up to four channels this runs
/// through the row once, `LANES` offsets at a time with the recurrence
/// and every channel's sum in registers, writes the row in aligned order
/// and copies it to raw order run by run; more channels take the basis
/// through memory. Both are the same operations on every element, compiled
/// for wide registers where the CPU has them.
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
    scratch.aligned.resize(k * channels, 0.0);
    match channels {
        1 => colour_lanes::<1>(&scratch.mean, beta, np, scale, &mut scratch.aligned),
        2 => colour_lanes::<2>(&scratch.mean, beta, np, scale, &mut scratch.aligned),
        3 => colour_lanes::<3>(&scratch.mean, beta, np, scale, &mut scratch.aligned),
        4 => colour_lanes::<4>(&scratch.mean, beta, np, scale, &mut scratch.aligned),
        _ => colour_through_memory(channels, np, scale, beta, scratch),
    }
    let c = channels;
    aligner.for_each_run(align.shift, |a, o, len| {
        out[o * c..(o + len) * c].copy_from_slice(&scratch.aligned[a * c..(a + len) * c]);
    });
}

/// [`colour_row`]'s sums for `C` channels into `aligned` (`[aligned][c]`).
#[inline(always)]
fn colour_lanes<const C: usize>(
    mean: &[f64],
    beta: &[f32],
    np: usize,
    scale: f64,
    aligned: &mut [f32],
) {
    let coef = |c: usize, p: usize| beta[c * np + p] as f64 * scale;
    for (start, dst) in (0..mean.len())
        .step_by(LANES)
        .zip(aligned.chunks_mut(LANES * C))
    {
        let n = (mean.len() - start).min(LANES);
        let mut x = [0.0f64; LANES];
        x[..n].copy_from_slice(&mean[start..start + n]);
        let mut acc = [[0.0f64; LANES]; C];
        let (mut prev2, mut prev1) = ([0.0f64; LANES], [0.0f64; LANES]);
        for p in 0..np {
            let mut phi = [0.0f64; LANES];
            for i in 0..LANES {
                phi[i] = match p {
                    0 => 1.0,
                    1 => 2.0 * x[i] - 1.0,
                    _ => 2.0 * (2.0 * x[i] - 1.0) * prev1[i] - prev2[i],
                };
            }
            for (c, acc_c) in acc.iter_mut().enumerate() {
                let b = coef(c, p);
                for i in 0..LANES {
                    acc_c[i] += phi[i] * b;
                }
            }
            prev2 = prev1;
            prev1 = phi;
        }
        for (i, d) in dst.chunks_exact_mut(C).enumerate() {
            for c in 0..C {
                d[c] = acc[c][i] as f32;
            }
        }
    }
}

/// [`colour_row`]'s sums for any number of channels: the basis phi_p at
/// every offset first, then one sum per channel.
#[inline(always)]
fn colour_through_memory(
    channels: usize,
    np: usize,
    scale: f64,
    beta: &[f32],
    scratch: &mut RowScratch,
) {
    let k = scratch.mean.len();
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
        for (d, &v) in scratch.aligned[c..]
            .iter_mut()
            .step_by(channels)
            .zip(y.iter())
        {
            *d = v as f32;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dataset::Shape;
    use crate::preprocess::ShiftMode;
    use crate::rng::unit;

    /// The register path gives the bits of the through-memory path, for
    /// every channel count it serves, degrees 0..7 and a kernel whose
    /// offsets are not a whole number of lanes.
    #[test]
    fn lanes_equal_the_basis_through_memory() {
        let mut i = 0u64;
        let mut next = || {
            i += 1;
            unit(i)
        };
        for channels in 1..=4 {
            let shape = Shape {
                h: 4,
                w: 4,
                kh: 7,
                kw: 5,
                c: channels as u64,
            };
            let aligner = Aligner::new(&shape, ShiftMode::TwoD);
            let k = 35;
            for degree in 0..8 {
                let np = degree + 1;
                let mut scratch = RowScratch::new(k, degree);
                scratch
                    .mean
                    .iter_mut()
                    .for_each(|m| *m = next() * 1.2 - 0.1);
                let beta: Vec<f32> = (0..channels * np)
                    .map(|_| (next() * 4.0 - 2.0) as f32)
                    .collect();
                let align = RowAlign {
                    max: 3.5,
                    shift: [2, 3],
                };
                let mut fast = vec![0.0f32; k * channels];
                colour_row(&aligner, align, &beta, channels, &mut scratch, &mut fast);
                let mut reference = scratch.clone();
                reference.aligned.fill(f32::NAN);
                colour_through_memory(channels, np, 3.5, &beta, &mut reference);
                let mut slow = vec![0.0f32; k * channels];
                aligner.for_each_run(align.shift, |a, o, len| {
                    slow[o * channels..(o + len) * channels]
                        .copy_from_slice(&reference.aligned[a * channels..(a + len) * channels]);
                });
                let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
                assert_eq!(bits(&fast), bits(&slow), "C = {channels}, P = {degree}");
            }
        }
    }
}
