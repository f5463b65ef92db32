//! Stage 2, the projection (one pass): every row's error scattered onto the
//! exit points its window reaches, p_s(xo) = sum_{d, c} v_s(d, c) r, each
//! chunk into a band of its own, the bands added in row order.

use crate::dataset::RowSource;
use crate::error::Result;
use crate::metrics::ErrorSums;
use crate::model::Model;
use crate::model::exit::GROUP;
use crate::progress::Progress;
use crate::stream::{BlockPlan, run_pass};

/// p (N x S): each exit point's projections of the error onto v, summed
/// over every row whose window reaches it; the error sums of `model`
/// itself against `source`; and the sum over rows of each row's squared
/// error squared (how concentrated the error is: see
/// [`super::MIN_SPREAD_ROWS`]).
pub(super) fn project(
    model: &Model,
    source: &dyn RowSource,
    plan: &BlockPlan,
    v: &[f64],
    terms: usize,
    progress: &dyn Progress,
    stop: &dyn Fn() -> Result<()>,
) -> Result<(Vec<f64>, ErrorSums, f64)> {
    let shape = source.shape();
    let (h, w) = (shape.h as usize, shape.w as usize);
    let (kh, kw, c) = (shape.kh as usize, shape.kw as usize, shape.channels());
    let ry = kh / 2;
    let len = shape.row_len();
    let mut p = vec![0.0f64; h * w * terms];
    let mut paper = ErrorSums::default();
    // the sum over rows of each row's squared error, squared
    let mut row_sq = 0.0f64;
    run_pass(
        source,
        plan,
        progress,
        |chunk| {
            let rows = chunk.rows();
            let (first, last) = (chunk.first_row, chunk.first_row + rows - 1);
            // the exit points the chunk's windows reach: light rows
            // top..=bottom, and columns left..=right if the chunk lies in
            // one light row (a chunk is far narrower than a light row)
            let top = (first / w).saturating_sub(ry);
            let bottom = (last / w + (kh - 1 - ry)).min(h - 1);
            let (left, right) = if first / w == last / w {
                let rx = kw / 2;
                (
                    (first % w).saturating_sub(rx),
                    (last % w + kw - 1 - rx).min(w - 1),
                )
            } else {
                (0, w - 1)
            };
            let band_w = right - left + 1;
            let mut band = vec![0.0f64; (bottom - top + 1) * band_w * terms];
            let mut recon = vec![0.0f32; GROUP * len];
            let mut scratch = model.scratch();
            let mut errors = ErrorSums::default();
            let mut squares = 0.0f64;
            let mut start = first;
            while start <= last {
                // up to GROUP rows of one light row
                let end = (start + GROUP).min(last + 1).min((start / w + 1) * w);
                let raw = &chunk.data[(start - first) * len..(end - first) * len];
                let recon = &mut recon[..(end - start) * len];
                for (i, (raw, recon)) in raw
                    .chunks_exact(len)
                    .zip(recon.chunks_exact_mut(len))
                    .enumerate()
                {
                    model.reconstruct_row(start + i, &mut scratch, recon);
                    let (sse, _) = errors.add_row(raw, recon);
                    squares += sse * sse;
                }
                let at = (start / w, start % w, (top, left, band_w));
                scatter_rows(raw, recon, v, terms, (h, w, kh, kw, c), at, &mut band);
                start = end;
            }
            Ok((top, left, band_w, band, errors, squares))
        },
        |(top, left, band_w, band, errors, squares)| {
            stop()?;
            paper.merge(&errors);
            row_sq += squares;
            for (y, band) in band.chunks_exact(band_w * terms).enumerate() {
                let at = ((top + y) * w + left) * terms;
                p[at..at + band.len()]
                    .iter_mut()
                    .zip(band)
                    .for_each(|(a, b)| *a += b);
            }
            Ok(())
        },
    )?;
    Ok((p, paper, row_sq))
}

/// Scatters the errors of consecutive rows (iy, ix..) of one light row
/// (up to [`GROUP`] of them) onto the exit points their windows reach:
/// band(xo)[s] += sum_c v_s(d, c) e(d, c) for each offset d whose exit
/// point xo is on the grid; `band` holds S values per exit point of light
/// rows `top..` and columns `left..left + band_w`. A value receives the
/// rows in order and each row's channels in order, as from a loop over
/// rows; the loop runs window row by window row over all the rows, so the
/// part of v it reads (K·C·S values in all) is read once for them.
/// Compiled for wide registers where the CPU has them (the same
/// operations in the same order).
#[multiversion::multiversion(targets("x86_64+avx512f+avx512vl+avx2+fma", "x86_64+avx2+fma"))]
pub(super) fn scatter_rows(
    raw: &[f32],
    recon: &[f32],
    v: &[f64],
    terms: usize,
    (h, w, kh, kw, c): (usize, usize, usize, usize, usize),
    (iy, ix0, (top, left, band_w)): (usize, usize, (usize, usize, usize)),
    band: &mut [f64],
) {
    let (ry, rx, len) = (kh / 2, kw / 2, kh * kw * c);
    for dy in 0..kh {
        let oy = (iy + dy) as i64 - ry as i64;
        if oy < 0 || oy >= h as i64 {
            continue;
        }
        let cells = (oy as usize - top) * band_w;
        for (i, (raw, recon)) in raw
            .chunks_exact(len)
            .zip(recon.chunks_exact(len))
            .enumerate()
        {
            let ix = ix0 + i;
            for dx in 0..kw {
                let ox = (ix + dx) as i64 - rx as i64;
                if ox < 0 || ox >= w as i64 {
                    continue;
                }
                let at = (cells + ox as usize - left) * terms;
                let dst = &mut band[at..at + terms];
                let d = dy * kw + dx;
                for ch in 0..c {
                    let e = raw[d * c + ch] as f64 - recon[d * c + ch] as f64;
                    if e == 0.0 {
                        continue;
                    }
                    let vs = &v[(d * c + ch) * terms..][..terms];
                    for (o, &b) in dst.iter_mut().zip(vs) {
                        *o += e * b;
                    }
                }
            }
        }
    }
}
