//! Floors under a baseline rank's error, from the data's spectrum, so that
//! a search fits no rank that cannot meet its target.
//!
//! A peers or nmf file of rank K decodes each channel c as
//! `scale_c(d) · Σ_k w_c(xi, k) h_c(k, d)`: an N × KD matrix of rank at
//! most K. By Eckart–Young no such matrix is nearer the data's channel X_c
//! (N × KD) than its truncated SVD, so the file's squared error is at
//! least Σ_c Σ_{j>K} σ_j(X_c)², whatever its fit, nonnegativity or
//! quantization. The σ_j² are the eigenvalues of X_cᵀ X_c, summed in one
//! pass (tile by tile, `solve::tiles`: the same bits for any blocks and
//! threads) and decomposed once per channel. The floor is lowered by the
//! eigenvalues' rounding (KD² ε λ_max per channel) and by the decoded
//! values' rounding to f32 (2⁻²³ of the data's norm), so it is a floor.

use faer::{Mat, Side};

use crate::checkpoint::Checkpointer;
use crate::dataset::RowSource;
use crate::error::{Error, Result};
use crate::model::FitStats;
use crate::progress::Progress;
use crate::solve::tiles::{TILE_ROWS, TileBuffer, add_transpose_product};
use crate::stream::{BlockPlan, run_pass};

/// The least error any file of each rank of `ranks` (per channel) can
/// have, as the figures of a file's header (RMSE, PSNR); and the bytes
/// the pass read. One pass over `data`, planned within `mem_budget`,
/// stopped at a chunk's end by a stop request through `stop`.
pub(super) fn floors(
    data: &dyn RowSource,
    ranks: &[usize],
    mem_budget: u64,
    progress: &dyn Progress,
    stop: &Checkpointer,
) -> Result<(Vec<(usize, FitStats)>, u64)> {
    let shape = data.shape();
    let (kd, c) = (shape.offsets(), shape.channels());
    // the Gram matrices, their tiles, and one channel's eigendecomposition
    let resident = (c * kd * kd * 8 + c * TILE_ROWS * kd * 8 + kd * kd * 8 * 3) as u64;
    let plan = BlockPlan::within(
        &shape,
        mem_budget,
        resident,
        "the data's Gram matrices, one per channel",
        (shape.row_len() * 8) as u64,
    )?;
    progress.stage("the data's spectrum (what nmf's ranks can reach)");
    let mut grams = vec![vec![0.0f64; kd * kd]; c];
    let mut tiles: Vec<TileBuffer> = (0..c).map(|_| TileBuffer::new(kd)).collect();
    let (mut sumsq, mut data_max) = (0.0f64, f64::NEG_INFINITY);
    let read = run_pass(
        data,
        &plan,
        progress,
        |chunk| {
            // each channel's rows, as f64, row after row
            let rows = chunk.rows();
            let mut split = vec![0.0f64; c * rows * kd];
            let (mut sq, mut mx) = (0.0f64, f64::NEG_INFINITY);
            for (r, (_, row)) in chunk.iter().enumerate() {
                for (d, px) in row.chunks_exact(c).enumerate() {
                    for (ch, &v) in px.iter().enumerate() {
                        let v = v as f64;
                        split[(ch * rows + r) * kd + d] = v;
                        sq += v * v;
                        mx = mx.max(v);
                    }
                }
            }
            Ok((split, rows, sq, mx))
        },
        |(split, rows, sq, mx)| {
            sumsq += sq;
            data_max = data_max.max(mx);
            for (ch, tile) in tiles.iter_mut().enumerate() {
                let gram = &mut grams[ch];
                tile.push(&split[ch * rows * kd..(ch + 1) * rows * kd], &mut |t| {
                    add_transpose_product(gram, kd, t, t, true)
                });
            }
            stop.interrupted()
        },
    )?;
    for (tile, gram) in tiles.iter_mut().zip(&mut grams) {
        tile.finish(&mut |t| add_transpose_product(gram, kd, t, t, true));
    }
    drop(tiles);
    progress.stage("the data's spectrum: eigenvalues");
    // each channel's eigenvalues, largest first, less their rounding
    let mut spectra = Vec::with_capacity(c);
    for gram in grams {
        let g = Mat::<f64>::from_fn(kd, kd, |i, j| {
            if i >= j {
                gram[j * kd + i]
            } else {
                gram[i * kd + j]
            }
        });
        let mut values = g
            .self_adjoint_eigenvalues(Side::Lower)
            .map_err(|e| Error::Numeric {
                stage: "the data's spectrum",
                detail: format!("{e:?}"),
            })?;
        values.reverse();
        let top = values.first().copied().unwrap_or(0.0).max(0.0);
        spectra.push((values, (kd * kd) as f64 * f64::EPSILON * top));
    }
    let entries = shape.element_count().unwrap_or(1).max(1) as f64;
    let norm = sumsq.sqrt();
    let out = ranks
        .iter()
        .map(|&k| {
            let tail: f64 = spectra
                .iter()
                .map(|(values, slack)| {
                    // smallest first: the small terms are not lost in the sum
                    let sum: f64 = values.iter().skip(k).rev().map(|v| v.max(0.0)).sum();
                    (sum - slack).max(0.0)
                })
                .sum();
            let root = (tail.sqrt() - norm * f32::EPSILON as f64).max(0.0);
            (
                k,
                FitStats::from_sums(root * root, sumsq, data_max, 0.0, entries, 0),
            )
        })
        .collect();
    Ok((out, read))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::pipeline::nmf_fit::{self, Baseline, NmfOptions};
    use crate::synth::{Pattern, Synthetic};
    use std::sync::Arc;
    use std::sync::atomic::AtomicBool;

    /// The floors are the tails of each channel's singular values,
    /// computed here by an SVD of the data itself (not of its Gram
    /// matrix), and lie under the error of real rank-K files.
    #[test]
    fn floors_are_the_spectrum_s_tail_and_under_real_files() {
        let data = Synthetic::new((16, 16), (7, 7), 3, Pattern::Veins(3.0));
        let shape = data.shape();
        let (n, kd, c) = (shape.rows(), shape.offsets(), shape.channels());
        let mut all = vec![0.0f32; n * kd * c];
        data.read_rows(0, &mut all).unwrap();
        let ranks = [1, 2, 4, 8];
        let stop = Checkpointer::disabled(Arc::new(AtomicBool::new(false)));
        let (floors, read) =
            floors(&data, &ranks, 1 << 30, &crate::progress::Quiet, &stop).unwrap();
        assert_eq!(read, (n * kd * c * 4) as u64);
        let mut sigmas = Vec::new();
        for ch in 0..c {
            let x = Mat::<f64>::from_fn(n, kd, |i, d| all[(i * kd + d) * c + ch] as f64);
            sigmas.push(x.singular_values().unwrap());
        }
        let sumsq: f64 = all.iter().map(|&v| (v as f64).powi(2)).sum();
        let entries = all.len() as f64;
        for (k, floor) in &floors {
            let tail: f64 = sigmas
                .iter()
                .flat_map(|s| s[*k..].iter().map(|v| v * v))
                .sum();
            let svd_rmse = (tail / entries).sqrt();
            assert!(
                floor.rmse <= svd_rmse * (1.0 + 1e-9),
                "K = {k}: {} > {svd_rmse}",
                floor.rmse
            );
            // lowered by no more than its rounding allowances
            let slack = (sumsq.sqrt() * 2.0 * f32::EPSILON as f64) / entries.sqrt();
            assert!(floor.rmse >= svd_rmse - slack - 1e-6 * svd_rmse, "K = {k}");
            if *k <= 2 {
                let opts = NmfOptions {
                    method: Baseline::Nmf,
                    rank: *k,
                    ..Default::default()
                };
                let (model, _) = nmf_fit::fit(&data, &opts, &crate::progress::Quiet).unwrap();
                assert!(
                    model.header.fit.rmse >= floor.rmse,
                    "K = {k}: a file under its floor"
                );
            }
        }
        // the floors fall with the rank
        assert!(floors.windows(2).all(|w| w[0].1.rmse >= w[1].1.rmse));
    }
}
