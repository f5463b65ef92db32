//! Choosing quantization steps from an error budget.
//!
//! Every code's rounding adds about step²/12 times its *weight* (the
//! squared error one unit of it causes, summed over the values it
//! touches) to the squared error. Spending bits where they buy the most
//! error gives every code the same share D (reverse water-filling), so the
//! steps follow from one number: step = sqrt(12 D / weight), with weights
//!
//! - f (a term coefficient, in Rd units): C, the channels it drives (each
//!   at a colour slope near 1; h's rows have unit norm);
//! - beta (in Rd units): K, the offsets each coefficient multiplies
//!   (|phi_p| ≤ 1, near 1 where most of a window is dim);
//! - h_j: C times the energy of term j's coefficients over all rows.
//!
//! D is then found by measuring: the fitting pass's own row code runs on
//! an evenly spaced sample of rows, unquantized and quantized, and D is
//! scaled until the sample's added error is 3/4 of the budget (added error
//! grows about linearly with D). The full pass measures the real addition
//! and, if the sample misjudged it, repeats with finer steps.

use rayon::prelude::*;

use super::fit_rows::{FLOOR, FitChunk, FitPass};
use super::steps::{PRECISION, Quantizer, Steps};
use crate::dataset::RowSource;
use crate::error::Result;
use crate::metrics::ErrorSums;
use crate::metrics::added_fraction;
use crate::solve::Factors;

/// The part of the budget the sample aims at (the rest is margin for the
/// sample's misjudging the whole).
pub(super) const AIM: f64 = 0.75;

/// Steps tried on the sample at most (added error is about linear in D,
/// so two or three usually land in the aimed band).
const MAX_TRIES: usize = 6;

/// The most rows the sample holds.
const MAX_SAMPLE: usize = 4096;

/// Rows spread over the light grid, read again for each fit (a few
/// thousand rows at most: re-reading costs less than holding them, and
/// keeps the memory a fit needs to a few pieces of rows).
struct Sample<'s> {
    source: &'s dyn RowSource,
    rows: Vec<usize>,
    /// Pieces fitted at once.
    parallel: usize,
}

/// Rows per piece of the sample.
const PIECE: usize = 64;

/// `count` of the rows 0..n, sorted: row i·s mod n for a stride s near
/// n/φ that shares no factor with n (so the rows differ, and fall in every
/// column; a stride of n/count would see only a few columns of a grid).
pub(super) fn spread_rows(n: usize, count: usize) -> Vec<usize> {
    let mut rows = spread_order(n, count);
    rows.sort_unstable();
    rows
}

/// The first `count` of 0..n in the order i·s mod n, s the first stride
/// from n/φ that shares no factor with n: distinct, and every prefix
/// spread over the range.
pub(crate) fn spread_order(n: usize, count: usize) -> Vec<usize> {
    let gcd = |mut a: usize, mut b: usize| {
        while b != 0 {
            (a, b) = (b, a % b);
        }
        a
    };
    let mut stride = ((n as f64 * 0.618_033_988_749_895) as usize).max(1);
    while gcd(stride, n) != 1 {
        stride += 1;
    }
    (0..count.min(n)).map(|i| i * stride % n).collect()
}

impl<'s> Sample<'s> {
    /// `count` rows of `source` ([`spread_rows`]). At most `memory` bytes
    /// of pieces are fitted at once.
    fn new(source: &'s dyn RowSource, count: usize, memory: u64) -> Self {
        let shape = source.shape();
        let rows = spread_rows(shape.rows(), count);
        let piece_bytes = (PIECE * (shape.row_len() * 4 + shape.offsets() * 24 + 64)) as u64;
        let parallel =
            ((memory / piece_bytes.max(1)) as usize).clamp(1, rayon::current_num_threads());
        Sample {
            source,
            rows,
            parallel,
        }
    }

    /// Reads and aligns one piece's rows, and fits them with `pass`.
    fn fit_piece(&self, pass: &FitPass<'_>, piece: usize) -> Result<FitChunk> {
        let rows = &self.rows[piece * PIECE..((piece + 1) * PIECE).min(self.rows.len())];
        Ok(pass.fit_read(self.source, rows)?.1)
    }

    /// The fit of every sample row by `pass`, piece by piece, `parallel`
    /// pieces at a time, in order (so the sums depend on neither the
    /// threads nor the memory).
    fn fit(&self, pass: &FitPass<'_>) -> Result<Vec<FitChunk>> {
        let pieces: Vec<usize> = (0..self.rows.len().div_ceil(PIECE)).collect();
        let mut out = Vec::with_capacity(pieces.len());
        for group in pieces.chunks(self.parallel) {
            let fitted: Result<Vec<FitChunk>> =
                group.par_iter().map(|&p| self.fit_piece(pass, p)).collect();
            out.extend(fitted?);
        }
        Ok(out)
    }
}

/// The largest share D that h's steps may take (below the one every code
/// takes) so that rounding h, which every row shares, costs each row at
/// most a quarter of the budget of its own error. In units of a row's
/// maximum, rounding term j's K values by steps s_j moves the row's mean
/// x by about Σ_j (g_j f_j)² s_j² / 12 (squared, at each offset), and its
/// colours by that times their squared slope in x: K · S_r · Σ_j
/// (g_j f_j)² s_j² / 12 in all, S_r the row's mean square slope summed
/// over channels (about C for smooth colours, far more for the cancelling
/// high-degree fits of rows whose mean takes few values). h's steps are
/// sqrt(12 D / w_j), w_j = C · energy_j, so row r allows D ≤ budget/4 ·
/// e_r / (K · S_r / C · Σ_j (g_j f_j)² / energy_j), e_r its error (with
/// its f32 floor). The cap is the 1st percentile of the sample's rows (one
/// freak row does not price every file; the rows it leaves out are still
/// held to their bound by finer steps of their own where f and beta can
/// make up for it). Dim rows are why it exists: h's steps follow the
/// energy of the bright rows, while the relative error h's rounding causes
/// is the same in every row.
fn h_cap(
    rows: &[(f64, f64, Vec<f64>)],
    energy: &[f64],
    scale_up: f64,
    k_per_c: f64,
    budget: f64,
) -> f64 {
    let mut caps: Vec<f64> = rows
        .iter()
        .filter_map(|(error, slope, coefficients)| {
            let cost: f64 = coefficients
                .iter()
                .zip(energy)
                .filter(|(_, e)| **e > 0.0)
                .map(|(a, e)| a / (e * scale_up))
                .sum::<f64>()
                * k_per_c
                * slope;
            (cost > 0.0).then(|| budget / 4.0 * error / cost)
        })
        .collect();
    if caps.is_empty() {
        return f64::INFINITY;
    }
    caps.sort_by(f64::total_cmp);
    caps[caps.len() / 100]
}

fn merged(chunks: &[FitChunk], which: impl Fn(&FitChunk) -> &ErrorSums) -> ErrorSums {
    let mut e = ErrorSums::default();
    for c in chunks {
        e.merge(which(c));
    }
    e
}

/// The steps for a fitting pass with `pass`'s terms over `source`, chosen
/// on a sample of rows so that quantizing adds about [`AIM`] of `budget`
/// to the mean squared error. `memory` bounds the sample's bytes.
pub(super) fn choose(
    pass: &FitPass<'_>,
    source: &dyn RowSource,
    factors: &Factors,
    budget: f64,
    memory: u64,
) -> Result<Steps> {
    let shape = source.shape();
    let (n, k, c, t) = (
        shape.rows(),
        shape.offsets(),
        shape.channels(),
        factors.terms,
    );
    let np = pass.degree + 1;
    let count = (n / 64).clamp(256, MAX_SAMPLE).min(n);
    let sample = Sample::new(source, count, memory);

    // unquantized: the error to compare with, and the codes' magnitudes
    let plain = sample.fit(&FitPass {
        per_row: true,
        keep_recon: false,
        exit: None,
        ..*pass
    })?;
    let errors0 = merged(&plain, |c| &c.errors);
    let sse0 = errors0.sse;
    let (mut f_max, mut beta_max) = (0.0f64, 0.0f64);
    let mut energy = vec![0.0f64; t];
    let mut index = 0;
    // per sample row: its unquantized error and its terms' coefficients,
    // both in units of its maximum (for the cap on h's steps below)
    let mut rows_seen: Vec<(f64, f64, Vec<f64>)> = Vec::with_capacity(count);
    let mut relative: Vec<f64> = Vec::with_capacity(count);
    for chunk in &plain {
        for (r, a) in chunk.align.iter().enumerate() {
            let row = sample.rows[index];
            index += 1;
            if a.is_zero() {
                continue;
            }
            let f_row = match pass.stored {
                Some(f) => &f[row * t..(row + 1) * t],
                None => &chunk.f[r * t..(r + 1) * t],
            };
            let m2 = (a.max as f64).powi(2);
            let (sse, sumsq) = chunk.row_errors[r];
            if sumsq > 0.0 {
                relative.push(sse / sumsq);
            }
            let coefficients = f_row
                .iter()
                .zip(&factors.g)
                .map(|(&f, g)| (g * f as f64).powi(2))
                .collect();
            rows_seen.push((
                (sse + FLOOR * sumsq) / m2,
                chunk.row_slopes[r],
                coefficients,
            ));
            for (j, &f) in f_row.iter().enumerate() {
                let v = factors.g[j] * f as f64 * a.max as f64;
                f_max = f_max.max(v.abs());
                energy[j] += v * v;
            }
            for &b in &chunk.beta[r * c * np..(r + 1) * c * np] {
                beta_max = beta_max.max((b as f64 * a.max as f64).abs());
            }
        }
    }
    let floor = |max: f64| (max * PRECISION).max(f64::MIN_POSITIVE);
    let h_floor: Vec<f64> = (0..t)
        .map(|j| {
            floor(
                factors.h[j * k..(j + 1) * k]
                    .iter()
                    .fold(0.0, |m, v| m.max(v.abs())),
            )
        })
        .collect();
    let (f_floor, beta_floor) = (floor(f_max), floor(beta_max));
    let scale_up = n as f64 / count as f64;
    relative.sort_by(f64::total_cmp);
    let row_relative_floor = relative.get(relative.len() / 2).map_or(0.0, |m| m / 16.0);
    let h_cap = h_cap(&rows_seen, &energy, scale_up, k as f64 / c as f64, budget);
    let steps_for = |d: f64| {
        let step = |weight: f64, floor: f64| {
            if weight > 0.0 {
                (12.0 * d / weight).sqrt().max(floor)
            } else {
                floor.max(1.0)
            }
        };
        let mut s = Steps {
            f: step(c as f64, f_floor),
            beta: step(k as f64, beta_floor),
            h: (0..t)
                .map(|j| {
                    let weight = c as f64 * energy[j] * scale_up;
                    if weight > 0.0 {
                        (12.0 * d.min(h_cap) / weight).sqrt().max(h_floor[j])
                    } else {
                        h_floor[j].max(1.0)
                    }
                })
                .collect(),
            f_floor,
            beta_floor,
            h_floor: h_floor.clone(),
            precision_limited: false,
            sample_rows: count,
            row_relative_floor,
            row_slack: super::steps::ROW_SLACK,
        };
        s.precision_limited = s.at_floors();
        s
    };
    let coefficients = count as f64 * (t + c * np) as f64;
    let target = AIM * budget;
    let mut d = target * sse0 / coefficients;
    if !(d > 0.0 && d.is_finite()) {
        // an exact model: no error to add a fraction of
        return Ok(steps_for(0.0));
    }
    let mut best: Option<(f64, Steps)> = None;
    let mut finest: Option<Steps> = None;
    for _ in 0..MAX_TRIES {
        let steps = steps_for(d);
        let quantizer = Quantizer::new(steps.clone(), factors);
        let quantized = sample.fit(&FitPass {
            quant: Some(&quantizer),
            ..*pass
        })?;
        let added = added_fraction(&merged(&quantized, |c| &c.errors), &errors0);
        if added <= target && best.as_ref().is_none_or(|(bd, _)| d > *bd) {
            best = Some((d, steps.clone()));
        }
        if finest.as_ref().is_none_or(|f| steps.f < f.f) {
            finest = Some(steps.clone());
        }
        if steps.precision_limited || (added <= target && added >= 0.8 * target) {
            break;
        }
        let ratio = if added > 0.0 { target / added } else { 8.0 };
        d *= ratio.clamp(0.125, 8.0);
    }
    Ok(best.map(|(_, s)| s).or(finest).expect("at least one try"))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_spread_order_visits_every_index_once() {
        for n in [1, 2, 16, 17, 64, 343] {
            let mut o = spread_order(n, n);
            assert_eq!(o[0], 0);
            if n > 4 {
                // its first few blocks are spread, not the first few
                assert!(o[1] > n / 4, "{n}: {o:?}");
            }
            o.sort_unstable();
            assert_eq!(o, (0..n).collect::<Vec<_>>());
        }
    }

    #[test]
    fn spread_rows_are_the_order_sorted() {
        let mut order = spread_order(100, 30);
        order.sort_unstable();
        assert_eq!(spread_rows(100, 30), order);
    }
}
