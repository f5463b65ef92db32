//! Lossless coding of integer codes laid out on a grid (the light grid for
//! per-row sections): each code predicted from its already-coded
//! neighbours, the residual zigzag-coded into the narrowest unsigned type
//! that holds them all. zstd (the container's) then codes the residuals:
//! measured on the presets, it matched or beat an order-0 entropy coder per
//! column (it also finds the repeats of tiled materials), so no arithmetic
//! coder is needed.

use serde::{Deserialize, Serialize};

use crate::container::ElemType;

/// How a code is predicted from its neighbours on the grid: `a` the one to
/// the left, `b` the one above, `c` above-left (0 where the grid has none).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Predictor {
    /// 0: the codes themselves.
    #[default]
    None,
    /// a, or b in the first column.
    Left,
    /// a + b − c (the Lorenzo predictor).
    Lorenzo,
    /// The median edge detector of LOCO-I: min(a, b) if c ≥ max(a, b),
    /// max(a, b) if c ≤ min(a, b), else a + b − c.
    Med,
}

impl Predictor {
    pub const ALL: [Predictor; 4] = [
        Predictor::None,
        Predictor::Left,
        Predictor::Lorenzo,
        Predictor::Med,
    ];

    fn predict(self, a: i64, b: i64, c: i64, first_column: bool) -> i64 {
        match self {
            Predictor::None => 0,
            Predictor::Left if first_column => b,
            Predictor::Left => a,
            // wrapping: a forged file's residuals may overflow (its codes
            // are then refused); the same in debug and release builds
            Predictor::Lorenzo => a.wrapping_add(b).wrapping_sub(c),
            Predictor::Med => {
                if c >= a.max(b) {
                    a.min(b)
                } else if c <= a.min(b) {
                    a.max(b)
                } else {
                    a.wrapping_add(b).wrapping_sub(c)
                }
            }
        }
    }
}

/// A grid of `rows` x `cols` cells of `elems` codes each, row-major (cell
/// (i, j)'s codes at `(i * cols + j) * elems ..`); each code position is
/// predicted from the same position of the neighbouring cells.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Grid {
    pub rows: usize,
    pub cols: usize,
    pub elems: usize,
}

impl Grid {
    pub fn len(&self) -> usize {
        self.rows * self.cols * self.elems
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Calls `visit(index, left, above, above_left, first_column)` for
    /// every code in order, with the indices of its neighbours (None where
    /// the grid has none): cell by cell, without a division per code.
    /// Encoding reads them from the codes, decoding from the codes decoded
    /// so far (every neighbour comes earlier).
    #[inline(always)]
    fn walk(
        &self,
        mut visit: impl FnMut(usize, Option<usize>, Option<usize>, Option<usize>, bool),
    ) {
        let (w, e) = (self.cols, self.elems);
        for i in 0..self.rows {
            for j in 0..w {
                let here = (i * w + j) * e;
                for k in 0..e {
                    let at = here + k;
                    let left = (j > 0).then(|| at - e);
                    let above = (i > 0).then(|| at - w * e);
                    let diagonal = (i > 0 && j > 0).then(|| at - w * e - e);
                    visit(at, left, above, diagonal, j == 0);
                }
            }
        }
    }

    /// [`Grid::walk`] with the neighbours' values in `codes` (0 where the
    /// grid has none).
    #[inline(always)]
    fn for_each_neighbourhood(
        &self,
        codes: &[i64],
        mut visit: impl FnMut(usize, i64, i64, i64, bool),
    ) {
        let value = |i: Option<usize>| i.map_or(0, |i| codes[i]);
        self.walk(|at, l, u, d, first| visit(at, value(l), value(u), value(d), first));
    }

    /// The residual of each code under `p`, zigzag-coded, in order.
    fn residuals(&self, codes: &[i64], p: Predictor) -> Vec<u64> {
        let mut out = vec![0u64; codes.len()];
        self.for_each_neighbourhood(codes, |idx, a, b, c, first| {
            out[idx] = zigzag(codes[idx] - p.predict(a, b, c, first));
        });
        out
    }

    /// The bits (bit lengths of the zigzag residuals) each predictor of
    /// [`Predictor::ALL`] would cost, in one pass.
    fn costs(&self, codes: &[i64]) -> [u64; 4] {
        let mut bits = [0u64; 4];
        self.for_each_neighbourhood(codes, |idx, a, b, c, first| {
            for (n, p) in Predictor::ALL.into_iter().enumerate() {
                let z = zigzag(codes[idx] - p.predict(a, b, c, first));
                bits[n] += 64 - z.leading_zeros() as u64;
            }
        });
        bits
    }

    /// The codes whose residuals under `p` are `residuals`.
    fn codes(&self, residual: impl Fn(usize) -> u64, p: Predictor) -> Vec<i64> {
        let mut codes = vec![0i64; self.len()];
        self.walk(|at, l, u, d, first| {
            let value = |i: Option<usize>| i.map_or(0, |i| codes[i]);
            let prediction = p.predict(value(l), value(u), value(d), first);
            codes[at] = unzigzag(residual(at)).wrapping_add(prediction);
        });
        codes
    }
}

/// 2v for v ≥ 0, −2v − 1 below (docs/format.md).
pub(crate) fn zigzag(v: i64) -> u64 {
    ((v << 1) ^ (v >> 63)) as u64
}

pub(crate) fn unzigzag(z: u64) -> i64 {
    ((z >> 1) as i64) ^ -((z & 1) as i64)
}

/// Codes a section: the predictor whose residuals cost the fewest bits
/// (the sum of their bit lengths; first of [`Predictor::ALL`] on ties), the
/// residuals' element type, and their little-endian bytes.
pub fn encode(codes: &[i64], grid: Grid) -> (Predictor, ElemType, Vec<u8>) {
    assert_eq!(codes.len(), grid.len(), "codes fill the grid");
    let costs = grid.costs(codes);
    let p = Predictor::ALL
        .into_iter()
        .zip(costs)
        .min_by_key(|&(_, bits)| bits)
        .expect("predictors")
        .0;
    let residuals = grid.residuals(codes, p);
    let largest = residuals.iter().copied().max().unwrap_or(0);
    let (elem, bytes): (ElemType, Vec<u8>) = if largest <= u8::MAX as u64 {
        (ElemType::U8, residuals.iter().map(|&z| z as u8).collect())
    } else if largest <= u16::MAX as u64 {
        let b = residuals.iter().flat_map(|&z| (z as u16).to_le_bytes());
        (ElemType::U16, b.collect())
    } else if largest <= u32::MAX as u64 {
        let b = residuals.iter().flat_map(|&z| (z as u32).to_le_bytes());
        (ElemType::U32, b.collect())
    } else {
        let b = residuals.iter().flat_map(|&z| z.to_le_bytes());
        (ElemType::U64, b.collect())
    };
    (p, elem, bytes)
}

/// The codes of a section stored by [`encode`].
pub fn decode(bytes: &[u8], elem: ElemType, p: Predictor, grid: Grid) -> Vec<i64> {
    // the residuals read where they lie: no copy of them is made (a
    // section of u8 residuals would be 8 times its size as u64s)
    assert_eq!(
        bytes.len(),
        grid.len() * elem.size(),
        "one residual per code"
    );
    let word = |at: usize, n: usize| {
        let mut b = [0u8; 8];
        b[..n].copy_from_slice(&bytes[at * n..at * n + n]);
        u64::from_le_bytes(b)
    };
    match elem {
        ElemType::U8 => grid.codes(|at| bytes[at] as u64, p),
        ElemType::U16 => grid.codes(|at| word(at, 2), p),
        ElemType::U32 => grid.codes(|at| word(at, 4), p),
        ElemType::U64 => grid.codes(|at| word(at, 8), p),
        ElemType::F32 | ElemType::F64 => unreachable!("codes are integers"),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_predictor_round_trips() {
        let grid = Grid {
            rows: 5,
            cols: 7,
            elems: 3,
        };
        let mut rng = crate::rng::SplitMix64(7);
        let codes: Vec<i64> = (0..grid.len())
            .map(|i| (i as i64 % 11) * 1000 - 5000 + (rng.next_u64() % 50) as i64)
            .collect();
        for p in Predictor::ALL {
            let r = grid.residuals(&codes, p);
            assert_eq!(grid.codes(|at| r[at], p), codes, "{p:?}");
        }
        let (p, elem, bytes) = encode(&codes, grid);
        assert_eq!(decode(&bytes, elem, p, grid), codes);
        let extreme = vec![i32::MIN as i64, i32::MAX as i64, 0, i32::MIN as i64];
        let line = Grid {
            rows: 1,
            cols: 4,
            elems: 1,
        };
        let (p, elem, bytes) = encode(&extreme, line);
        assert_eq!(decode(&bytes, elem, p, line), extreme);
    }

    #[test]
    fn a_smooth_grid_is_predicted() {
        let grid = Grid {
            rows: 16,
            cols: 16,
            elems: 1,
        };
        let codes: Vec<i64> = (0..256)
            .map(|i| 1000 + (i / 16) * 3 + (i % 16) * 5)
            .collect();
        let (p, elem, _) = encode(&codes, grid);
        assert_eq!(p, Predictor::Lorenzo);
        assert_eq!(elem, ElemType::U16); // the first code, 1000, zigzags to 2000
    }
}
