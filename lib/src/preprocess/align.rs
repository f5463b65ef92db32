//! Alignment of a row: the channel mean is shifted cyclically so that its
//! maximum comes first, and divided by that maximum.
//!
//! Two shifts are offered. [`ShiftMode::TwoD`] (the default) rotates the
//! KH x KW window in both directions, so a response whose peak moved by
//! (sy, sx) keeps its 2-D shape; [`ShiftMode::Linear`] rotates the linearized
//! row as the paper describes, which also wraps columns into neighbouring
//! window rows. docs/method.md says why 2-D is the default.

use serde::{Deserialize, Serialize};

use crate::dataset::Shape;
use crate::error::{Error, Result};

#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ShiftMode {
    /// Rotate the window in y and x so the maximum lands at (0, 0).
    #[default]
    #[serde(rename = "2d")]
    TwoD,
    /// Rotate the linearized row (the paper's wording).
    Linear,
}

impl ShiftMode {
    /// The name the command line and the file header use: `2d`, `linear`.
    pub fn name(self) -> &'static str {
        match self {
            ShiftMode::TwoD => "2d",
            ShiftMode::Linear => "linear",
        }
    }
}

impl std::fmt::Display for ShiftMode {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// What alignment keeps of a row: its maximum and where it was.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct RowAlign {
    /// The maximum of the channel mean, rounded to f32; 0 marks a zero row
    /// (maximum <= 0), which is excluded from the fit and decodes as zeros.
    pub max: f32,
    /// (sy, sx): the offset of the maximum in the window.
    pub shift: [u32; 2],
}

impl RowAlign {
    pub fn is_zero(&self) -> bool {
        self.max <= 0.0
    }
}

/// mean[d] = (1/C) sum_c raw[d C + c], with C known at compile time so the
/// common cases (1 and 3 channels) unroll.
#[inline]
fn channel_mean<const C: usize>(raw: &[f32], mean: &mut [f64]) {
    let inv_c = 1.0 / C as f64;
    for (m, px) in mean.iter_mut().zip(raw.chunks_exact(C)) {
        let mut s = 0.0f64;
        for &v in px {
            s += v as f64;
        }
        *m = s * inv_c;
    }
}

/// The index of the first largest value of finite `v` (0 if empty): the
/// maximum in eight independent lanes, then its first position (a scan
/// keeping the first strict improvement waits on every comparison).
#[multiversion::multiversion(targets("x86_64+avx512f+avx512vl+avx2+fma", "x86_64+avx2+fma"))]
fn first_argmax(v: &[f64]) -> usize {
    let mut lanes = [f64::NEG_INFINITY; 8];
    let chunks = v.chunks_exact(8);
    let tail = chunks
        .remainder()
        .iter()
        .fold(f64::NEG_INFINITY, |a, &b| a.max(b));
    for c in chunks {
        for l in 0..8 {
            lanes[l] = lanes[l].max(c[l]);
        }
    }
    let max = lanes.iter().fold(tail, |a, &b| a.max(b));
    v.iter().position(|&x| x == max).unwrap_or(0)
}

/// The channel mean of every offset; compiled for wide registers where the
/// CPU has them (the same operations per element).
#[multiversion::multiversion(targets("x86_64+avx512f+avx512vl+avx2+fma", "x86_64+avx2+fma"))]
fn channel_means(raw: &[f32], c: usize, mean: &mut [f64]) {
    match c {
        1 => channel_mean::<1>(raw, mean),
        3 => channel_mean::<3>(raw, mean),
        _ => {
            let inv_c = 1.0 / c as f64;
            for (m, px) in mean.iter_mut().zip(raw.chunks_exact(c)) {
                *m = px.iter().map(|&v| v as f64).sum::<f64>() * inv_c;
            }
        }
    }
}

/// Aligns rows of a given shape.
#[derive(Clone, Copy, Debug)]
pub struct Aligner {
    kh: usize,
    kw: usize,
    channels: usize,
    mode: ShiftMode,
}

impl Aligner {
    pub fn new(shape: &Shape, mode: ShiftMode) -> Self {
        Aligner {
            kh: shape.kh as usize,
            kw: shape.kw as usize,
            channels: shape.channels(),
            mode,
        }
    }

    pub fn offsets(&self) -> usize {
        self.kh * self.kw
    }

    /// Aligns `raw` (one row, `[dy][dx][c]`) into `out` (KH*KW values) and
    /// returns its maximum and shift. `mean` is scratch of KH*KW values.
    /// A NaN or infinite value is an error naming row, offset and channel.
    pub fn align(
        &self,
        source_name: &dyn Fn() -> String,
        row: (usize, usize),
        raw: &[f32],
        mean: &mut [f64],
        out: &mut [f64],
    ) -> Result<RowAlign> {
        let c = self.channels;
        let all_finite = raw.iter().fold(true, |ok, v| ok & v.is_finite());
        channel_means(raw, c, mean);
        if !all_finite {
            let bad = raw
                .iter()
                .position(|v| !v.is_finite())
                .expect("a non-finite value");
            let d = bad / c;
            return Err(Error::BadValue {
                source_name: source_name(),
                what: format!(
                    "{} value",
                    if raw[bad].is_nan() { "NaN" } else { "infinite" }
                ),
                iy: row.0,
                ix: row.1,
                dy: d / self.kw,
                dx: d % self.kw,
                channel: bad % c,
            });
        }
        let best = first_argmax(mean);
        let max = mean[best] as f32;
        let shift = [(best / self.kw) as u32, (best % self.kw) as u32];
        if max <= 0.0 || !max.is_finite() {
            out.fill(0.0);
            return Ok(RowAlign { max: 0.0, shift });
        }
        let inv = 1.0 / max as f64;
        self.for_each_run(shift, |aligned, orig, len| {
            for (o, &m) in out[aligned..aligned + len]
                .iter_mut()
                .zip(&mean[orig..orig + len])
            {
                *o = m * inv;
            }
        });
        Ok(RowAlign { max, shift })
    }

    /// The aligned index of original offset `orig` (dy * KW + dx): the
    /// inverse of [`Aligner::for_each_run`] for one offset.
    #[inline]
    pub fn aligned_index(&self, shift: [u32; 2], orig: usize) -> usize {
        let (kh, kw) = (self.kh, self.kw);
        let (sy, sx) = (shift[0] as usize, shift[1] as usize);
        match self.mode {
            ShiftMode::TwoD => {
                let (dy, dx) = (orig / kw, orig % kw);
                ((dy + kh - sy) % kh) * kw + (dx + kw - sx) % kw
            }
            ShiftMode::Linear => (orig + kh * kw - (sy * kw + sx)) % (kh * kw),
        }
    }

    /// Calls `f(aligned_start, original_start, len)` for the runs of offsets
    /// that stay contiguous under the shift (two per window row in 2-D, two
    /// in all when linear), in aligned order: run `(a, o, len)` maps aligned
    /// offsets `a..a + len` to original offsets `o..o + len`.
    #[inline]
    pub fn for_each_run(&self, shift: [u32; 2], mut f: impl FnMut(usize, usize, usize)) {
        let (kh, kw) = (self.kh, self.kw);
        let (sy, sx) = (shift[0] as usize, shift[1] as usize);
        match self.mode {
            ShiftMode::TwoD => {
                for ay in 0..kh {
                    let base = ((ay + sy) % kh) * kw;
                    let k = ay * kw;
                    f(k, base + sx, kw - sx);
                    if sx > 0 {
                        f(k + kw - sx, base, sx);
                    }
                }
            }
            ShiftMode::Linear => {
                let m = sy * kw + sx;
                let n = kh * kw;
                f(0, m, n - m);
                if m > 0 {
                    f(n - m, 0, m);
                }
            }
        }
    }

    /// `raw` (one row, `[dy][dx][c]` with `channels` values per offset) in
    /// aligned order, each value times `scale`, into `out` (`[aligned][c]`).
    pub fn gather_scaled(
        &self,
        shift: [u32; 2],
        raw: &[f32],
        channels: usize,
        scale: f64,
        out: &mut [f64],
    ) {
        let c = channels;
        self.for_each_run(shift, |a, o, len| {
            let dst = &mut out[a * c..(a + len) * c];
            for (t, &v) in dst.iter_mut().zip(&raw[o * c..(o + len) * c]) {
                *t = v as f64 * scale;
            }
        });
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The lane maximum's first position is the first strict improvement
    /// of a plain scan, ties, signed zeros and all.
    #[test]
    fn first_argmax_is_the_first_largest() {
        let scan = |v: &[f64]| {
            let mut best = 0;
            for (i, &m) in v.iter().enumerate() {
                if m > v[best] {
                    best = i;
                }
            }
            best
        };
        let mut cases: Vec<Vec<f64>> = vec![
            vec![1.0],
            vec![-0.0, 0.0, -0.0],
            vec![0.0, -0.0],
            vec![2.0; 19],
            vec![-3.0, -1.0, -1.0, -2.0],
        ];
        for len in [7, 8, 9, 16, 961] {
            cases.push((0..len).map(|i| ((i * 37 % 23) as f64).sin()).collect());
            let mut ties: Vec<f64> = (0..len).map(|i| (i % 5) as f64).collect();
            ties[len - 1] = 4.0;
            cases.push(ties);
        }
        for v in &cases {
            assert_eq!(first_argmax(v), scan(v), "{v:?}");
        }
    }

    fn name() -> String {
        "test".into()
    }

    #[test]
    fn maximum_moves_first_and_becomes_one() {
        let shape = Shape::new(1, 1, 3, 3, 2);
        // channel mean: offset 5 (dy=1, dx=2) is the maximum, 4.0
        let mut raw = vec![0.0f32; 18];
        for d in 0..9 {
            raw[d * 2] = d as f32 * 0.25;
            raw[d * 2 + 1] = d as f32 * 0.25;
        }
        raw[10] = 3.0;
        raw[11] = 5.0;
        for mode in [ShiftMode::TwoD, ShiftMode::Linear] {
            let a = Aligner::new(&shape, mode);
            let (mut mean, mut out) = (vec![0.0; 9], vec![0.0; 9]);
            let r = a.align(&name, (0, 0), &raw, &mut mean, &mut out).unwrap();
            assert_eq!(r.max, 4.0);
            assert_eq!(r.shift, [1, 2]);
            assert_eq!(out[0], 1.0);
            // the runs move every value exactly once, in aligned order, to
            // where aligned_index (modular arithmetic per offset) puts it
            let mut runs = Vec::new();
            a.for_each_run(r.shift, |k, o, len| {
                runs.extend((0..len).map(|i| (k + i, o + i)))
            });
            let mut pairs: Vec<(usize, usize)> =
                (0..9).map(|o| (a.aligned_index(r.shift, o), o)).collect();
            pairs.sort();
            let aligned: Vec<usize> = pairs.iter().map(|p| p.0).collect();
            assert_eq!(aligned, (0..9).collect::<Vec<_>>(), "a permutation");
            assert_eq!(pairs, runs);
        }
    }

    #[test]
    fn non_finite_values_are_named() {
        let shape = Shape::new(1, 1, 3, 3, 3);
        let mut raw = vec![1.0f32; 27];
        raw[3 * 4 + 2] = f32::NAN; // offset 4 = (1,1), channel 2
        let a = Aligner::new(&shape, ShiftMode::TwoD);
        let (mut mean, mut out) = (vec![0.0; 9], vec![0.0; 9]);
        let e = a
            .align(&name, (7, 8), &raw, &mut mean, &mut out)
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("NaN")
                && e.contains("iy=7")
                && e.contains("dy=1, dx=1")
                && e.contains("channel 2"),
            "{e}"
        );
    }

    #[test]
    fn non_positive_rows_are_zero_rows() {
        let shape = Shape::new(1, 1, 1, 3, 1);
        let a = Aligner::new(&shape, ShiftMode::TwoD);
        let (mut mean, mut out) = (vec![0.0; 3], vec![9.0; 3]);
        let r = a
            .align(&name, (0, 0), &[-1.0, 0.0, -2.0], &mut mean, &mut out)
            .unwrap();
        assert!(r.is_zero());
        assert!(out.iter().all(|&v| v == 0.0));
    }
}
