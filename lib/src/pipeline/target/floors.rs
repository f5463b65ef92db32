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
use crate::pipeline::nmf_fit::{SpectralStart, add_sums, column_sums};
use crate::progress::Progress;
use crate::solve::tiles::{TILE_ROWS, TileBuffer, add_transpose_product};
use crate::stream::{BlockPlan, run_pass};

/// What the floors' pass found: the least error any file of each rank
/// asked for (per channel) can have, as the figures of a file's header
/// (RMSE, PSNR); the bytes the pass read; and, where asked for, the Gram
/// matrices and column sums a plain NMF fit can start from
/// ([`Floors::start`]).
pub(super) struct Floors {
    pub floors: Vec<(usize, FitStats)>,
    pub read: u64,
    kept: Option<Kept>,
}

/// The [`Floors`] of `ranks`, keeping what a [`SpectralStart`] is made
/// from where `keep` asks. One pass over `data`, planned within
/// `mem_budget`, stopped at a chunk's end by a stop request through
/// `stop`.
pub(super) fn floors(
    data: &dyn RowSource,
    ranks: &[usize],
    keep: bool,
    mem_budget: u64,
    progress: &dyn Progress,
    stop: &Checkpointer,
) -> Result<Floors> {
    let shape = data.shape();
    let (kd, c) = (shape.offsets(), shape.channels());
    // the Gram matrices, their tiles, and one channel's eigendecomposition
    // (with its vectors, for a start)
    let resident = (c * kd * kd * 8 + c * TILE_ROWS * kd * 8 + kd * kd * 8 * 4) as u64;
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
    let mut sums = vec![0.0f64; kd * c];
    let read = run_pass(
        data,
        &plan,
        progress,
        |chunk| {
            let column = column_sums(chunk);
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
            Ok((split, rows, sq, mx, column))
        },
        |(split, rows, sq, mx, column)| {
            add_sums(&mut sums, &column);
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
    for gram in &grams {
        let mut values = symmetric(gram, kd)
            .self_adjoint_eigenvalues(Side::Lower)
            .map_err(numeric)?;
        values.reverse();
        let top = values.first().copied().unwrap_or(0.0).max(0.0);
        spectra.push((values, (kd * kd) as f64 * f64::EPSILON * top));
    }
    let kept = keep.then_some(Kept { grams, sums, kd });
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
    Ok(Floors {
        floors: out,
        read,
        kept,
    })
}

/// Products with a Gram matrix that make a [`SpectralStart`]'s basis
/// (subspace iteration: G^4 of a seeded start; the range finder of
/// `nmf_fit`'s sketch makes, in its passes, G of one).
const START_POWERS: usize = 4;

/// The seed of a [`SpectralStart`]'s subspace iteration.
const START_SEED: u64 = 0x5ce7_5bec_0000_0001;

/// What [`Floors::start`] is made from.
pub(super) struct Kept {
    grams: Vec<Vec<f64>>,
    sums: Vec<f64>,
    kd: usize,
}

impl Floors {
    /// The [`SpectralStart`] of `columns` eigenvectors per channel, from
    /// the Gram matrices a pass asked to keep them kept (None if it did
    /// not); they are dropped.
    pub(super) fn start(&mut self, columns: usize) -> Result<Option<SpectralStart>> {
        let Some(Kept { grams, sums, kd }) = self.kept.take() else {
            return Ok(None);
        };
        let l = columns.min(kd);
        let (mut vectors, mut sigmas) = (Vec::new(), Vec::new());
        let mut rng = crate::rng::SplitMix64(START_SEED);
        for gram in grams {
            let g = symmetric(&gram, kd);
            drop(gram);
            // subspace iteration on G from a seeded start, then the
            // Rayleigh-Ritz pairs of the subspace (an L x L problem)
            let mut v = Mat::<f64>::from_fn(kd, l, |_, _| rng.next_unit() - 0.5);
            for _ in 0..START_POWERS {
                v = (&g * &v).qr().compute_thin_Q();
            }
            let gv = &g * &v;
            let small = v.transpose() * &gv;
            let eig = small.self_adjoint_eigen(Side::Lower).map_err(numeric)?;
            let (theta, s) = (eig.S().column_vector(), eig.U());
            let ritz = &v * s;
            // ascending: the j-th largest is l - 1 - j
            let ritz = ritz.as_ref();
            vectors.push(
                (0..kd)
                    .flat_map(|d| (0..l).map(move |j| ritz[(d, l - 1 - j)]))
                    .collect(),
            );
            sigmas.push((0..l).map(|j| theta[l - 1 - j].max(0.0).sqrt()).collect());
        }
        Ok(Some(SpectralStart {
            vectors,
            sigmas,
            sums,
        }))
    }
}

/// A Gram matrix's lower triangle (column-major, as the tiles sum it) as
/// the whole symmetric matrix.
fn symmetric(gram: &[f64], kd: usize) -> Mat<f64> {
    Mat::<f64>::from_fn(kd, kd, |i, j| {
        if i >= j {
            gram[j * kd + i]
        } else {
            gram[i * kd + j]
        }
    })
}

fn numeric(e: impl std::fmt::Debug) -> Error {
    Error::Numeric {
        stage: "the data's spectrum",
        detail: format!("{e:?}"),
    }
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
        let Floors { floors, read, .. } = floors(
            &data,
            &ranks,
            false,
            1 << 30,
            &crate::progress::Quiet,
            &stop,
        )
        .unwrap();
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

    /// A plain NMF fit started from the floors' Gram matrices: its basis
    /// is orthonormal with the data's leading singular values (an SVD of
    /// the data here), its sums the data's; the fit saves the profile pass
    /// and three of the sketch's four, ends within 0.5% of the RMSE of the
    /// fit from the randomized range finder (both measured from decoded
    /// rows: the two starts can settle in neighbouring local minima, 0.22%
    /// apart at K = 4 here since the sketched iterations extrapolate), and
    /// writes the same bytes for any thread count.
    #[test]
    fn a_spectral_start_fits_as_well_in_four_passes_fewer() {
        use crate::model::Representation;
        let data = Synthetic::new((40, 40), (9, 9), 3, Pattern::Veins(5.0));
        let shape = data.shape();
        let (n, kd, c) = (shape.rows(), shape.offsets(), shape.channels());
        let mut all = vec![0.0f32; n * kd * c];
        data.read_rows(0, &mut all).unwrap();
        let stop = Checkpointer::disabled(Arc::new(AtomicBool::new(false)));
        let quiet = &crate::progress::Quiet;
        let mut found = floors(&data, &[2, 4], true, 1 << 30, quiet, &stop).unwrap();
        let l = nmf_fit::sketch_columns(n, kd, 4);
        let start = found.start(l).unwrap().expect("kept");
        assert!(
            found.start(l).unwrap().is_none(),
            "the Gram matrices are dropped"
        );
        for ch in 0..c {
            let x = Mat::<f64>::from_fn(n, kd, |i, d| all[(i * kd + d) * c + ch] as f64);
            let exact = x.singular_values().unwrap();
            let (v, sigma) = (&start.vectors[ch], &start.sigmas[ch]);
            for a in 0..l {
                for b in 0..l {
                    let dot: f64 = (0..kd).map(|d| v[d * l + a] * v[d * l + b]).sum();
                    let want = if a == b { 1.0 } else { 0.0 };
                    assert!((dot - want).abs() < 1e-9, "channel {ch}: v{a}.v{b} = {dot}");
                }
            }
            for j in 0..4 {
                assert!(
                    (sigma[j] - exact[j]).abs() <= 1e-6 * exact[0],
                    "channel {ch}: σ{j} {} against {}",
                    sigma[j],
                    exact[j]
                );
            }
        }
        for (i, sum) in start.sums.iter().enumerate() {
            let want: f64 = all.chunks_exact(kd * c).map(|r| r[i] as f64).sum();
            assert!((sum - want).abs() <= 1e-9 * want.abs().max(1.0));
        }
        let decoded_rmse = |m: &crate::model::NmfModel| -> f64 {
            let mut row = vec![0.0f32; kd * c];
            let mut acc = vec![0.0f64; kd];
            let mut sse = 0.0f64;
            for r in 0..n {
                m.reconstruct_row(r, &mut acc, &mut row);
                sse += all[r * kd * c..][..kd * c]
                    .iter()
                    .zip(&row)
                    .map(|(a, b)| (*a as f64 - *b as f64).powi(2))
                    .sum::<f64>();
            }
            (sse / all.len() as f64).sqrt()
        };
        let bytes = |m: &crate::model::NmfModel| {
            let mut out = Vec::new();
            m.write_to(&mut out).unwrap();
            out
        };
        for rank in [2, 4] {
            let opts = NmfOptions {
                method: Baseline::Nmf,
                rank,
                quantize: Some(0.02),
                ..Default::default()
            };
            let fit = |spectral: Option<&SpectralStart>| {
                let stop = Checkpointer::disabled(Arc::new(AtomicBool::new(false)));
                nmf_fit::fit_resumable_from(
                    &data,
                    &opts,
                    quiet,
                    &stop,
                    None,
                    spectral.map(nmf_fit::Start::Spectral),
                )
                .unwrap()
            };
            let (a, sa) = fit(Some(&start));
            let (b, sb) = fit(None);
            let (ra, rb) = (decoded_rmse(&a), decoded_rmse(&b));
            assert!(ra <= rb * 1.005, "K = {rank}: {ra:e} against {rb:e}");
            assert!((ra - a.header.fit.rmse).abs() <= 1e-6 * ra, "K = {rank}");
            assert_eq!(
                sb.passes - sb.iterations,
                sa.passes - sa.iterations + 4,
                "K = {rank}: {sa:?} against {sb:?}"
            );
            let reference = bytes(&a);
            for threads in [1, 3] {
                let pool = rayon::ThreadPoolBuilder::new()
                    .num_threads(threads)
                    .build()
                    .unwrap();
                let (m, _) = pool.install(|| fit(Some(&start)));
                assert_eq!(bytes(&m), reference, "K = {rank}, {threads} threads");
            }
        }
    }
}
