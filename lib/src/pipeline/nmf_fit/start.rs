//! The profile pass and the start of a HALS fit: the scale s(d) of every
//! channel and offset (the parent module's docs) and H's first rows.

use super::options::{Dims, NmfOptions};
use crate::dataset::RowSource;
use crate::error::Result;
use crate::progress::Progress;
use crate::stream::{BlockPlan, run_pass};

/// Radial bins of the profile: ring r holds the offsets whose distance from
/// the light rounds to r pixels.
pub(super) fn ring_of(dy: usize, dx: usize, kh: usize, kw: usize) -> usize {
    let (y, x) = (dy as f64 - (kh / 2) as f64, dx as f64 - (kw / 2) as f64);
    (y * y + x * x).sqrt().round() as usize
}

/// A seeded uniform number in [0, 1) for (seed, i): the i-th output of the
/// splitmix64 stream from `seed` (the 0-th being its output function of
/// `seed` itself).
fn uniform(seed: u64, i: u64) -> f64 {
    use crate::rng::{GOLDEN, finalize, to_unit};
    to_unit(finalize(seed.wrapping_add(i.wrapping_mul(GOLDEN))))
}

/// The profile pass and the start: the scale s(d) of every channel and
/// offset (module docs) and H's first rows, each the mean row of M' times a
/// seeded factor in [0.5, 1.5) (W starts at zero: the first sweep solves
/// from there).
pub(super) fn start_point(
    source: &dyn RowSource,
    plan: &BlockPlan,
    progress: &dyn Progress,
    opts: &NmfOptions,
    dims: Dims,
    window: (usize, usize),
    exponent: f64,
) -> Result<(Vec<f64>, Vec<f64>)> {
    progress.stage(&format!("{}: profile", opts.method.name()));
    let Dims { kd, c, .. } = dims;
    let mut sums = vec![0.0f64; kd * c];
    run_pass(
        source,
        plan,
        progress,
        |chunk| Ok(column_sums(chunk)),
        |s| {
            add_sums(&mut sums, &s);
            Ok(())
        },
    )?;
    Ok(start_from_sums(sums, opts, dims, window, exponent))
}

/// A chunk's column sums (KD x C, as its rows are laid out), row after
/// row: with [`add_sums`] in chunk order, the sums [`start_from_sums`]
/// takes, the same bits for any blocks and threads.
pub(crate) fn column_sums(chunk: &crate::stream::Chunk<'_>) -> Vec<f64> {
    let mut s = vec![0.0f64; chunk.row_len];
    for (_, row) in chunk.iter() {
        for (a, v) in s.iter_mut().zip(row) {
            *a += *v as f64;
        }
    }
    s
}

/// Adds a chunk's [`column_sums`] to the total.
pub(crate) fn add_sums(total: &mut [f64], chunk: &[f64]) {
    total.iter_mut().zip(chunk).for_each(|(a, b)| *a += b);
}

/// [`start_point`] from the data's column sums (the profile pass's).
pub(super) fn start_from_sums(
    sums: Vec<f64>,
    opts: &NmfOptions,
    Dims { n, kd, c, k }: Dims,
    (kh, kw): (usize, usize),
    exponent: f64,
) -> (Vec<f64>, Vec<f64>) {
    let mut mean = sums;
    mean.iter_mut().for_each(|m| *m /= n.max(1) as f64);
    // the profile: ring averages of the mean, floored to stay positive
    let rings = ring_of(0, 0, kh, kw) + 1;
    let mut profile = vec![0.0f64; c * kd];
    for ch in 0..c {
        let (mut sum, mut count) = (vec![0.0f64; rings], vec![0usize; rings]);
        for dy in 0..kh {
            for dx in 0..kw {
                let r = ring_of(dy, dx, kh, kw);
                sum[r] += mean[(dy * kw + dx) * c + ch];
                count[r] += 1;
            }
        }
        let ring: Vec<f64> = sum
            .iter()
            .zip(&count)
            .map(|(s, &n)| s / n.max(1) as f64)
            .collect();
        let top = ring.iter().cloned().fold(0.0, f64::max);
        let floor = if top > 0.0 { top * 1e-6 } else { 1.0 };
        for dy in 0..kh {
            for dx in 0..kw {
                profile[ch * kd + dy * kw + dx] = ring[ring_of(dy, dx, kh, kw)].max(floor);
            }
        }
    }
    // s(d) = p(d)^(a/2 - 1); exactly 1 for nmf
    let s: Vec<f64> = profile
        .iter()
        .map(|&p| {
            if exponent == 2.0 {
                1.0
            } else {
                p.powf(exponent / 2.0 - 1.0)
            }
        })
        .collect();
    let mut h = vec![0.0f64; c * k * kd];
    for ch in 0..c {
        for j in 0..k {
            for d in 0..kd {
                let i = ((ch * k + j) * kd + d) as u64;
                h[(ch * k + j) * kd + d] =
                    (mean[d * c + ch] * s[ch * kd + d]).max(0.0) * (0.5 + uniform(opts.seed, i));
            }
        }
    }
    (s, h)
}
