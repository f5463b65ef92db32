//! Exit terms: what the paper's model cannot hold because it is sharp at
//! the exit point. The paper re-expresses Rd(xi, xo) per light point xi
//! over offsets d = xo − xi, so a vein or a material border fixed in xo
//! lies on a different d for every row and no small number of Tucker
//! terms captures it. Exit terms add, to the Tucker model's value,
//!
//!   E(xi, d, c) = sum_s u_s(xi + d) v_s(d, c),
//!
//! a rank-S factorization of the remaining error seen from the exit point:
//! u_s(xo) per exit point (the light grid again), v_s(d, c) per offset and
//! channel (one u for all channels). Where xi + d lies off the grid the
//! term is 0. A value costs S multiply-adds more, with random access as
//! before. (docs/results.md, "Structure at the exit point", measures this
//! against the alternatives: exit maps, per-channel factors, factors of
//! the error in the paper's own coordinates.)

use crate::dataset::Shape;

/// The exit terms of a model of `shape`: u (N x S, row-major: exit point
/// r's S values at r·S) and v (S x K x C, term-major).
#[derive(Clone, Debug, PartialEq)]
pub struct ExitTerms {
    pub terms: usize,
    pub u: Vec<f32>,
    pub v: Vec<f32>,
    /// u term-major: u_s(xo) at s·stride + xo (neighbouring exit points
    /// side by side, for whole rows; the stride is
    /// [`crate::kernels::spread_stride`]).
    ut: Vec<f32>,
    /// v as f64, term- and channel-major: (s·C + c)·K + d.
    vd: Vec<f64>,
    geometry: Geometry,
}

/// What a row needs of the shape.
#[derive(Clone, Copy, Debug, PartialEq)]
struct Geometry {
    h: i64,
    w: i64,
    kh: i64,
    kw: i64,
    c: usize,
}

impl ExitTerms {
    /// Exit terms of `terms` terms for a model of `shape`; None if the
    /// lengths are not N·S and S·K·C.
    pub fn new(shape: &Shape, terms: usize, u: Vec<f32>, v: Vec<f32>) -> Option<Self> {
        let (n, k, c) = (shape.rows(), shape.offsets(), shape.channels());
        if u.len() != n * terms || v.len() != terms * k * c {
            return None;
        }
        let mut vd = vec![0.0f64; v.len()];
        for s in 0..terms {
            for (i, &x) in v[s * k * c..(s + 1) * k * c].iter().enumerate() {
                let (d, ch) = (i / c, i % c);
                vd[(s * c + ch) * k + d] = x as f64;
            }
        }
        let stride = crate::kernels::spread_stride(n, 4);
        let mut ut = vec![0.0f32; stride * terms];
        for (xo, us) in u.chunks_exact(terms.max(1)).enumerate() {
            for (s, &x) in us.iter().enumerate() {
                ut[s * stride + xo] = x;
            }
        }
        Some(ExitTerms {
            terms,
            u,
            v,
            ut,
            vd,
            geometry: Geometry {
                h: shape.h as i64,
                w: shape.w as i64,
                kh: shape.kh as i64,
                kw: shape.kw as i64,
                c,
            },
        })
    }

    /// The exit terms' value at entry row `row`, offset (dy, dx), channel
    /// `c`, in f64 (0 where the exit point is off the grid).
    #[inline]
    pub fn value(&self, row: usize, dy: usize, dx: usize, c: usize) -> f64 {
        let g = &self.geometry;
        let s = self.terms;
        let (iy, ix) = (row as i64 / g.w, row as i64 % g.w);
        let (oy, ox) = (iy + dy as i64 - g.kh / 2, ix + dx as i64 - g.kw / 2);
        if s == 0 || oy < 0 || ox < 0 || oy >= g.h || ox >= g.w {
            return 0.0;
        }
        // u of the exit point side by side; v term by term, K·C apart
        let u = &self.u[(oy * g.w + ox) as usize * s..][..s];
        let at = (dy * g.kw as usize + dx) * g.c + c;
        let kc = self.v.len() / s;
        let mut e = 0.0f64;
        for (t, a) in u.iter().enumerate() {
            e += *a as f64 * self.v[t * kc + at] as f64;
        }
        e
    }

    /// Adds the exit terms to row `row`'s values `out` (`[dy][dx][c]`):
    /// each value becomes (value + E) rounded to f32, E summed in f64 over
    /// s in order from 0 (the operations of [`ExitTerms::value`]).
    pub fn add_to_row(&self, row: usize, out: &mut [f32]) {
        self.add_to_rows(row, out);
    }

    /// [`ExitTerms::add_to_row`] for consecutive rows `first..`, whose
    /// values `out` holds one row after another (the same bits). Rows of a
    /// light row are taken [`GROUP`] at a time window row by window row,
    /// so the part of v a window row needs is read once for them; the sums
    /// of neighbouring offsets run side by side, every channel's in
    /// registers, reading u and v term-major; compiled for wide registers
    /// where the CPU has them.
    pub fn add_to_rows(&self, first: usize, out: &mut [f32]) {
        let g = self.geometry;
        let len = (g.kh * g.kw) as usize * g.c;
        if self.terms == 0 || len == 0 {
            return;
        }
        let tables = Tables {
            ut: &self.ut,
            vd: &self.vd,
            terms: self.terms,
            stride: self.ut.len() / self.terms,
            offsets: (g.kh * g.kw) as usize,
            g,
        };
        let rows = out.len() / len;
        let mut start = 0;
        while start < rows {
            // up to GROUP rows of one light row
            let row = first + start;
            let count = (rows - start)
                .min(GROUP)
                .min(g.w as usize - row % g.w as usize);
            let out = &mut out[start * len..(start + count) * len];
            match g.c {
                1 => add_rows::<1>(&tables, row, out),
                2 => add_rows::<2>(&tables, row, out),
                3 => add_rows::<3>(&tables, row, out),
                4 => add_rows::<4>(&tables, row, out),
                _ => {
                    for (i, out) in out.chunks_exact_mut(len).enumerate() {
                        self.add_any(row + i, out);
                    }
                }
            }
            start += count;
        }
    }

    /// [`ExitTerms::add_to_row`] for any number of channels.
    fn add_any(&self, row: usize, out: &mut [f32]) {
        let g = self.geometry;
        for dy in 0..g.kh as usize {
            for dx in 0..g.kw as usize {
                let (oy, ox) = (
                    row as i64 / g.w + dy as i64 - g.kh / 2,
                    row as i64 % g.w + dx as i64 - g.kw / 2,
                );
                if oy < 0 || ox < 0 || oy >= g.h || ox >= g.w {
                    continue;
                }
                for c in 0..g.c {
                    let at = (dy * g.kw as usize + dx) * g.c + c;
                    out[at] = (out[at] as f64 + self.value(row, dy, dx, c)) as f32;
                }
            }
        }
    }

    /// Bytes held in memory.
    pub fn resident_bytes(&self) -> u64 {
        ((self.u.len() + self.ut.len()) * 4 + self.v.len() * 12) as u64
    }
}

/// What [`add_rows`] reads of the exit terms.
struct Tables<'a> {
    ut: &'a [f32],
    vd: &'a [f64],
    terms: usize,
    /// ut's row stride.
    stride: usize,
    /// K.
    offsets: usize,
    g: Geometry,
}

/// Offsets whose sums run side by side: for three channels, six 4-lane
/// registers of chains, enough to hide the adds' latency.
const BLOCK: usize = 8;

/// Rows of one light row whose exit terms are added together (and whose
/// errors the exit fit's projection scatters together): v's part for a
/// window row is read once for them.
pub const GROUP: usize = 8;

/// [`ExitTerms::add_to_rows`] for `C` channels and rows `first..` of one
/// light row (`out` one row after another). Along each window row dy, the
/// offsets whose exit point is on the grid form one run (consecutive exit
/// points); it is covered by blocks of `BLOCK` offsets (of 4 where the run
/// is shorter, of 1 where it is shorter than 4), the last block ending at
/// the run's end: it overlaps the one before, computes the values they
/// share again the same way and does not write them twice.
#[multiversion::multiversion(targets("x86_64+avx512f+avx512vl+avx2+fma", "x86_64+avx2+fma"))]
fn add_rows<const C: usize>(t: &Tables, first: usize, out: &mut [f32]) {
    let g = t.g;
    let (ry, rx) = (g.kh / 2, g.kw / 2);
    let row_len = (g.kh * g.kw) as usize * C;
    let iy = first as i64 / g.w;
    for dy in 0..g.kh {
        let oy = iy + dy - ry;
        if oy < 0 || oy >= g.h {
            continue;
        }
        for (i, out) in out.chunks_exact_mut(row_len).enumerate() {
            let ix = (first + i) as i64 % g.w;
            // dx with 0 <= ix + dx - rx < w
            let lo = (rx - ix).max(0) as usize;
            let hi = (g.w + rx - ix).min(g.kw).max(0) as usize;
            if lo >= hi {
                continue;
            }
            let len = hi - lo;
            // offset d and exit point xo of dx = lo
            let d0 = (dy * g.kw) as usize + lo;
            let xo0 = (oy * g.w + ix - rx + lo as i64) as usize;
            let width = if len >= BLOCK {
                BLOCK
            } else if len >= 4 {
                4
            } else {
                1
            };
            let mut done = 0;
            while done < len {
                // the block starts where it still fits in the run
                let start = if len - done >= width {
                    done
                } else {
                    len - width
                };
                let skip = done - start;
                let (xo, d) = (xo0 + start, d0 + start);
                match width {
                    BLOCK => add_block::<C, BLOCK>(t, xo, d, skip, out),
                    4 => add_block::<C, 4>(t, xo, d, skip, out),
                    _ => add_block::<C, 1>(t, xo, d, skip, out),
                }
                done = start + width;
            }
        }
    }
}

/// The exit terms of `B` consecutive offsets d.. (exit points xo..) added
/// to `out`, but for the first `skip` (already written).
#[inline(always)]
fn add_block<const C: usize, const B: usize>(
    t: &Tables,
    xo: usize,
    d: usize,
    skip: usize,
    out: &mut [f32],
) {
    let (k, stride) = (t.offsets, t.stride);
    let mut e = [[0.0f64; B]; C];
    for s in 0..t.terms {
        let u = &t.ut[s * stride + xo..][..B];
        let mut a = [0.0f64; B];
        for j in 0..B {
            a[j] = u[j] as f64;
        }
        let vs = &t.vd[s * C * k..(s + 1) * C * k];
        for (ch, e) in e.iter_mut().enumerate() {
            let v = &vs[ch * k + d..][..B];
            for j in 0..B {
                e[j] += a[j] * v[j];
            }
        }
    }
    for j in skip..B {
        let dst = &mut out[(d + j) * C..(d + j + 1) * C];
        for ch in 0..C {
            dst[ch] = (dst[ch] as f64 + e[ch][j]) as f32;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every value equals the sum written out from the definition, and
    /// is the bits of [`ExitTerms::value`]: windows narrower and wider than
    /// the grid (runs of exit points of every length the blocks cover:
    /// 1-3, 4-7, 8 and more), one to five channels.
    #[test]
    fn values_are_the_sum_over_terms_at_the_exit_point() {
        let cases = [
            (5, 7, 3, 5, 2, 3),
            (6, 30, 3, 21, 3, 16),
            (4, 10, 5, 13, 1, 4),
            (3, 3, 3, 21, 4, 5),
            (2, 6, 1, 11, 3, 1),
            (9, 12, 7, 9, 5, 2),
        ];
        let mut rng = crate::rng::SplitMix64(3);
        for (h, w, kh, kw, c, s) in cases {
            let shape = Shape { h, w, kh, kw, c };
            let (n, k, c) = ((h * w) as usize, (kh * kw) as usize, c as usize);
            let (h, w, kh, kw) = (h as i64, w as i64, kh as usize, kw as usize);
            let u: Vec<f32> = (0..n * s).map(|_| rng.next_unit() as f32 - 0.5).collect();
            let v: Vec<f32> = (0..s * k * c)
                .map(|_| rng.next_unit() as f32 - 0.5)
                .collect();
            let e = ExitTerms::new(&shape, s, u.clone(), v.clone()).unwrap();
            for row in 0..n {
                let before: Vec<f32> = (0..k * c).map(|_| rng.next_unit() as f32).collect();
                let mut out = before.clone();
                e.add_to_row(row, &mut out);
                let (iy, ix) = (row as i64 / w, row as i64 % w);
                for dy in 0..kh {
                    for dx in 0..kw {
                        for ch in 0..c {
                            let oy = iy + dy as i64 - (kh / 2) as i64;
                            let ox = ix + dx as i64 - (kw / 2) as i64;
                            let want: f64 = if (0..h).contains(&oy) && (0..w).contains(&ox) {
                                let xo = (oy * w + ox) as usize;
                                (0..s)
                                    .map(|t| {
                                        u[xo * s + t] as f64
                                            * v[t * k * c + (dy * kw + dx) * c + ch] as f64
                                    })
                                    .sum()
                            } else {
                                0.0
                            };
                            let at = (dy * kw + dx) * c + ch;
                            let got = out[at] as f64 - before[at] as f64;
                            assert!(
                                (got - want).abs() < 1e-6,
                                "{shape:?} row {row} {dy} {dx} {ch}: {got} {want}"
                            );
                            let one = (before[at] as f64 + e.value(row, dy, dx, ch)) as f32;
                            assert_eq!(
                                one, out[at],
                                "{shape:?} row {row}: value() is add_to_row's"
                            );
                        }
                    }
                }
            }
            // consecutive rows at once, from any row (groups end at a light
            // row's end and after GROUP rows): the bits of one at a time
            let before: Vec<f32> = (0..n * k * c).map(|_| rng.next_unit() as f32).collect();
            let mut one = before.clone();
            for (row, out) in one.chunks_exact_mut(k * c).enumerate() {
                e.add_to_row(row, out);
            }
            for first in [0, 1, n / 2, n - 1] {
                let mut many = before[first * k * c..].to_vec();
                e.add_to_rows(first, &mut many);
                assert!(many == one[first * k * c..], "{shape:?}: rows from {first}");
            }
        }
        let shape = Shape {
            h: 5,
            w: 7,
            kh: 3,
            kw: 5,
            c: 2,
        };
        let u = vec![0.0f32; 35 * 3];
        assert!(ExitTerms::new(&shape, 3, u, vec![0.0; 3]).is_none());
    }
}
