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
    /// v as f64, offset- and channel-major: (d·C + c)·S + s.
    vt: Vec<f64>,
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
        let mut vt = vec![0.0f64; v.len()];
        for s in 0..terms {
            for (i, &x) in v[s * k * c..(s + 1) * k * c].iter().enumerate() {
                vt[i * terms + s] = x as f64;
            }
        }
        Some(ExitTerms {
            terms,
            u,
            v,
            vt,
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
        let u = &self.u[(oy * g.w + ox) as usize * s..][..s];
        let d = dy * g.kw as usize + dx;
        let v = &self.vt[(d * g.c + c) * s..][..s];
        let mut e = 0.0f64;
        for (a, b) in u.iter().zip(v) {
            e += *a as f64 * b;
        }
        e
    }

    /// Adds the exit terms to row `row`'s values `out` (`[dy][dx][c]`):
    /// each value becomes (value + E) rounded to f32, E summed in f64 over
    /// s in order (the operations of [`ExitTerms::value`]; the channels of
    /// an offset are summed side by side, so their chains overlap).
    pub fn add_to_row(&self, row: usize, out: &mut [f32]) {
        let g = self.geometry;
        let s = self.terms;
        if s == 0 {
            return;
        }
        match g.c {
            1 => self.add_lanes::<1>(row, out),
            2 => self.add_lanes::<2>(row, out),
            3 => self.add_lanes::<3>(row, out),
            4 => self.add_lanes::<4>(row, out),
            _ => self.add_any(row, out),
        }
    }

    /// [`ExitTerms::add_to_row`] for `C` channels, the sums in registers.
    fn add_lanes<const C: usize>(&self, row: usize, out: &mut [f32]) {
        let g = self.geometry;
        let s = self.terms;
        let (iy, ix) = (row as i64 / g.w, row as i64 % g.w);
        for dy in 0..g.kh {
            let oy = iy + dy - g.kh / 2;
            if oy < 0 || oy >= g.h {
                continue;
            }
            for dx in 0..g.kw {
                let ox = ix + dx - g.kw / 2;
                if ox < 0 || ox >= g.w {
                    continue;
                }
                let d = (dy * g.kw + dx) as usize;
                let u = &self.u[(oy * g.w + ox) as usize * s..][..s];
                let v = &self.vt[d * C * s..][..C * s];
                let mut e = [0.0f64; C];
                for (t, &a) in u.iter().enumerate() {
                    let a = a as f64;
                    for ch in 0..C {
                        e[ch] += a * v[ch * s + t];
                    }
                }
                let dst = &mut out[d * C..(d + 1) * C];
                for ch in 0..C {
                    dst[ch] = (dst[ch] as f64 + e[ch]) as f32;
                }
            }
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
        (self.u.len() * 4 + self.v.len() * 12) as u64
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every value equals the sum written out from the definition.
    #[test]
    fn values_are_the_sum_over_terms_at_the_exit_point() {
        let shape = Shape {
            h: 5,
            w: 7,
            kh: 3,
            kw: 5,
            c: 2,
        };
        let (n, k, c, s) = (35, 15, 2, 3);
        let mut rng = crate::rng::SplitMix64(3);
        let u: Vec<f32> = (0..n * s).map(|_| rng.next_unit() as f32 - 0.5).collect();
        let v: Vec<f32> = (0..s * k * c)
            .map(|_| rng.next_unit() as f32 - 0.5)
            .collect();
        let e = ExitTerms::new(&shape, s, u.clone(), v.clone()).unwrap();
        for row in 0..n {
            let mut out = vec![1.0f32; k * c];
            e.add_to_row(row, &mut out);
            let (iy, ix) = ((row / 7) as i64, (row % 7) as i64);
            for dy in 0..3 {
                for dx in 0..5 {
                    for ch in 0..c {
                        let (oy, ox) = (iy + dy as i64 - 1, ix + dx as i64 - 2);
                        let want: f64 = if (0..5).contains(&oy) && (0..7).contains(&ox) {
                            let xo = (oy * 7 + ox) as usize;
                            (0..s)
                                .map(|t| {
                                    u[xo * s + t] as f64
                                        * v[t * k * c + (dy * 5 + dx) * c + ch] as f64
                                })
                                .sum()
                        } else {
                            0.0
                        };
                        let got = out[(dy * 5 + dx) * c + ch] as f64 - 1.0;
                        assert!(
                            (got - want).abs() < 1e-6,
                            "row {row} {dy} {dx} {ch}: {got} {want}"
                        );
                        let one = (1.0 + e.value(row, dy, dx, ch)) as f32;
                        assert_eq!(one, out[(dy * 5 + dx) * c + ch], "value() is add_to_row's");
                    }
                }
            }
        }
        assert!(ExitTerms::new(&shape, s, u, vec![0.0; 3]).is_none());
    }
}
