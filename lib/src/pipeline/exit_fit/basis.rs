//! Stage 1, the basis (no pass): the error vectors of a sample of exit
//! points (every one when they fit, else square patches spread over the
//! grid, the same whatever the memory budget), and v, their S leading
//! right singular vectors by seeded randomized subspace iteration.

use faer::linalg::matmul::matmul;
use faer::{Accum, Mat, MatMut, MatRef, Par};
use rayon::prelude::*;

use crate::dataset::{RowSource, Shape};
use crate::error::{Error, Result};
use crate::model::Model;

/// Reconstructs the block of consecutive rows `first..` of one light row
/// (their data the second argument) into the third; called from several
/// threads at once (one patch each).
pub(super) type Reconstruct<'a> = dyn Fn(usize, &[f32], &mut [f32]) -> Result<()> + Sync + 'a;

/// Side of a square patch of exit points in a sample.
pub(super) const PATCH: usize = 32;

/// Exit points a basis is chosen from at most: eight patches (their rows
/// and margins, about 22 000 rows of a 21 x 21 window, are read twice).
pub(super) const MAX_SAMPLE: usize = 8 * PATCH * PATCH;

/// Subspace iterations of the randomized SVD.
pub(super) const ITERATIONS: usize = 4;

/// Extra directions the randomized SVD carries beyond S.
pub(super) const OVERSAMPLE: usize = 8;

/// Error vectors of exit points: a row of K·C values per point,
/// r(xo)[d, c] (0 where the entry xo − d is off the grid).
pub(super) struct Sample {
    pub vectors: Mat<f64>,
}

impl Sample {
    /// The exit points whose error vectors choose the basis, as patches
    /// (y0, x0, height, width): those whose whole window of entry points
    /// lies on the grid (a vector near the border is cut off, so it would
    /// skew the basis; its point still gets its least-squares u later):
    /// all of them if they are at most [`MAX_SAMPLE`], else square patches
    /// spread over that interior by a golden-ratio stride. A grid with no
    /// such interior uses every point. The same for any memory budget, so
    /// that the file is.
    pub(super) fn patches(shape: &Shape) -> Vec<(usize, usize, usize, usize)> {
        let (h, w) = (shape.h as usize, shape.w as usize);
        let (kh, kw) = (shape.kh as usize, shape.kw as usize);
        // exit rows oy whose entries oy - dy + ry are on the grid for every dy
        let interior = |n: usize, k: usize| {
            let (lo, hi) = (k - 1 - k / 2, n.saturating_sub(k / 2));
            if lo < hi { (lo, hi) } else { (0, n) }
        };
        let ((y_lo, y_hi), (x_lo, x_hi)) = (interior(h, kh), interior(w, kw));
        let (ih, iw) = (y_hi - y_lo, x_hi - x_lo);
        let fits = MAX_SAMPLE;
        if ih * iw <= fits {
            vec![(y_lo, x_lo, ih, iw)]
        } else {
            let (ph, pw) = (PATCH.min(ih), PATCH.min(iw));
            let count = (fits / (ph * pw)).max(1);
            let (ny, nx) = (ih - ph + 1, iw - pw + 1);
            let origins = ny * nx;
            let stride = ((origins as f64 * 0.618_033_988_749_895) as usize).max(1);
            let mut seen = std::collections::BTreeSet::new();
            (0..count.min(origins))
                .map(|i| i * stride % origins)
                .filter(|o| seen.insert(*o))
                .map(|o| (y_lo + o / nx, x_lo + o % nx, ph, pw))
                .collect()
        }
    }

    /// The error vectors of the points of `patches`: `model`'s.
    pub(super) fn of(
        model: &Model,
        source: &dyn RowSource,
        patches: &[(usize, usize, usize, usize)],
    ) -> Result<Self> {
        let len = source.shape().row_len();
        Self::from_rows(source, patches, &|first, _raw, recon| {
            let mut scratch = model.scratch();
            for (i, row) in recon.chunks_exact_mut(len).enumerate() {
                model.reconstruct_row(first + i, &mut scratch, row);
            }
            Ok(())
        })
    }

    /// The error vectors of the points of `patches`, each block of rows
    /// (consecutive rows `first..` of one light row, their data `raw`)
    /// reconstructed into `recon` by `reconstruct`. The patches are read
    /// and reconstructed in parallel, each into its own rows of the
    /// sample (the same values for any thread count).
    pub(super) fn from_rows(
        source: &dyn RowSource,
        patches: &[(usize, usize, usize, usize)],
        reconstruct: &Reconstruct<'_>,
    ) -> Result<Self> {
        let shape = source.shape();
        let kc = shape.offsets() * shape.channels();
        let points: usize = patches.iter().map(|p| p.2 * p.3).sum();
        let mut vectors = Mat::<f64>::zeros(points, kc);
        let mut views = Vec::with_capacity(patches.len());
        let mut rest = vectors.as_mut();
        for p in patches {
            let (view, below) = rest.split_at_row_mut(p.2 * p.3);
            views.push(view);
            rest = below;
        }
        views
            .into_par_iter()
            .zip(patches.par_iter())
            .map(|(view, &patch)| patch_vectors(source, patch, view, reconstruct))
            .collect::<Result<Vec<()>>>()?;
        Ok(Sample { vectors })
    }
}

/// The error vectors of the exit points (y0.., x0..) of a ph x pw patch,
/// into the rows of `out` (row-major over the patch), reading the rows
/// around it a light row at a time and reconstructing them with
/// `reconstruct` (see [`Sample::from_rows`]).
pub(super) fn patch_vectors(
    source: &dyn RowSource,
    (y0, x0, ph, pw): (usize, usize, usize, usize),
    mut out: MatMut<'_, f64>,
    reconstruct: &Reconstruct<'_>,
) -> Result<()> {
    let shape = source.shape();
    let (h, w) = (shape.h as usize, shape.w as usize);
    let (kh, kw, c) = (shape.kh as usize, shape.kw as usize, shape.channels());
    let (ry, rx) = (kh / 2, kw / 2);
    let len = shape.row_len();
    // entry rows iy in ey0..ey1, ix in ex0..ex1 reach the patch
    let (ey0, ey1) = (y0.saturating_sub(kh - 1 - ry), (y0 + ph + ry).min(h));
    let (ex0, ex1) = (x0.saturating_sub(kw - 1 - rx), (x0 + pw + rx).min(w));
    let mut raw = vec![0.0f32; (ex1 - ex0) * len];
    let mut recon = vec![0.0f32; (ex1 - ex0) * len];
    for iy in ey0..ey1 {
        source.read_rows(iy * w + ex0, &mut raw)?;
        reconstruct(iy * w + ex0, &raw, &mut recon)?;
        for ix in ex0..ex1 {
            let row = &raw[(ix - ex0) * len..(ix - ex0 + 1) * len];
            let recon = &recon[(ix - ex0) * len..(ix - ex0 + 1) * len];
            for dy in 0..kh {
                let oy = (iy + dy) as i64 - ry as i64;
                if oy < y0 as i64 || oy >= (y0 + ph) as i64 {
                    continue;
                }
                for dx in 0..kw {
                    let ox = (ix + dx) as i64 - rx as i64;
                    if ox < x0 as i64 || ox >= (x0 + pw) as i64 {
                        continue;
                    }
                    let point = (oy as usize - y0) * pw + (ox as usize - x0);
                    let d = dy * kw + dx;
                    for ch in 0..c {
                        let e = row[d * c + ch] as f64 - recon[d * c + ch] as f64;
                        out[(point, d * c + ch)] = e;
                    }
                }
            }
        }
    }
    Ok(())
}

/// The S leading right singular vectors of the points x kc matrix `a`,
/// as kc x S (row-major: offset-channel i's S values at i·S), by
/// randomized subspace iteration from a seeded start.
pub(super) fn basis(a: &Mat<f64>, terms: usize) -> Result<Vec<f64>> {
    let (points, kc) = (a.nrows(), a.ncols());
    let width = (terms + OVERSAMPLE).min(kc).min(points.max(1));
    let mut rng = crate::rng::SplitMix64(0x5eed_e417);
    let start = Mat::<f64>::from_fn(kc, width, |_, _| rng.next_unit() - 0.5);
    let orth = |m: Mat<f64>| m.qr().compute_thin_Q();
    let mut z = orth(start);
    for _ in 0..ITERATIONS {
        let y = orth(times(a, z.as_ref()));
        z = orth(times_transposed(a, y.as_ref()));
    }
    // the subspace's singular directions: SVD of A Z (points x width)
    let small = times(a, z.as_ref());
    let svd = small.thin_svd().map_err(|e| Error::Numeric {
        stage: "exit terms",
        detail: format!("{e:?}"),
    })?;
    let directions = &z * svd.V();
    let s = terms.min(directions.ncols());
    let mut v = vec![0.0f64; kc * terms];
    for i in 0..kc {
        for t in 0..s {
            v[i * terms + t] = directions[(i, t)];
        }
    }
    Ok(v)
}

/// Slabs a product over the sample is cut into, computed in parallel: a
/// fixed count, so the sums (and the file) are the same for any number of
/// threads.
const SLABS: usize = 8;

/// `a` (points x kc) times `b` (kc x w).
pub(super) fn times(a: &Mat<f64>, b: MatRef<'_, f64>) -> Mat<f64> {
    by_slabs(a.as_ref(), b)
}

/// `a`^T (kc x points) times `y` (points x w): each output value's sum
/// over the points is one slab's, in order.
fn times_transposed(a: &Mat<f64>, y: MatRef<'_, f64>) -> Mat<f64> {
    by_slabs(a.as_ref().transpose(), y)
}

/// `m` times `b`, by [`SLABS`] fixed slabs of `m`'s rows in parallel.
fn by_slabs(m: MatRef<'_, f64>, b: MatRef<'_, f64>) -> Mat<f64> {
    let (n, w) = (m.nrows(), b.ncols());
    let slab = n.div_ceil(SLABS).max(1);
    let parts: Vec<Mat<f64>> = (0..SLABS)
        .into_par_iter()
        .map(|s| {
            let (start, end) = ((s * slab).min(n), ((s + 1) * slab).min(n));
            let mut out = Mat::<f64>::zeros(end - start, w);
            let rows = m.subrows(start, end - start);
            matmul(out.as_mut(), Accum::Replace, rows, b, 1.0, Par::Seq);
            out
        })
        .collect();
    Mat::from_fn(n, w, |i, j| parts[i / slab][(i % slab, j)])
}
