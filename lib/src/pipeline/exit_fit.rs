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

use faer::Mat;

use super::evaluate;
use crate::dataset::{RowSource, Shape};
use crate::error::{Error, Result};
use crate::metrics::ErrorSums;
use crate::model::exit::GROUP;
use crate::model::{Model, Parts};
use crate::progress::Progress;
use crate::quant::dequant;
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
    /// Whether the exit terms were kept (they lowered the error).
    pub kept: bool,
    /// Quantized and kept: the final error without quantization (as
    /// estimated: see [`fit`]) over the Tucker terms' error without it.
    pub gain: Option<f64>,
}

/// `model` with `terms` exit terms fitted to `source` (the data it was
/// fitted to), measured; or `model` itself if they do not lower its error.
/// `stop` is asked between chunks and stages whether to give up (an
/// interrupted compression: its error is returned). A quantized model's
/// u is rounded within `u_budget` of the final error (its share of the
/// file's budget, `pipeline::EXIT_U_SHARE`; the model's own budget if
/// None), and its header then states the budget of the whole model.
pub fn fit(
    model: Model,
    source: &dyn RowSource,
    terms: usize,
    u_budget: Option<f64>,
    mem_budget: u64,
    progress: &dyn Progress,
    stop: &dyn Fn() -> Result<()>,
) -> Result<(Model, ExitStats)> {
    let shape = source.shape();
    let (n, kc) = (shape.rows(), shape.offsets() * shape.channels());
    let terms = terms.min(kc);
    let mut stats = ExitStats::default();
    if terms == 0 {
        return Ok((model, stats));
    }
    progress.stage("exit terms: basis");
    // the sample is the same for any budget (so is the file); a budget
    // that cannot hold it beside the model is refused
    let patches = Sample::patches(&shape);
    let points: usize = patches.iter().map(|p| p.2 * p.3).sum();
    let sample_bytes = (points * kc * 8) as u64;
    let needed = model.resident_bytes() + sample_bytes + crate::budget::BASELINE;
    if mem_budget < needed {
        return Err(Error::Budget {
            budget: mem_budget,
            needed,
            what: format!(
                "the model and the exit terms' basis sample ({points} exit points of {kc} \
                 values)"
            ),
        });
    }
    let sample = Sample::of(&model, source, &patches)?;
    stats.sample_points = sample.vectors.nrows();
    let mut v = basis(&sample.vectors, terms)?;
    drop(sample);
    stop()?;
    progress.stage("exit terms: projection");
    let resident = model.resident_bytes() + (n * terms * 8 + kc * terms * 8) as u64;
    let plan = BlockPlan::within(
        &shape,
        mem_budget,
        resident,
        "the model and its exit terms' projections",
        shape.row_len() as u64 * 8 + 64,
    )?;
    // quantizing: v is rounded first (fine steps: its values are few),
    // so that u is fitted against the v the file holds
    // a quantized model's exit terms are quantized too: within `u_budget`,
    // or (a caller that gives none) the model's own budget
    let budget = model
        .header
        .quantization
        .as_ref()
        .map(|q| u_budget.unwrap_or(q.budget));
    let v_codes = budget.map(|_| quantize_v(&mut v, kc, terms));
    let (p, paper) = project(&model, source, &plan, &v, terms, progress, stop)?;
    let entries = shape.element_count().unwrap_or(1);
    let paper_rmse = paper.stats(entries, 0).rmse;
    stats.passes += 1;
    stats.bytes_read += shape.f32_bytes();
    let grams = Grams::new(&shape, &v, terms);
    let mut u = solve(&grams, &p);
    // the error with u unquantized: what the paper's model leaves, less
    // what each exit point's least squares removes (p^T G^-1 p)
    let removed: f64 = p.iter().zip(&u).map(|(a, b)| a * b).sum();
    let before_u = (paper.sse - removed).max(0.0);
    let u_codes = budget.map(|b| quantize_u(&mut u, &grams, before_u, b));
    let mut v32 = vec![0.0f32; terms * kc];
    for (i, row) in v.chunks_exact(terms).enumerate() {
        for (s, &x) in row.iter().enumerate() {
            v32[s * kc + i] = x as f32;
        }
    }
    let mut header = model.header.clone();
    header.exit_terms = terms;
    let mut parts = model.parts();
    if let (Some((v_steps, v_codes)), Some(((u_step, added), u_codes))) = (v_codes, u_codes) {
        let q = header.quantization.as_mut().expect("quantizing");
        q.exit_u_step = u_step;
        q.exit_v_steps = v_steps;
        q.exit_added_mse_fraction = added;
        let codes = parts.codes.as_mut().expect("a quantized model has codes");
        codes.exit_u = u_codes;
        codes.exit_v = v_codes;
    }
    let extended = Model::from_parts(
        header,
        Parts {
            exit_u: u.iter().map(|&x| x as f32).collect(),
            exit_v: v32,
            ..parts
        },
    )?;
    stop()?;
    progress.stage("exit terms: measure");
    let report = evaluate::evaluate(&extended, source, 0, mem_budget, &[], progress)?;
    stop()?;
    stats.passes += 1;
    stats.bytes_read += shape.f32_bytes();
    if report.rmse >= paper_rmse {
        // the paper's model, as it was, with the passes this stage made
        let mut model = model;
        model.header.passes += stats.passes;
        return Ok((model, stats));
    }
    drop(model);
    let mut extended = extended;
    let h = &mut extended.header;
    h.fit.rmse = report.rmse;
    h.fit.psnr = report.psnr;
    h.fit.relative_rmse = report.relative_rmse;
    h.fit.max_abs_err = report.max_abs_err;
    h.passes += stats.passes;
    stats.kept = true;
    if let Some(q) = h.quantization.as_mut() {
        let final_sse = report.rmse * report.rmse * entries as f64;
        stats.gain = Some(whole_budget(
            q, &h.fit, final_sse, before_u, entries, u_budget,
        ));
    }
    Ok((extended, stats))
}

/// Restates a quantized file's budget for the whole model, exit terms
/// included, and returns the gain (final error without quantization over
/// the Tucker terms' error without it).
///
/// Quantizing added A = (the Tucker terms' quantized error − their
/// unquantized error) and U (rounding u, exact from each exit point's
/// least squares: `exit_added_mse_fraction` × the error before it). The
/// same model unquantized would end near final − A − U: the exit terms,
/// fitted to the quantized terms' error, can only have removed some of A,
/// so this estimate is low, and the fraction (A + U) / (final − A − U)
/// that becomes `added_mse_fraction` is, if anything, high. `unquantized`
/// becomes that estimate; `tucker_added_mse_fraction` keeps the Tucker
/// terms' own figure, and `budget` becomes the file's (`u_budget` was its
/// share for u).
fn whole_budget(
    q: &mut crate::model::Quantization,
    fit: &crate::model::FitStats,
    final_sse: f64,
    before_u: f64,
    entries: u64,
    u_budget: Option<f64>,
) -> f64 {
    let n = entries.max(1) as f64;
    let base_q = fit_sse(q.unquantized.rmse, n) * (1.0 + q.added_mse_fraction);
    let base_u = fit_sse(q.unquantized.rmse, n);
    let added_tucker = base_q - base_u;
    let added_u = q.exit_added_mse_fraction * before_u;
    let unquantized = (final_sse - added_tucker - added_u).max(f64::MIN_POSITIVE);
    q.tucker_added_mse_fraction = Some(q.added_mse_fraction);
    q.added_mse_fraction = (final_sse - unquantized) / unquantized;
    let rmse = (unquantized / n).sqrt();
    q.unquantized = crate::model::Unquantized {
        rmse,
        psnr: 20.0 * (fit.data_max / rmse).log10(),
        relative_rmse: rmse / fit.data_rms,
    };
    if let Some(b) = u_budget {
        q.budget = b / super::options::EXIT_U_SHARE;
    }
    if base_u > 0.0 {
        unquantized / base_u
    } else {
        1.0
    }
}

fn fit_sse(rmse: f64, entries: f64) -> f64 {
    rmse * rmse * entries
}

/// Error vectors of exit points: a row of K·C values per point,
/// r(xo)[d, c] (0 where the entry xo − d is off the grid).
struct Sample {
    vectors: Mat<f64>,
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
    fn patches(shape: &Shape) -> Vec<(usize, usize, usize, usize)> {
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

    /// The error vectors of the points of `patches`.
    fn of(
        model: &Model,
        source: &dyn RowSource,
        patches: &[(usize, usize, usize, usize)],
    ) -> Result<Self> {
        let shape = source.shape();
        let kc = shape.offsets() * shape.channels();
        let points: usize = patches.iter().map(|p| p.2 * p.3).sum();
        let mut vectors = Mat::<f64>::zeros(points, kc);
        let mut at = 0;
        for &(y0, x0, ph, pw) in patches {
            patch_vectors(model, source, (y0, x0, ph, pw), &mut vectors, at)?;
            at += ph * pw;
        }
        Ok(Sample { vectors })
    }
}

/// The error vectors of the exit points (y0.., x0..) of a ph x pw patch,
/// into rows `first..` of `out` (row-major over the patch), reading the
/// rows around it.
fn patch_vectors(
    model: &Model,
    source: &dyn RowSource,
    (y0, x0, ph, pw): (usize, usize, usize, usize),
    out: &mut Mat<f64>,
    first: usize,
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
                        out[(first + point, d * c + ch)] = e;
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
fn basis(a: &Mat<f64>, terms: usize) -> Result<Vec<f64>> {
    let (points, kc) = (a.nrows(), a.ncols());
    let width = (terms + OVERSAMPLE).min(kc).min(points.max(1));
    let mut rng = crate::rng::SplitMix64(0x5eed_e417);
    let start = Mat::<f64>::from_fn(kc, width, |_, _| rng.next_unit() - 0.5);
    let orth = |m: Mat<f64>| m.qr().compute_thin_Q();
    let mut z = orth(start);
    for _ in 0..ITERATIONS {
        let y = orth(a * &z);
        z = orth(a.transpose() * &y);
    }
    // the subspace's singular directions: SVD of A Z (points x width)
    let small = a * &z;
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
    stop: &dyn Fn() -> Result<()>,
) -> Result<(Vec<f64>, ErrorSums)> {
    let shape = source.shape();
    let (h, w) = (shape.h as usize, shape.w as usize);
    let (kh, kw, c) = (shape.kh as usize, shape.kw as usize, shape.channels());
    let ry = kh / 2;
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
                    errors.add_row(raw, recon);
                }
                let at = (start / w, start % w, (top, left, band_w));
                scatter_rows(raw, recon, v, terms, (h, w, kh, kw, c), at, &mut band);
                start = end;
            }
            Ok((top, left, band_w, band, errors))
        },
        |(top, left, band_w, band, errors)| {
            stop()?;
            paper.merge(&errors);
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
    Ok((p, paper))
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
fn scatter_rows(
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

/// The Gram matrix G(xo) of v over the offsets whose entry point is on the
/// grid, for any exit point: those offsets form a rectangle, so G comes
/// from 2-D prefix sums of each offset's outer products in O(S^2).
struct Grams {
    prefix: Vec<f64>,
    terms: usize,
    shape: Shape,
}

impl Grams {
    fn new(shape: &Shape, v: &[f64], terms: usize) -> Self {
        let (kh, kw, c) = (shape.kh as usize, shape.kw as usize, shape.channels());
        let s2 = terms * terms;
        // prefix[(y, x)] = sum over dy < y, dx < x of the outer products
        let mut prefix = vec![0.0f64; (kh + 1) * (kw + 1) * s2];
        let cell = |y: usize, x: usize| (y * (kw + 1) + x) * s2;
        let mut outer = vec![0.0f64; s2];
        for dy in 0..kh {
            for dx in 0..kw {
                let d = dy * kw + dx;
                outer.fill(0.0);
                for ch in 0..c {
                    let vs = &v[(d * c + ch) * terms..][..terms];
                    for a in 0..terms {
                        for b in 0..terms {
                            outer[a * terms + b] += vs[a] * vs[b];
                        }
                    }
                }
                for i in 0..s2 {
                    prefix[cell(dy + 1, dx + 1) + i] =
                        outer[i] + prefix[cell(dy, dx + 1) + i] + prefix[cell(dy + 1, dx) + i]
                            - prefix[cell(dy, dx) + i];
                }
            }
        }
        Grams {
            prefix,
            terms,
            shape: *shape,
        }
    }

    /// G of exit point (oy, ox) into `g` (S x S).
    fn at(&self, oy: usize, ox: usize, g: &mut [f64]) {
        let (h, w) = (self.shape.h as usize, self.shape.w as usize);
        let (kh, kw) = (self.shape.kh as usize, self.shape.kw as usize);
        let (ry, rx) = (kh / 2, kw / 2);
        let s2 = self.terms * self.terms;
        // offsets dy whose entry oy - dy + ry is on the grid
        let (dy0, dy1) = ((oy + ry + 1).saturating_sub(h), (oy + ry + 1).min(kh));
        let (dx0, dx1) = ((ox + rx + 1).saturating_sub(w), (ox + rx + 1).min(kw));
        let cell = |y: usize, x: usize| (y * (kw + 1) + x) * s2;
        for (i, gi) in g.iter_mut().enumerate().take(s2) {
            *gi = self.prefix[cell(dy1, dx1) + i]
                - self.prefix[cell(dy0, dx1) + i]
                - self.prefix[cell(dy1, dx0) + i]
                + self.prefix[cell(dy0, dx0) + i];
        }
    }

    /// Sum over exit points of dᵀ G d, with d(xo) = `delta`'s S values.
    fn quadratic_sum(&self, delta: &[f64]) -> f64 {
        let (h, w, s) = (self.shape.h as usize, self.shape.w as usize, self.terms);
        let mut g = vec![0.0f64; s * s];
        let mut sum = 0.0;
        for oy in 0..h {
            for ox in 0..w {
                self.at(oy, ox, &mut g);
                let d = &delta[(oy * w + ox) * s..][..s];
                for a in 0..s {
                    let row: f64 = (0..s).map(|b| g[a * s + b] * d[b]).sum();
                    sum += d[a] * row;
                }
            }
        }
        sum
    }
}

/// u (N x S): each exit point's least-squares coefficients, G(xo)^-1 p(xo).
fn solve(grams: &Grams, p: &[f64]) -> Vec<f64> {
    let (h, w, terms) = (grams.shape.h as usize, grams.shape.w as usize, grams.terms);
    let mut u = vec![0.0f64; h * w * terms];
    let mut g = vec![0.0f64; terms * terms];
    for oy in 0..h {
        for ox in 0..w {
            grams.at(oy, ox, &mut g);
            let r = oy * w + ox;
            let x = &mut u[r * terms..(r + 1) * terms];
            x.copy_from_slice(&p[r * terms..(r + 1) * terms]);
            cholesky_solve(&mut g, x, terms);
            // a point whose solution f32 cannot hold (errors near f32's
            // range over offsets G hardly sees) keeps no exit terms
            if !x
                .iter()
                .all(|v| v.is_finite() && v.abs() <= f32::MAX as f64 / 4.0)
            {
                x.fill(0.0);
            }
        }
    }
    u
}

/// Bits below a term's largest |v| that v's step keeps. v is rounded
/// before u is fitted, so u's least squares absorbs most of its rounding:
/// measured on marble at T = 40, S = 64, 8 bits add 0.008% to the MSE
/// (12 bits: none visible, 6 bits: 0.28%) and save 40% of exit_v's bytes
/// against 12.
const V_BITS: u32 = 8;

/// Rounds v (kc x S, offset-channel-major) to codes with one step per
/// term: max |v_s| / 2^V_BITS. Returns the steps and the codes in the
/// file's order (S x K x C).
fn quantize_v(v: &mut [f64], kc: usize, terms: usize) -> (Vec<f64>, Vec<i32>) {
    let steps: Vec<f64> = (0..terms)
        .map(|s| {
            let max = (0..kc).fold(0.0f64, |m, i| m.max(v[i * terms + s].abs()));
            (max / (1u64 << V_BITS) as f64).max(f64::MIN_POSITIVE)
        })
        .collect();
    let mut codes = vec![0i32; terms * kc];
    for i in 0..kc {
        for s in 0..terms {
            let q = dequant::code(v[i * terms + s], steps[s]);
            codes[s * kc + i] = q;
            v[i * terms + s] = dequant::h_value(q, steps[s]) as f64;
        }
    }
    (steps, codes)
}

/// Rounds u to codes of one step so that rounding adds about 3/4 of
/// `budget` times `sse` (the error with u unquantized) and never more than
/// `budget`: rounding a least-squares solution adds exactly δuᵀ G δu, which
/// is measured for each step tried. Returns (step, added fraction) and the
/// codes; u becomes the values the codes stand for.
fn quantize_u(u: &mut [f64], grams: &Grams, sse: f64, budget: f64) -> ((f64, f64), Vec<i32>) {
    let max = u.iter().fold(0.0f64, |m, x| m.max(x.abs()));
    let floor = (max / (1u64 << 24) as f64).max(f64::MIN_POSITIVE);
    let target = 0.75 * budget * sse;
    let mut step = ((12.0 * target / u.len().max(1) as f64).sqrt()).max(floor);
    let round = |step: f64| -> (Vec<i32>, f64) {
        let codes: Vec<i32> = u.iter().map(|&x| dequant::code(x, step)).collect();
        let delta: Vec<f64> = codes
            .iter()
            .zip(u.iter())
            .map(|(&q, &x)| dequant::h_value(q, step) as f64 - x)
            .collect();
        (codes, grams.quadratic_sum(&delta))
    };
    let (mut codes, mut added) = round(step);
    for _ in 0..6 {
        if added <= budget * sse || step <= floor {
            break;
        }
        step = (step * (target / added).sqrt() * 0.9).max(floor);
        (codes, added) = round(step);
    }
    for (x, &q) in u.iter_mut().zip(&codes) {
        *x = dequant::h_value(q, step) as f64;
    }
    let fraction = if sse > 0.0 { added / sse } else { 0.0 };
    ((step, fraction), codes)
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
