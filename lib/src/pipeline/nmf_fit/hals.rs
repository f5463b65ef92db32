//! One HALS iteration: a pass that updates every row's w against the
//! current H (accumulating W^T W and W^T M' for H), then H's update.

use faer::{Accum, MatMut, MatRef, Par};

use super::options::Dims;
use crate::dataset::RowSource;
use crate::error::Result;
use crate::metrics::ErrorSums;
use crate::progress::Progress;
use crate::stream::{BlockPlan, Chunk, run_pass};

/// What one chunk contributes to an iteration, per channel (a measuring
/// pass's: W's rows and the errors, its loss and H's sums left zero).
struct ChunkSums {
    first_row: usize,
    /// rows x K per channel (channel-major), the updated coefficients.
    w: Vec<f32>,
    /// W^T W (K x K) and W^T M' (K x KD) per channel.
    a: Vec<f64>,
    b: Vec<f64>,
    loss: f64,
    errors: ErrorSums,
    /// Quantizing: w's codes, laid out as `w`.
    codes: Vec<i32>,
}

/// A pass's totals: W's new rows and the sums of every chunk (a
/// measuring pass's loss, `a` and `b` zero: no H follows it).
pub(super) struct PassSums {
    pub w: Vec<f32>,
    pub a: Vec<f64>,
    pub b: Vec<f64>,
    pub loss: f64,
    pub errors: ErrorSums,
    /// Quantizing: w's codes (C x N x K), w holding the values they stand
    /// for.
    pub codes: Vec<i32>,
}

/// The stored (f32) model whose exact error a final pass measures.
#[derive(Clone, Copy)]
pub(super) struct Stored<'a> {
    pub h: &'a [f32],
    pub scale: &'a [f32],
    /// Quantizing: the step of w's codes per channel and term (C x K);
    /// each row's w is rounded to them before its error is measured.
    pub w_steps: Option<&'a [f64]>,
}

/// A pass over the data with H fixed.
pub(super) struct HalsPass<'a> {
    pub source: &'a dyn RowSource,
    pub plan: &'a BlockPlan,
    /// s(d) per channel and offset.
    pub s: &'a [f64],
    pub dims: Dims,
    /// HALS sweeps per row (doubled in the final pass).
    pub inner: usize,
}

impl HalsPass<'_> {
    /// Rows' w against `h`, starting from `w_prev`; without `measure`,
    /// the loss and the sums for H's update; with it, the exact error of
    /// the stored model instead (no H update follows a measuring pass).
    pub fn run(
        &self,
        h: &[f64],
        w_prev: &[f32],
        measure: Option<Stored<'_>>,
        progress: &dyn Progress,
    ) -> Result<PassSums> {
        let mut sums = self.run_models(&[(h, measure)], w_prev, progress)?;
        Ok(sums.pop().expect("one model, one result"))
    }

    /// [`run`](Self::run) for several models (H, and what to measure) in
    /// one pass over the data: each model's sums as that run makes them.
    pub fn run_models(
        &self,
        models: &[(&[f64], Option<Stored<'_>>)],
        w_prev: &[f32],
        progress: &dyn Progress,
    ) -> Result<Vec<PassSums>> {
        let Dims { n, kd, c, k } = self.dims;
        let grams: Vec<Vec<f64>> = models.iter().map(|(h, _)| grams(h, self.dims)).collect();
        // folded as chunks arrive: W's new rows, the sums for H, the loss
        let mut outs: Vec<PassSums> = models
            .iter()
            .map(|(_, measure)| PassSums {
                w: vec![0.0f32; c * n * k],
                a: vec![0.0f64; c * k * k],
                b: vec![0.0f64; c * k * kd],
                loss: 0.0,
                errors: ErrorSums::default(),
                codes: match measure.and_then(|m| m.w_steps) {
                    Some(_) => vec![0; c * n * k],
                    None => Vec::new(),
                },
            })
            .collect();
        run_pass(
            self.source,
            self.plan,
            progress,
            |chunk| {
                models
                    .iter()
                    .zip(&grams)
                    .map(|((h, measure), gram)| self.chunk(chunk, h, gram, w_prev, *measure))
                    .collect::<Result<Vec<ChunkSums>>>()
            },
            |all| {
                for (out, sums) in outs.iter_mut().zip(all) {
                    let rows = sums.w.len() / (c * k);
                    for ch in 0..c {
                        out.w[(ch * n + sums.first_row) * k..][..rows * k]
                            .copy_from_slice(&sums.w[ch * rows * k..][..rows * k]);
                        if !sums.codes.is_empty() {
                            out.codes[(ch * n + sums.first_row) * k..][..rows * k]
                                .copy_from_slice(&sums.codes[ch * rows * k..][..rows * k]);
                        }
                    }
                    out.a.iter_mut().zip(&sums.a).for_each(|(x, y)| *x += y);
                    out.b.iter_mut().zip(&sums.b).for_each(|(x, y)| *x += y);
                    out.loss += sums.loss;
                    out.errors.merge(&sums.errors);
                }
                Ok(())
            },
        )?;
        Ok(outs)
    }

    /// One chunk's rows, channel by channel: M' = raw x s, b = H m per row,
    /// w updated; then, but in a measuring pass, its loss and W^T W and
    /// W^T M' of the chunk; in a measuring pass the stored model's error.
    fn chunk(
        &self,
        chunk: &Chunk<'_>,
        h: &[f64],
        gram: &[f64],
        w_prev: &[f32],
        measure: Option<Stored<'_>>,
    ) -> Result<ChunkSums> {
        let Dims { n, kd, c, k } = self.dims;
        let s = self.s;
        let rows = chunk.data.len() / (kd * c);
        let mut sums = ChunkSums {
            first_row: chunk.first_row,
            w: vec![0.0; c * rows * k],
            a: vec![0.0; c * k * k],
            b: vec![0.0; c * k * kd],
            loss: 0.0,
            errors: ErrorSums::default(),
            codes: Vec::new(),
        };
        let mut all = vec![0.0f64; c * rows * kd];
        split_channels(chunk.data, kd, &s[..c * kd], &mut all);
        let mut bm = vec![0.0f64; rows * k];
        let mut wc = vec![0.0f64; rows * k];
        let sweeps = if measure.is_some() {
            2 * self.inner
        } else {
            self.inner
        };
        for ch in 0..c {
            let m = &all[ch * rows * kd..(ch + 1) * rows * kd];
            let hm = MatRef::from_row_major_slice(&h[ch * k * kd..][..k * kd], k, kd);
            let mm = MatRef::from_row_major_slice(m, rows, kd);
            faer::linalg::matmul::matmul(
                MatMut::from_row_major_slice_mut(&mut bm, rows, k),
                Accum::Replace,
                mm,
                hm.transpose(),
                1.0,
                Par::Seq,
            );
            let g = &gram[ch * k * k..][..k * k];
            for r in 0..rows {
                let row = chunk.first_row + r;
                let wr = &mut wc[r * k..(r + 1) * k];
                for (x, p) in wr.iter_mut().zip(&w_prev[(ch * n + row) * k..][..k]) {
                    *x = *p as f64;
                }
                let b = &bm[r * k..(r + 1) * k];
                update_w(wr, b, g, sweeps);
                for (dst, x) in sums.w[(ch * rows + r) * k..][..k].iter_mut().zip(wr.iter()) {
                    *dst = *x as f32;
                }
                if measure.is_none() {
                    sums.loss += row_loss(&m[r * kd..(r + 1) * kd], wr, b, g);
                }
            }
            // a measuring pass (the last, or a quantizing attempt) updates
            // no H: its loss and H's sums are not made (`a`, `b` stay zero)
            if measure.is_some() {
                continue;
            }
            let wm = MatRef::from_row_major_slice(&wc, rows, k);
            faer::linalg::matmul::matmul(
                MatMut::from_row_major_slice_mut(&mut sums.a[ch * k * k..][..k * k], k, k),
                Accum::Replace,
                wm.transpose(),
                wm,
                1.0,
                Par::Seq,
            );
            faer::linalg::matmul::matmul(
                MatMut::from_row_major_slice_mut(&mut sums.b[ch * k * kd..][..k * kd], k, kd),
                Accum::Replace,
                wm.transpose(),
                mm,
                1.0,
                Par::Seq,
            );
        }
        if let Some(steps) = measure.and_then(|m| m.w_steps) {
            sums.codes = vec![0; sums.w.len()];
            for (i, (code, w)) in sums.codes.iter_mut().zip(sums.w.iter_mut()).enumerate() {
                // w is (channel, row, term) in this chunk
                let step = steps[(i / (rows * k)) * k + i % k];
                *code = crate::quant::dequant::code(*w as f64, step);
                *w = crate::quant::dequant::h_value(*code, step);
            }
        }
        if let Some(stored) = measure {
            let mut acc = vec![0.0f64; kd];
            let mut recon = vec![0.0f32; kd * c];
            for (r, raw) in chunk.data.chunks_exact(kd * c).enumerate() {
                crate::model::nmf::reconstruct(
                    |ch| &sums.w[(ch * rows + r) * k..][..k],
                    stored.h,
                    stored.scale,
                    (k, kd, c),
                    &mut acc,
                    &mut recon,
                );
                sums.errors.add_row(raw, &recon);
            }
        }
        Ok(sums)
    }
}

/// Every channel of rows laid out `[d][c]` (`data`, C = `s.len() / KD`
/// channels of `kd` offsets), each scaled by its own `s` (C x KD): M' of
/// channel ch into `m`'s block ch (C blocks of rows x KD, row-major), in
/// one sweep over the rows. (For 1 to 4 channels indexed through
/// fixed-size pixels, so the loop has no bounds checks: with them, and a
/// sweep per channel, it was most of a HALS pass's own time.)
pub(super) fn split_channels(data: &[f32], kd: usize, s: &[f64], m: &mut [f64]) {
    match s.len() / kd.max(1) {
        1 => pixels::<1>(data, kd, s, m),
        2 => pixels::<2>(data, kd, s, m),
        3 => pixels::<3>(data, kd, s, m),
        4 => pixels::<4>(data, kd, s, m),
        c => {
            let rows = m.len() / (c * kd).max(1);
            for (r, row) in data[..rows * kd * c].chunks_exact(kd * c).enumerate() {
                for (d, px) in row.chunks_exact(c).enumerate() {
                    for (ch, &v) in px.iter().enumerate() {
                        m[(ch * rows + r) * kd + d] = v as f64 * s[ch * kd + d];
                    }
                }
            }
        }
    }
}

/// [`split_channels`] for `C` channels.
fn pixels<const C: usize>(data: &[f32], kd: usize, s: &[f64], m: &mut [f64]) {
    let rows = m.len() / (C * kd).max(1);
    assert!(
        data.len() >= rows * kd * C && s.len() == C * kd,
        "rows of {C} channels"
    );
    let blocks: [&mut [f64]; C] = {
        let mut rest = &mut m[..rows * kd * C];
        std::array::from_fn(|_| {
            let (block, tail) = std::mem::take(&mut rest).split_at_mut(rows * kd);
            rest = tail;
            block
        })
    };
    let scales: [&[f64]; C] = std::array::from_fn(|ch| &s[ch * kd..(ch + 1) * kd]);
    for (r, row) in data[..rows * kd * C].chunks_exact(kd * C).enumerate() {
        let (px, _) = row.as_chunks::<C>();
        for ch in 0..C {
            let out = &mut blocks[ch][r * kd..(r + 1) * kd];
            for ((x, p), &sd) in out.iter_mut().zip(px).zip(scales[ch]) {
                *x = p[ch] as f64 * sd;
            }
        }
    }
}

/// G = H H^T per channel.
pub(super) fn grams(h: &[f64], Dims { kd, c, k, .. }: Dims) -> Vec<f64> {
    let mut gram = vec![0.0f64; c * k * k];
    for ch in 0..c {
        let hm = MatRef::from_row_major_slice(&h[ch * k * kd..][..k * kd], k, kd);
        let g = MatMut::from_row_major_slice_mut(&mut gram[ch * k * k..][..k * k], k, k);
        faer::linalg::matmul::matmul(g, Accum::Replace, hm, hm.transpose(), 1.0, Par::Seq);
    }
    gram
}

/// The loss of (w, H) on one row m: ||m||^2 - 2 w.b + w^T G w.
fn row_loss(m: &[f64], w: &[f64], b: &[f64], g: &[f64]) -> f64 {
    let k = w.len();
    // (four fixed lanes: a plain sum of KD squares was a third of a
    // HALS pass's own time)
    let mm2 = crate::kernels::sum_sq(m);
    let wb: f64 = w.iter().zip(b).map(|(x, y)| x * y).sum();
    let wgw: f64 = (0..k)
        .map(|i| w[i] * (0..k).map(|j| g[i * k + j] * w[j]).sum::<f64>())
        .sum();
    mm2 - 2.0 * wb + wgw
}

/// HALS sweeps for one row's coefficients w (K) given b = H m and G = H H^T.
pub(super) fn update_w(w: &mut [f64], b: &[f64], g: &[f64], sweeps: usize) {
    let k = w.len();
    for _ in 0..sweeps {
        for j in 0..k {
            let gjj = g[j * k + j];
            if gjj <= 0.0 {
                w[j] = 0.0;
                continue;
            }
            let gw: f64 = (0..k).map(|l| g[j * k + l] * w[l]).sum();
            w[j] = (w[j] + (b[j] - gw) / gjj).max(0.0);
        }
    }
}

/// H's update from a pass's W^T W (`a`) and W^T M' (`b`): `inner` HALS
/// sweeps on each channel, then unit rows, W absorbing each row's norm.
pub(super) fn update_h(
    h: &mut [f64],
    w: &mut [f32],
    a: &[f64],
    b: &[f64],
    dims: Dims,
    inner: usize,
) {
    let Dims { n, kd, c, k } = dims;
    for ch in 0..c {
        let hh = &mut h[ch * k * kd..][..k * kd];
        sweep_h(
            hh,
            &a[ch * k * k..][..k * k],
            &b[ch * k * kd..][..k * kd],
            k,
            inner,
        );
        for (j, norm) in unit_rows(hh, k).into_iter().enumerate() {
            if norm > 0.0 {
                for row in 0..n {
                    let x = &mut w[(ch * n + row) * k + j];
                    *x = (*x as f64 * norm) as f32;
                }
            }
        }
    }
}

/// `inner` HALS sweeps over one channel's H (K x KD) given W^T W (`aa`)
/// and W^T M' (`bb`).
pub(super) fn sweep_h(hh: &mut [f64], aa: &[f64], bb: &[f64], k: usize, inner: usize) {
    let kd = hh.len() / k;
    for _ in 0..inner {
        for j in 0..k {
            let ajj = aa[j * k + j];
            if ajj <= 0.0 {
                continue;
            }
            for d in 0..kd {
                let ah: f64 = (0..k).map(|l| aa[j * k + l] * hh[l * kd + d]).sum();
                hh[j * kd + d] = (hh[j * kd + d] + (bb[j * kd + d] - ah) / ajj).max(0.0);
            }
        }
    }
}

/// Scales one channel's H rows to unit norm; returns the norms (0 for a
/// row left at zero), which W's columns absorb.
pub(super) fn unit_rows(hh: &mut [f64], k: usize) -> Vec<f64> {
    let kd = hh.len() / k;
    (0..k)
        .map(|j| {
            let row = &mut hh[j * kd..(j + 1) * kd];
            let norm = row.iter().map(|x| x * x).sum::<f64>().sqrt();
            if norm > 0.0 {
                row.iter_mut().for_each(|x| *x /= norm);
            }
            norm
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn channels_split_as_one_at_a_time() {
        let (rows, kd) = (5, 7);
        for c in 1..=5 {
            let data: Vec<f32> = (0..rows * kd * c).map(|i| i as f32 * 0.5 - 3.0).collect();
            let s: Vec<f64> = (0..c * kd).map(|i| 1.0 + i as f64 * 0.25).collect();
            let mut m = vec![f64::NAN; c * rows * kd];
            split_channels(&data, kd, &s, &mut m);
            for ch in 0..c {
                for r in 0..rows {
                    for d in 0..kd {
                        let want = data[(r * kd + d) * c + ch] as f64 * s[ch * kd + d];
                        let got = m[(ch * rows + r) * kd + d];
                        assert_eq!(got.to_bits(), want.to_bits(), "C {c}: ({ch}, {r}, {d})");
                    }
                }
            }
        }
    }
}
