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

/// v and the grid it is scattered over: what every chunk's scatter
/// shares.
#[derive(Clone, Copy)]
pub struct Projector<'a> {
    /// kc x S row-major, as the file holds it.
    pub v: &'a [f64],
    pub terms: usize,
    /// (h, w, kh, kw, c)
    grid: (usize, usize, usize, usize, usize),
}

impl<'a> Projector<'a> {
    pub fn new(shape: &crate::dataset::Shape, v: &'a [f64], terms: usize) -> Self {
        let grid = (
            shape.h as usize,
            shape.w as usize,
            shape.kh as usize,
            shape.kw as usize,
            shape.channels(),
        );
        Projector { v, terms, grid }
    }

    /// What a pass that projects onto S = `terms` exit terms keeps beyond
    /// its rows, for data of `shape` streamed in chunks of `chunk_rows`:
    /// p (resident), and per row of a chunk its share of the chunk's band
    /// and group of reconstructions. A chunk narrower than a light row that
    /// straddles two has a band of the grid's whole width: where chunks do
    /// not tile light rows, one such band more is resident and each row
    /// pays its share of one per light row.
    pub fn bytes(shape: &crate::dataset::Shape, terms: usize, chunk_rows: usize) -> (u64, u64) {
        let (w, kh, kw) = (shape.w as usize, shape.kh as usize, shape.kw as usize);
        let rows = chunk_rows.max(1);
        let band = if rows < w {
            kh * (rows + kw)
        } else {
            (rows / w + 1 + kh) * w
        } * terms
            * 8;
        let straddling = (1 + kh) * w * terms * 8;
        let (extra, per_row) = if rows < w && w % rows != 0 {
            (straddling, (1 + kh) * terms * 8)
        } else {
            (0, 0)
        };
        let group = GROUP * shape.row_len() * 4;
        (
            (shape.rows() * terms * 8 + extra) as u64,
            ((band + group) / rows + per_row + 1) as u64,
        )
    }

    /// A scatter for the chunk of consecutive rows `first..` whose values
    /// are `raw`.
    pub fn chunk<'b>(&self, first: usize, raw: &'b [f32]) -> ChunkScatter<'a, 'b> {
        let (h, w, kh, kw, c) = self.grid;
        let len = kh * kw * c;
        let rows = raw.len() / len;
        let last = first + rows.max(1) - 1;
        let ry = kh / 2;
        // the exit points the chunk's windows reach: light rows
        // top..=bottom, and columns left..=right if the chunk lies in one
        // light row (a chunk is far narrower than a light row)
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
        ChunkScatter {
            projector: *self,
            first,
            last,
            raw,
            group_start: first,
            group: vec![0.0f32; GROUP * len],
            band: Band {
                top,
                left,
                band_w,
                values: vec![0.0f64; (bottom - top + 1) * band_w * self.terms],
                squares: 0.0,
            },
        }
    }
}

/// One chunk's projections: S values per exit point of light rows `top..`
/// and columns `left..left + band_w`, and the sum of its rows' squared
/// errors squared.
pub struct Band {
    top: usize,
    left: usize,
    band_w: usize,
    values: Vec<f64>,
    pub squares: f64,
}

impl Band {
    /// Adds the band into p (N x S) over a grid `w` points wide.
    pub fn add_to(&self, p: &mut [f64], w: usize, terms: usize) {
        for (y, band) in self.values.chunks_exact(self.band_w * terms).enumerate() {
            let at = ((self.top + y) * w + self.left) * terms;
            p[at..at + band.len()]
                .iter_mut()
                .zip(band)
                .for_each(|(a, b)| *a += b);
        }
    }
}

/// A chunk's rows scattered as they are reconstructed: each row's
/// reconstruction is kept until its group (up to [`GROUP`] rows of one
/// light row, from the chunk's first row) is complete, and the group is
/// scattered together, so v's part for a window row is read once per
/// group and every chunk's sums are the same whichever pass makes them.
pub struct ChunkScatter<'a, 'b> {
    projector: Projector<'a>,
    /// The chunk's first and last rows, and their values.
    first: usize,
    last: usize,
    raw: &'b [f32],
    group_start: usize,
    group: Vec<f32>,
    band: Band,
}

impl ChunkScatter<'_, '_> {
    /// Row `row` of the chunk (the next one), reconstructed as `recon`,
    /// with squared error `sse`.
    pub fn push(&mut self, row: usize, recon: &[f32], sse: f64) {
        let (_, w, _, _, _) = self.projector.grid;
        let len = recon.len();
        let end = (self.group_start + GROUP)
            .min(self.last + 1)
            .min((self.group_start / w + 1) * w);
        let slot = row - self.group_start;
        self.group[slot * len..(slot + 1) * len].copy_from_slice(recon);
        self.band.squares += sse * sse;
        if row + 1 == end {
            let (start, first) = (self.group_start, self.first);
            let raw = &self.raw[(start - first) * len..(end - first) * len];
            let recon = &self.group[..(end - start) * len];
            let b = &mut self.band;
            let at = (start / w, start % w, (b.top, b.left, b.band_w));
            let p = &self.projector;
            scatter_rows(raw, recon, p.v, p.terms, p.grid, at, &mut b.values);
            self.group_start = end;
        }
    }

    pub fn finish(self) -> Band {
        self.band
    }
}

/// What the projection gives, whichever pass made it (its own, or the
/// fitting pass's: `FitPass::exit`).
#[derive(Clone, Debug)]
pub struct Projection {
    /// p (N x S), each exit point's projections of the error onto v.
    pub p: Vec<f64>,
    /// The model's errors (without exit terms) against the data.
    pub paper: ErrorSums,
    /// The sum over rows of each row's squared error squared.
    pub row_sq: f64,
}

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
) -> Result<Projection> {
    let shape = source.shape();
    let (h, w) = (shape.h as usize, shape.w as usize);
    let len = shape.row_len();
    let projector = Projector::new(&shape, v, terms);
    let mut p = vec![0.0f64; h * w * terms];
    let mut paper = ErrorSums::default();
    // the sum over rows of each row's squared error, squared
    let mut row_sq = 0.0f64;
    run_pass(
        source,
        plan,
        progress,
        |chunk| {
            let mut recon = vec![0.0f32; len];
            let mut scratch = model.scratch();
            let mut errors = ErrorSums::default();
            let mut scatter = projector.chunk(chunk.first_row, chunk.data);
            for (i, raw) in chunk.data.chunks_exact(len).enumerate() {
                let row = chunk.first_row + i;
                model.reconstruct_row(row, &mut scratch, &mut recon);
                let (sse, _) = errors.add_row(raw, &recon);
                scatter.push(row, &recon, sse);
            }
            Ok((scatter.finish(), errors))
        },
        |(band, errors)| {
            stop()?;
            paper.merge(&errors);
            row_sq += band.squares;
            band.add_to(&mut p, w, terms);
            Ok(())
        },
    )?;
    Ok(Projection { p, paper, row_sq })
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
                let (raw, recon) = (&raw[d * c..(d + 1) * c], &recon[d * c..(d + 1) * c]);
                let vd = &v[d * c * terms..(d + 1) * c * terms];
                match terms {
                    4 => add_point::<4>(dst, vd, raw, recon),
                    8 => add_point::<8>(dst, vd, raw, recon),
                    16 => add_point::<16>(dst, vd, raw, recon),
                    _ => add_point_any(dst, vd, raw, recon),
                }
            }
        }
    }
}

/// One offset's errors (C channels) times v's rows for them, added to
/// one exit point's S projections `dst`: each value receives the channels
/// in order (a channel of error 0 adds nothing), kept in registers across
/// them. S fixed, so the sum is straight-line vector code.
#[inline(always)]
fn add_point<const S: usize>(dst: &mut [f64], vd: &[f64], raw: &[f32], recon: &[f32]) {
    let dst: &mut [f64; S] = dst.try_into().expect("S values");
    let mut acc = *dst;
    for (ch, (&x, &y)) in raw.iter().zip(recon).enumerate() {
        let e = x as f64 - y as f64;
        if e == 0.0 {
            continue;
        }
        let vs: &[f64; S] = vd[ch * S..(ch + 1) * S].try_into().expect("S values");
        for (a, &b) in acc.iter_mut().zip(vs) {
            *a += e * b;
        }
    }
    *dst = acc;
}

/// [`add_point`] for any S.
#[inline(always)]
fn add_point_any(dst: &mut [f64], vd: &[f64], raw: &[f32], recon: &[f32]) {
    let terms = dst.len();
    for (ch, (&x, &y)) in raw.iter().zip(recon).enumerate() {
        let e = x as f64 - y as f64;
        if e == 0.0 {
            continue;
        }
        for (o, &b) in dst.iter_mut().zip(&vd[ch * terms..(ch + 1) * terms]) {
            *o += e * b;
        }
    }
}
