//! A sketched start for HALS fits of rank 2 and more (issue 34): the
//! iterations run on a compressed copy of the data held in memory, and
//! the streamed iterations only polish the result.
//!
//! From a start near the mean row, streamed HALS needs many passes to pull
//! its K rows of H apart: rank 4 of the 720 MB benchmark took 90 (42 s).
//! The data's range is caught first (a randomized range finder with one
//! power iteration, Halko, Martinsson and Tropp 2011): per channel,
//! Y = M' Ω (Ω seeded, KD x L), Q = orth(Y), Y = M' (M'^T Q), Q = orth(Y),
//! and B = Q^T M' (L x KD), four passes with L = K + [`OVERSAMPLE`]. HALS
//! then iterates on Q B instead of M' (the compressed HALS of Erichson et
//! al. 2018): W's update needs M' H^T ≈ Q (B H^T), H's needs
//! W^T M' ≈ (W^T Q) B, each O(N·K·L) per iteration instead of a pass over
//! the N x KD data. The iterations extrapolate (Ang and Gillis 2019:
//! each accepted iterate followed by max(0, X + β (X − X_before)), back to
//! the last accepted one where the loss rises; `Extrapolation`), and
//! each channel iterates until three accepted iterations in a row lower its
//! loss by less than [`TOLERANCE_SHARE`] of the fit's tolerance, then the
//! streamed iterations go on from its W and H with the fit's own stopping
//! rule (two on the benchmark, where the result's RMSE is 0.4% under
//! that of 90 streamed iterations from the mean row). Rank 1 converges
//! from the mean row in a few passes already and keeps that start.
//!
//! Everything is seeded and every sum runs in a fixed order (chunks folded
//! in row order; the channels one after another, each iteration's rows in
//! [`SLABS`] fixed slabs added in order), so the file is the same for any
//! thread count. No checkpoint is taken inside the
//! sketch: a stop lands at the first streamed iteration, and a resumed fit
//! starts from that iteration's state.

use faer::linalg::matmul::matmul;
use faer::{Accum, Mat, MatMut, MatRef, Par};
use rayon::prelude::*;

use super::hals::{HalsPass, grams, split_channels, sweep_h, unit_rows};
use super::options::Dims;
use crate::error::Result;
use crate::progress::Progress;
use crate::stream::{Chunk, run_pass};

/// Directions the range finder keeps beyond K.
pub(super) const OVERSAMPLE: usize = 12;

/// Passes the sketch makes over the data.
pub(super) const PASSES: usize = 4;

/// The sketched iterations stop where one lowers a channel's loss by less
/// than this share of the fit's tolerance (they cost no pass, so they go
/// further than the streamed ones would).
pub(super) const TOLERANCE_SHARE: f64 = 0.25;

/// Sketched iterations per channel at most.
pub(super) const MAX_ITERATIONS: usize = 2000;

/// Columns of the sketch for `dims`.
pub(super) fn columns(Dims { n, kd, k, .. }: Dims) -> usize {
    (k + OVERSAMPLE).min(kd).min(n).max(1)
}

/// Bytes the sketch holds at most: Q (N x L per channel, f32), and
/// beside it one channel's orthonormalization (two N x L f64 copies) or,
/// while it iterates, one channel's W and its products (N x K f64 twice,
/// its Q as f64) and the W it hands on (C x N x K f32).
pub(super) fn bytes(dims: Dims) -> u64 {
    let Dims { n, c, k, .. } = dims;
    let l = columns(dims);
    (n * (c * l * 4 + 2 * l * 8 + 2 * k * 8 + c * k * 4)) as u64
}

/// The compressed data: per channel, Q (N x L, orthonormal columns, held
/// as f32: the streamed iterations polish what its rounding costs) and
/// M'^T Q (KD x L, that is B transposed), and ||M'||².
pub(super) struct Sketch {
    l: usize,
    q: Vec<f32>,
    bt: Vec<f64>,
    norm2: Vec<f64>,
}

/// What the sketched iterations leave: W (C x N x K, as the fit's state
/// holds it), and the iterations each channel took.
pub(super) struct Sketched {
    pub w: Vec<f32>,
    pub iterations: Vec<usize>,
}

/// Calls `each` with every channel of one chunk and that channel's M'
/// (rows x KD, row-major), one buffer for all of them.
fn channels(chunk: &Chunk<'_>, pass: &HalsPass<'_>, mut each: impl FnMut(usize, &[f64])) {
    let Dims { kd, c, .. } = pass.dims;
    let rows = chunk.rows();
    let mut all = vec![0.0f64; c * rows * kd];
    split_channels(chunk.data, kd, &pass.s[..c * kd], &mut all);
    for ch in 0..c {
        each(ch, &all[ch * rows * kd..(ch + 1) * rows * kd]);
    }
}

/// What a pass over the data's Gram matrices X_c^T X_c already knows
/// (a target search's floors, `target/floors.rs`), from which a plain NMF
/// fit (s = 1, so M' is the data) starts without its profile pass and with
/// one sketch pass instead of four: per channel the leading
/// eigenvectors V of X_c^T X_c with their singular values, and the data's
/// column sums as the profile pass sums them. The sketch is then
/// Y = M' V, Q = Y Σ^-1 and B = Σ V^T, so that Q B = M' V V^T, the
/// data's projection onto its leading right singular vectors (the range
/// the randomized finder approximates).
#[derive(Clone, Debug)]
pub struct SpectralStart {
    /// Per channel, KD x L row-major, eigenvector j in column j, the
    /// largest eigenvalue's first.
    pub vectors: Vec<Vec<f64>>,
    /// Per channel, the L singular values σ_j = √λ_j.
    pub sigmas: Vec<Vec<f64>>,
    /// The data's column sums (KD x C, as its rows are laid out).
    pub sums: Vec<f64>,
}

impl SpectralStart {
    /// The columns it holds per channel.
    pub fn columns(&self) -> usize {
        self.sigmas.first().map_or(0, Vec::len)
    }
}

impl Sketch {
    /// The sketch of the data `pass` reads (its four passes).
    pub(super) fn build(pass: &HalsPass<'_>, seed: u64, progress: &dyn Progress) -> Result<Self> {
        let dims = pass.dims;
        let Dims { kd, c, .. } = dims;
        let l = columns(dims);
        let mut rng = crate::rng::SplitMix64(seed ^ 0x5ce7_c4ed_0000_0001);
        let omega: Vec<f64> = (0..c * kd * l).map(|_| rng.next_unit() - 0.5).collect();
        progress.stage("HALS: a sketch of the data, pass 1 of 4");
        let (mut y, norm2) = times(pass, &omega, l, progress)?;
        orthonormalize(&mut y, dims, l);
        progress.stage("HALS: a sketch of the data, pass 2 of 4");
        let z = transposed_times(pass, &y, l, progress)?;
        drop(y);
        progress.stage("HALS: a sketch of the data, pass 3 of 4");
        let (mut q, _) = times(pass, &z, l, progress)?;
        orthonormalize(&mut q, dims, l);
        progress.stage("HALS: a sketch of the data, pass 4 of 4");
        let bt = transposed_times(pass, &q, l, progress)?;
        Ok(Sketch { l, q, bt, norm2 })
    }

    /// The sketch of the data `pass` reads from `start` (one pass: Y =
    /// M' V); None where `start` holds fewer columns than the fit's sketch.
    pub(super) fn from_spectrum(
        pass: &HalsPass<'_>,
        start: &SpectralStart,
        progress: &dyn Progress,
    ) -> Result<Option<Self>> {
        let Dims { kd, c, .. } = pass.dims;
        let l = columns(pass.dims);
        if start.columns() < l || start.vectors.len() != c {
            return Ok(None);
        }
        let top = start.columns();
        let mut x = vec![0.0f64; c * kd * l];
        let mut bt = vec![0.0f64; c * kd * l];
        let mut inverse = vec![0.0f64; c * l];
        for ch in 0..c {
            let (v, sigma) = (&start.vectors[ch], &start.sigmas[ch]);
            // a direction the data does not reach (σ at the eigenvalues'
            // rounding) is left out: Q's column and B's row zero
            let floor = sigma[0] * (kd as f64).sqrt() * f64::EPSILON.sqrt();
            for j in 0..l {
                let kept = sigma[j] > floor;
                if kept {
                    inverse[ch * l + j] = 1.0 / sigma[j];
                }
                for d in 0..kd {
                    let at = (ch * kd + d) * l + j;
                    x[at] = v[d * top + j];
                    bt[at] = if kept { v[d * top + j] * sigma[j] } else { 0.0 };
                }
            }
        }
        progress.stage("HALS: a sketch of the data from its spectrum, 1 pass");
        let (mut q, norm2) = times(pass, &x, l, progress)?;
        let n = pass.dims.n;
        for ch in 0..c {
            for row in q[ch * n * l..][..n * l].chunks_exact_mut(l) {
                for (y, inv) in row.iter_mut().zip(&inverse[ch * l..][..l]) {
                    *y = (*y as f64 * inv) as f32;
                }
            }
        }
        Ok(Some(Sketch { l, q, bt, norm2 }))
    }

    /// HALS on the sketch from `h` (updated in place), W starting at zero.
    pub(super) fn iterate(
        &self,
        h: &mut [f64],
        dims: Dims,
        inner: usize,
        tolerance: f64,
    ) -> Sketched {
        let Dims { n, kd, k, c } = dims;
        let l = self.l;
        let mut out = Sketched {
            w: Vec::with_capacity(c * n * k),
            iterations: Vec::with_capacity(c),
        };
        for (ch, hh) in h.chunks_exact_mut(k * kd).enumerate() {
            // this channel's Q as f64, once for all its iterations
            let q = widened(&self.q[ch * n * l..][..n * l]);
            let bt = MatRef::from_row_major_slice(&self.bt[ch * kd * l..][..kd * l], kd, l);
            let one = Dims { c: 1, ..dims };
            let mut w = vec![0.0f64; n * k];
            // each row's b, the same buffer every iteration
            let mut b = vec![0.0f64; n * k];
            let mut hb = vec![0.0f64; k * l];
            let mut wm = vec![0.0f64; k * kd];
            // the last accepted iterate (before extrapolation) and its loss
            let mut kept = (w.clone(), hh.to_vec());
            let mut best: Option<f64> = None;
            let mut step = Extrapolation::new();
            let mut calm = 0;
            // whether this iteration starts from `kept` itself
            let mut plain = true;
            let mut done = 0;
            for it in 1..=MAX_ITERATIONS {
                done = it;
                let g = grams(hh, one);
                // M' H^T ≈ Q (H M'^T Q)^T: H M'^T Q is K x L
                let hm = MatRef::from_row_major_slice(hh, k, kd);
                let hbm = MatMut::from_row_major_slice_mut(&mut hb, k, l);
                matmul(hbm, Accum::Replace, hm, bt, 1.0, Par::Seq);
                let sums = rows_update(&q, &mut w, &mut b, &hb, &g, (k, l), inner);
                // W^T M' ≈ (W^T Q) (M'^T Q)^T
                let wqm = MatRef::from_row_major_slice(&sums.wq, k, l);
                let wmm = MatMut::from_row_major_slice_mut(&mut wm, k, kd);
                matmul(wmm, Accum::Replace, wqm, bt.transpose(), 1.0, Par::Seq);
                sweep_h(hh, &sums.a, &wm, k, inner);
                // the loss of the pair just made, the one kept if accepted:
                // ||M'||² − 2 <W^T M', H> + <W^T W, H H^T>
                let (wmh, wgw) = (
                    inner_product(&wm, hh),
                    inner_product(&grams(hh, one), &sums.a),
                );
                let loss = (self.norm2[ch] - 2.0 * wmh + wgw).max(0.0);
                if best.is_some_and(|b| loss > b) {
                    // back to the last accepted iterate; from it a plain
                    // step lowers the loss but for rounding, so one that
                    // does not ends the run
                    w.copy_from_slice(&kept.0);
                    hh.copy_from_slice(&kept.1);
                    if plain {
                        break;
                    }
                    // the extrapolation overshot: a shorter step from there
                    step.overshot();
                    plain = true;
                    continue;
                }
                for (j, norm) in unit_rows(hh, k).into_iter().enumerate() {
                    if norm > 0.0 {
                        w.iter_mut().skip(j).step_by(k).for_each(|x| *x *= norm);
                    }
                }
                // three accepted iterations in a row under the share (one or
                // two can fall in a slow stretch between extrapolated ones:
                // two stopped a channel of the benchmark at 32 iterations,
                // its loss 0.6% over three's at 65)
                let small = best.is_some_and(|p| p > 0.0 && (p - loss) / p < stop(tolerance));
                calm = if small { calm + 1 } else { 0 };
                let settled = loss == 0.0 || calm >= 3;
                // accepted: kept, and the next iteration starts beyond it
                // (from the first, whose W was zero, it starts there)
                let beta = match best {
                    Some(_) => step.accepted(),
                    None => 0.0,
                };
                best = Some(loss);
                extrapolate(&mut w, &mut kept.0, beta);
                extrapolate(hh, &mut kept.1, beta);
                plain = beta == 0.0;
                if settled {
                    break;
                }
            }
            let (w, h) = kept;
            hh.copy_from_slice(&h);
            out.w.extend(w.iter().map(|&x| x as f32));
            out.iterations.push(done);
        }
        out
    }
}

/// Where the sketched iterations of a fit with `tolerance` stop.
fn stop(tolerance: f64) -> f64 {
    tolerance * TOLERANCE_SHARE
}

/// The step of the extrapolated iterations (Ang and Gillis 2019: HALS
/// with extrapolation): each accepted iterate X is followed by
/// max(0, X + β (X − X_before)) as the next iteration's start; β grows by
/// [`GROW`] with each accepted iteration up to a ceiling, and where an
/// iteration's loss (of the pair it makes) rises the run goes back to the
/// last accepted iterate, the ceiling drops to the β that overshot and β
/// shrinks from it by [`SHRINK`].
struct Extrapolation {
    beta: f64,
    ceiling: f64,
    /// The β of the last step taken (the one an overshoot blames).
    used: f64,
}

/// β's start, its growth per accepted iteration (and the ceiling's), and
/// its shrinking where an iteration overshot.
const START_BETA: f64 = 0.5;
const GROW: f64 = 1.05;
const CEILING_GROW: f64 = 1.01;
const SHRINK: f64 = 1.5;

impl Extrapolation {
    fn new() -> Self {
        Extrapolation {
            beta: START_BETA,
            ceiling: 1.0,
            used: 0.0,
        }
    }

    /// The β for the iterate just accepted, and the next one's.
    fn accepted(&mut self) -> f64 {
        let beta = self.beta;
        self.used = beta;
        self.beta = (self.beta * GROW).min(self.ceiling);
        self.ceiling = (self.ceiling * CEILING_GROW).min(1.0);
        beta
    }

    fn overshot(&mut self) {
        self.ceiling = self.used;
        self.beta = self.used / SHRINK;
    }
}

/// `x` (an accepted iterate) kept in `before`'s place, and `x` moved on to
/// max(0, x + β (x − before)).
fn extrapolate(x: &mut [f64], before: &mut [f64], beta: f64) {
    for (now, was) in x.iter_mut().zip(before.iter_mut()) {
        let next = (*now + beta * (*now - *was)).max(0.0);
        *was = *now;
        *now = next;
    }
}

/// Slabs of rows a sketched iteration is cut into, in parallel: a fixed
/// count, so its sums are the same for any thread count.
const SLABS: usize = 16;

/// One sketched iteration's sums over the rows: W^T W (K x K) and W^T Q
/// (K x L). The loss's terms follow from them: Σ_r w_r^T G w_r is
/// <G, W^T W>, and Σ_r w_r.b_r is <H M'^T Q, W^T Q>.
struct RowSums {
    a: Vec<f64>,
    wq: Vec<f64>,
}

/// Every row's w updated against b_r = Q_r (H M'^T Q)^T (`hb`: K x L;
/// `b`, N x K, holds them) and G, and the sums H's update needs, in one
/// sweep over Q and W (fixed slabs, added in order).
fn rows_update(
    q: &[f64],
    w: &mut [f64],
    b: &mut [f64],
    hb: &[f64],
    g: &[f64],
    (k, l): (usize, usize),
    inner: usize,
) -> RowSums {
    let n = w.len() / k;
    let slab = n.div_ceil(SLABS).max(1);
    let hbm = MatRef::from_row_major_slice(hb, k, l);
    // HALS divides by G's diagonal: its reciprocals, once
    let inv: Vec<f64> = (0..k)
        .map(|j| {
            if g[j * k + j] > 0.0 {
                1.0 / g[j * k + j]
            } else {
                0.0
            }
        })
        .collect();
    let parts: Vec<RowSums> = w
        .par_chunks_mut(slab * k)
        .zip(b.par_chunks_mut(slab * k))
        .zip(q.par_chunks(slab * l))
        .map(|((w, b), q)| {
            let rows = w.len() / k;
            let qm = MatRef::from_row_major_slice(q, rows, l);
            let bm = MatMut::from_row_major_slice_mut(b, rows, k);
            matmul(bm, Accum::Replace, qm, hbm.transpose(), 1.0, Par::Seq);
            super::row_sweeps::sweep_rows(w, b, g, &inv, inner);
            let wm = MatRef::from_row_major_slice(w, rows, k);
            let mut sums = RowSums {
                a: vec![0.0; k * k],
                wq: vec![0.0; k * l],
            };
            let am = MatMut::from_row_major_slice_mut(&mut sums.a, k, k);
            matmul(am, Accum::Replace, wm.transpose(), wm, 1.0, Par::Seq);
            let wqm = MatMut::from_row_major_slice_mut(&mut sums.wq, k, l);
            matmul(wqm, Accum::Replace, wm.transpose(), qm, 1.0, Par::Seq);
            sums
        })
        .collect();
    let mut total = RowSums {
        a: vec![0.0; k * k],
        wq: vec![0.0; k * l],
    };
    for p in parts {
        total.a.iter_mut().zip(&p.a).for_each(|(x, y)| *x += y);
        total.wq.iter_mut().zip(&p.wq).for_each(|(x, y)| *x += y);
    }
    total
}

/// <x, y>, the sum of their products.
fn inner_product(x: &[f64], y: &[f64]) -> f64 {
    x.iter().zip(y).map(|(a, b)| a * b).sum()
}

/// M' X per channel (X: C x KD x L, row-major per channel) as C x N x L,
/// and ||M'||² per channel: one pass.
fn times(
    pass: &HalsPass<'_>,
    x: &[f64],
    l: usize,
    progress: &dyn Progress,
) -> Result<(Vec<f32>, Vec<f64>)> {
    let Dims { n, kd, c, .. } = pass.dims;
    let mut y = vec![0.0f32; c * n * l];
    let mut norm2 = vec![0.0f64; c];
    run_pass(
        pass.source,
        pass.plan,
        progress,
        |chunk| {
            let rows = chunk.rows();
            let mut out = vec![0.0f64; c * rows * l];
            let mut sq = vec![0.0f64; c];
            channels(chunk, pass, |ch, m| {
                sq[ch] = crate::kernels::sum_sq(m);
                let mm = MatRef::from_row_major_slice(m, rows, kd);
                let xm = MatRef::from_row_major_slice(&x[ch * kd * l..][..kd * l], kd, l);
                let o = MatMut::from_row_major_slice_mut(
                    &mut out[ch * rows * l..][..rows * l],
                    rows,
                    l,
                );
                matmul(o, Accum::Replace, mm, xm, 1.0, Par::Seq);
            });
            Ok((chunk.first_row, rows, out, sq))
        },
        |(first, rows, out, sq)| {
            for ch in 0..c {
                let to = &mut y[(ch * n + first) * l..][..rows * l];
                for (t, v) in to.iter_mut().zip(&out[ch * rows * l..][..rows * l]) {
                    *t = *v as f32;
                }
                norm2[ch] += sq[ch];
            }
            Ok(())
        },
    )?;
    Ok((y, norm2))
}

/// M'^T Q per channel (Q: C x N x L) as C x KD x L: one pass, the chunks'
/// sums added in row order.
fn transposed_times(
    pass: &HalsPass<'_>,
    q: &[f32],
    l: usize,
    progress: &dyn Progress,
) -> Result<Vec<f64>> {
    let Dims { n, kd, c, .. } = pass.dims;
    let mut total = vec![0.0f64; c * kd * l];
    run_pass(
        pass.source,
        pass.plan,
        progress,
        |chunk| {
            let rows = chunk.rows();
            let mut out = vec![0.0f64; c * kd * l];
            channels(chunk, pass, |ch, m| {
                let mm = MatRef::from_row_major_slice(m, rows, kd);
                let qr = widened(&q[(ch * n + chunk.first_row) * l..][..rows * l]);
                let qm = MatRef::from_row_major_slice(&qr, rows, l);
                let o = MatMut::from_row_major_slice_mut(&mut out[ch * kd * l..][..kd * l], kd, l);
                matmul(o, Accum::Replace, mm.transpose(), qm, 1.0, Par::Seq);
            });
            Ok(out)
        },
        |out| {
            total.iter_mut().zip(&out).for_each(|(t, v)| *t += v);
            Ok(())
        },
    )?;
    Ok(total)
}

/// Replaces each channel's N x L block of `y` by an orthonormal basis of
/// its columns (thin QR in f64, one channel at a time).
fn orthonormalize(y: &mut [f32], Dims { n, .. }: Dims, l: usize) {
    for block in y.chunks_exact_mut(n * l) {
        let m = Mat::<f64>::from_fn(n, l, |i, j| block[i * l + j] as f64);
        let q = m.qr().compute_thin_Q();
        drop(m);
        for i in 0..n {
            for j in 0..l {
                block[i * l + j] = q[(i, j)] as f32;
            }
        }
    }
}

/// Rows of Q as f64, for a product.
fn widened(q: &[f32]) -> Vec<f64> {
    q.iter().map(|&x| x as f64).collect()
}
