//! Fitting exit terms ([`crate::model::exit`]) to a finished Tucker model:
//! the factorization of its remaining error seen from the exit point.
//!
//! 1. **Basis** (no pass): the error vectors r(xo)[d, c] = Rd − model at
//!    entry xo − d, of every exit point whose window lies on the grid when
//!    they fit a quarter of the memory budget, else of square patches of
//!    them spread over the grid (each patch reads the rows around it). v = their S leading right
//!    singular vectors, by randomized subspace iteration (seeded: the same
//!    data gives the same bits).
//! 2. **Projection** (one pass): every row's error is scattered onto the
//!    exit points its window reaches, p_s(xo) = sum_{d, c} v_s(d, c) r.
//!    Chunks scatter into bands of their own, added in row order.
//! 3. **Solve** (no pass): u(xo) = G(xo)^-1 p(xo), with G the Gram matrix
//!    of v over the offsets whose entry point is on the grid (all of them
//!    away from the border): the least-squares u of each exit point.
//! 4. **Measure** (one pass): the model with its exit terms, against the
//!    data, as `eval` measures it: the header's `fit`.
//!
//! Two passes more than the paper's model; the model is kept only if the
//! exit terms lower its error.

use std::time::Instant;

use faer::Mat;

use super::evaluate;
use crate::dataset::{RowSource, Shape};
use crate::error::{Error, Result};
use crate::metrics::ErrorSums;
use crate::model::{Model, Parts};
use crate::progress::Progress;
use crate::stream::{BlockPlan, run_pass};

/// Side of a square patch of exit points in a sample.
const PATCH: usize = 32;

/// Exit points a basis is chosen from at most: eight patches (their rows
/// and margins, about 22 000 rows of a 21 x 21 window, are read twice).
const MAX_SAMPLE: usize = 8 * PATCH * PATCH;

/// Subspace iterations of the randomized SVD.
const ITERATIONS: usize = 4;

/// Extra directions the randomized SVD carries beyond S.
const OVERSAMPLE: usize = 8;

/// What the exit stage did.
#[derive(Clone, Debug, Default)]
pub struct ExitStats {
    /// Exit points whose error vectors chose the basis.
    pub sample_points: usize,
    pub passes: usize,
    pub bytes_read: u64,
    pub seconds: f64,
    /// Whether the exit terms were kept (they lowered the error).
    pub kept: bool,
}

/// `model` with `terms` exit terms fitted to `source` (the data it was
/// fitted to), measured; or `model` itself if they do not lower its error.
pub fn fit(
    model: Model,
    source: &dyn RowSource,
    terms: usize,
    mem_budget: u64,
    progress: &dyn Progress,
) -> Result<(Model, ExitStats)> {
    let start = Instant::now();
    let shape = source.shape();
    let (n, kc) = (shape.rows(), shape.offsets() * shape.channels());
    let terms = terms.min(kc);
    let mut stats = ExitStats::default();
    if terms == 0 {
        return Ok((model, stats));
    }
    progress.stage("exit terms: basis");
    let sample_bytes = (MAX_SAMPLE * kc * 8) as u64;
    let sample = Sample::of(&model, source, (mem_budget / 4).min(sample_bytes))?;
    stats.sample_points = sample.points;
    let v = basis(&sample.vectors, sample.points, kc, terms)?;
    drop(sample);
    progress.stage("exit terms: projection");
    let resident = model.resident_bytes() + (n * terms * 8 + kc * terms * 8) as u64;
    let plan = BlockPlan::within(
        &shape,
        mem_budget,
        resident,
        "the model and its exit terms' projections",
        shape.row_len() as u64 * 8 + 64,
    )?;
    let (p, paper) = project(&model, source, &plan, &v, terms, progress)?;
    let paper_rmse = paper.stats(shape.element_count().unwrap_or(1), 0).rmse;
    stats.passes += 1;
    stats.bytes_read += shape.f32_bytes();
    let u = solve(&shape, &v, &p, terms);
    let mut v32 = vec![0.0f32; terms * kc];
    for (i, row) in v.chunks_exact(terms).enumerate() {
        for (s, &x) in row.iter().enumerate() {
            v32[s * kc + i] = x as f32;
        }
    }
    let mut header = model.header.clone();
    header.exit_terms = terms;
    let extended = Model::from_parts(
        header,
        Parts {
            exit_u: u,
            exit_v: v32,
            ..model.parts()
        },
    )?;
    progress.stage("exit terms: measure");
    let report = evaluate::evaluate(&extended, source, 0, mem_budget, &[], progress)?;
    stats.passes += 1;
    stats.bytes_read += shape.f32_bytes();
    stats.seconds = start.elapsed().as_secs_f64();
    if report.rmse >= paper_rmse {
        return Ok((model, stats));
    }
    let mut header = extended.header.clone();
    header.fit.rmse = report.rmse;
    header.fit.psnr = report.psnr;
    header.fit.relative_rmse = report.relative_rmse;
    header.fit.max_abs_err = report.max_abs_err;
    header.passes += stats.passes;
    stats.kept = true;
    let parts = extended.parts();
    Ok((Model::from_parts(header, parts)?, stats))
}

/// Error vectors of exit points: `points` rows of K·C values, r(xo)[d, c]
/// (0 where the entry xo − d is off the grid).
struct Sample {
    vectors: Vec<f64>,
    points: usize,
}

impl Sample {
    /// The vectors of exit points whose whole window of entry points lies
    /// on the grid (a vector near the border is cut off, so it would skew
    /// the basis; its point still gets its least-squares u later): all of
    /// them if they fit in `memory` bytes, else those of square patches
    /// spread over that interior by a golden-ratio stride. A grid with no
    /// such interior uses every point.
    fn of(model: &Model, source: &dyn RowSource, memory: u64) -> Result<Self> {
        let shape = source.shape();
        let (h, w) = (shape.h as usize, shape.w as usize);
        let (kh, kw) = (shape.kh as usize, shape.kw as usize);
        let kc = shape.offsets() * shape.channels();
        // exit rows oy whose entries oy - dy + ry are on the grid for every dy
        let interior = |n: usize, k: usize| {
            let (lo, hi) = (k - 1 - k / 2, n.saturating_sub(k / 2));
            if lo < hi { (lo, hi) } else { (0, n) }
        };
        let ((y_lo, y_hi), (x_lo, x_hi)) = (interior(h, kh), interior(w, kw));
        let (ih, iw) = (y_hi - y_lo, x_hi - x_lo);
        let fits = (memory / (kc as u64 * 8)).max(1) as usize;
        let patches: Vec<(usize, usize, usize, usize)> = if ih * iw <= fits {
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
        };
        let points: usize = patches.iter().map(|p| p.2 * p.3).sum();
        let mut vectors = vec![0.0f64; points * kc];
        let mut at = 0;
        for &(y0, x0, ph, pw) in &patches {
            let patch = &mut vectors[at * kc..(at + ph * pw) * kc];
            patch_vectors(model, source, (y0, x0, ph, pw), patch)?;
            at += ph * pw;
        }
        Ok(Sample { vectors, points })
    }
}

/// The error vectors of the exit points (y0.., x0..) of a ph x pw patch,
/// into `out` (row-major over the patch), reading the rows around it.
fn patch_vectors(
    model: &Model,
    source: &dyn RowSource,
    (y0, x0, ph, pw): (usize, usize, usize, usize),
    out: &mut [f64],
) -> Result<()> {
    let shape = source.shape();
    let (h, w) = (shape.h as usize, shape.w as usize);
    let (kh, kw, c) = (shape.kh as usize, shape.kw as usize, shape.channels());
    let (ry, rx) = (kh / 2, kw / 2);
    let len = shape.row_len();
    let kc = kh * kw * c;
    // entry rows iy in ey0..ey1, ix in ex0..ex1 reach the patch
    let (ey0, ey1) = (y0.saturating_sub(kh - 1 - ry), (y0 + ph + ry).min(h));
    let (ex0, ex1) = (x0.saturating_sub(kw - 1 - rx), (x0 + pw + rx).min(w));
    let mut raw = vec![0.0f32; (ex1 - ex0) * len];
    let mut recon = vec![0.0f32; len];
    let mut scratch = model.scratch();
    for iy in ey0..ey1 {
        source.read_rows(iy * w + ex0, &mut raw)?;
        for ix in ex0..ex1 {
            let row = &raw[(ix - ex0) * len..(ix - ex0 + 1) * len];
            model.reconstruct_row(iy * w + ix, &mut scratch, &mut recon);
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
                        out[point * kc + d * c + ch] = e;
                    }
                }
            }
        }
    }
    Ok(())
}

/// The S leading right singular vectors of the `points` x `kc` matrix
/// `a`, as kc x S (row-major: offset-channel i's S values at i·S), by
/// randomized subspace iteration from a seeded start.
fn basis(a: &[f64], points: usize, kc: usize, terms: usize) -> Result<Vec<f64>> {
    let a = Mat::<f64>::from_fn(points, kc, |i, j| a[i * kc + j]);
    let width = (terms + OVERSAMPLE).min(kc).min(points.max(1));
    let mut rng = crate::rng::SplitMix64(0x5eed_e417);
    let start = Mat::<f64>::from_fn(kc, width, |_, _| rng.next_unit() - 0.5);
    let orth = |m: Mat<f64>| m.qr().compute_thin_Q();
    let mut z = orth(start);
    for _ in 0..ITERATIONS {
        let y = orth(&a * &z);
        z = orth(a.transpose() * &y);
    }
    // the subspace's singular directions: SVD of A Z (points x width)
    let small = &a * &z;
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

/// p (N x S): each exit point's projections of the error onto v, summed
/// over every row whose window reaches it; and the error sums of `model`
/// itself against `source`.
fn project(
    model: &Model,
    source: &dyn RowSource,
    plan: &BlockPlan,
    v: &[f64],
    terms: usize,
    progress: &dyn Progress,
) -> Result<(Vec<f64>, ErrorSums)> {
    let shape = source.shape();
    let (h, w) = (shape.h as usize, shape.w as usize);
    let (kh, kw, c) = (shape.kh as usize, shape.kw as usize, shape.channels());
    let (ry, rx) = (kh / 2, kw / 2);
    let len = shape.row_len();
    let mut p = vec![0.0f64; h * w * terms];
    let mut paper = ErrorSums::default();
    run_pass(
        source,
        plan,
        progress,
        |chunk| {
            let rows = chunk.rows();
            let (first, last) = (chunk.first_row, chunk.first_row + rows - 1);
            let top = (first / w).saturating_sub(ry);
            let bottom = (last / w + (kh - 1 - ry)).min(h - 1);
            let mut band = vec![0.0f64; (bottom - top + 1) * w * terms];
            let mut recon = vec![0.0f32; len];
            let mut scratch = model.scratch();
            let mut errors = ErrorSums::default();
            for (row, raw) in chunk.iter() {
                model.reconstruct_row(row, &mut scratch, &mut recon);
                errors.add_row(raw, &recon);
                let (iy, ix) = (row / w, row % w);
                for dy in 0..kh {
                    let oy = (iy + dy) as i64 - ry as i64;
                    if oy < 0 || oy >= h as i64 {
                        continue;
                    }
                    for dx in 0..kw {
                        let ox = (ix + dx) as i64 - rx as i64;
                        if ox < 0 || ox >= w as i64 {
                            continue;
                        }
                        let at = ((oy as usize - top) * w + ox as usize) * terms;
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
            Ok((top, band, errors))
        },
        |(top, band, errors)| {
            paper.merge(&errors);
            let at = top * w * terms;
            p[at..at + band.len()]
                .iter_mut()
                .zip(&band)
                .for_each(|(a, b)| *a += b);
            Ok(())
        },
    )?;
    Ok((p, paper))
}

/// u (N x S, f32): each exit point's least-squares coefficients, G^-1 p,
/// with G the Gram matrix of v over the offsets whose entry is on the grid
/// (a rectangle of offsets: its sums come from 2-D prefix sums of each
/// offset's outer products).
fn solve(shape: &Shape, v: &[f64], p: &[f64], terms: usize) -> Vec<f32> {
    let (h, w) = (shape.h as usize, shape.w as usize);
    let (kh, kw, c) = (shape.kh as usize, shape.kw as usize, shape.channels());
    let (ry, rx) = (kh / 2, kw / 2);
    let s2 = terms * terms;
    // prefix[(y, x)] = sum over dy < y, dx < x of the outer products
    let mut prefix = vec![0.0f64; (kh + 1) * (kw + 1) * s2];
    for dy in 0..kh {
        for dx in 0..kw {
            let d = dy * kw + dx;
            let mut outer = vec![0.0f64; s2];
            for ch in 0..c {
                let vs = &v[(d * c + ch) * terms..][..terms];
                for a in 0..terms {
                    for b in 0..terms {
                        outer[a * terms + b] += vs[a] * vs[b];
                    }
                }
            }
            let cell = |y: usize, x: usize| (y * (kw + 1) + x) * s2;
            for i in 0..s2 {
                prefix[cell(dy + 1, dx + 1) + i] = outer[i] + prefix[cell(dy, dx + 1) + i]
                    + prefix[cell(dy + 1, dx) + i]
                    - prefix[cell(dy, dx) + i];
            }
        }
    }
    let mut u = vec![0.0f32; h * w * terms];
    let mut g = vec![0.0f64; s2];
    let mut x = vec![0.0f64; terms];
    for oy in 0..h {
        // offsets dy whose entry oy - dy + ry is on the grid
        let dy0 = (oy + ry + 1).saturating_sub(h);
        let dy1 = (oy + ry + 1).min(kh);
        for ox in 0..w {
            let dx0 = (ox + rx + 1).saturating_sub(w);
            let dx1 = (ox + rx + 1).min(kw);
            let cell = |y: usize, x: usize| (y * (kw + 1) + x) * s2;
            for i in 0..s2 {
                g[i] = prefix[cell(dy1, dx1) + i] - prefix[cell(dy0, dx1) + i]
                    - prefix[cell(dy1, dx0) + i]
                    + prefix[cell(dy0, dx0) + i];
            }
            let r = oy * w + ox;
            x.copy_from_slice(&p[r * terms..(r + 1) * terms]);
            cholesky_solve(&mut g, &mut x, terms);
            for (dst, &val) in u[r * terms..(r + 1) * terms].iter_mut().zip(&x) {
                *dst = val as f32;
            }
        }
    }
    u
}

/// Solves G x = b in place (G symmetric positive semi-definite, n x n),
/// with a ridge of 1e-10 of G's mean diagonal: directions G cannot see
/// (an exit point in a corner sees few offsets) get 0, not noise.
fn cholesky_solve(g: &mut [f64], b: &mut [f64], n: usize) {
    let trace: f64 = (0..n).map(|i| g[i * n + i]).sum();
    let ridge = 1e-10 * trace / n.max(1) as f64 + f64::MIN_POSITIVE;
    for i in 0..n {
        g[i * n + i] += ridge;
    }
    for j in 0..n {
        let mut d = g[j * n + j];
        for k in 0..j {
            d -= g[j * n + k] * g[j * n + k];
        }
        let d = d.max(ridge).sqrt();
        g[j * n + j] = d;
        for i in j + 1..n {
            let mut s = g[i * n + j];
            for k in 0..j {
                s -= g[i * n + k] * g[j * n + k];
            }
            g[i * n + j] = s / d;
        }
    }
    for i in 0..n {
        let mut s = b[i];
        for k in 0..i {
            s -= g[i * n + k] * b[k];
        }
        b[i] = s / g[i * n + i];
    }
    for i in (0..n).rev() {
        let mut s = b[i];
        for k in i + 1..n {
            s -= g[k * n + i] * b[k];
        }
        b[i] = s / g[i * n + i];
    }
}
