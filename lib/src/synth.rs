//! A small procedural heterogeneous material, computed row by row: the
//! built-in default dataset of `sssfactor demo`, and a dataset of any size
//! for benchmarks and tests (it is a [`RowSource`], so it never needs memory
//! beyond the row being computed). The simulator issue brings physically
//! based scenes; this is a deliberately simple stand-in.
//!
//! Rd_c(xi, xo) = sqrt(a_c(xi) a_c(xo)) exp(-r / l) / (2 pi l^2), with
//! l = (l_c(xi) + l_c(xo)) / 2 and r = |xo - xi| in pixels: an exponential
//! falloff whose albedo a_c and length l_c follow the material under each
//! point, zero outside the sample.

use crate::dataset::{RowSource, Shape};
use crate::error::Result;

/// Per-channel albedo and falloff length (pixels) of a material.
#[derive(Clone, Copy, Debug)]
pub struct Material {
    pub albedo: [f64; 3],
    pub length: [f64; 3],
}

/// A bright, long-scattering material (marble-like).
pub const LIGHT: Material = Material {
    albedo: [0.83, 0.79, 0.75],
    length: [2.6, 1.9, 1.4],
};
/// A dark, short-scattering material (a vein).
pub const DARK: Material = Material {
    albedo: [0.42, 0.25, 0.16],
    length: [1.2, 0.9, 0.7],
};

/// Which material sits where.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Pattern {
    Uniform,
    /// n x n cells alternating LIGHT and DARK.
    Chessboard(usize),
    /// Diagonal dark veins of the given period (pixels).
    Veins(f64),
}

/// The procedural dataset.
#[derive(Clone, Debug)]
pub struct Synthetic {
    shape: Shape,
    layout: Pattern,
}

impl Synthetic {
    /// `channels` may be any number: channel c uses the RGB parameters of c % 3.
    pub fn new(
        grid: (usize, usize),
        kernel: (usize, usize),
        channels: usize,
        layout: Pattern,
    ) -> Self {
        Synthetic {
            shape: Shape::new(grid.0, grid.1, kernel.0, kernel.1, channels),
            layout,
        }
    }

    /// The demo's default: 48 x 48 points, 15 x 15 kernel, RGB, 4 x 4 chessboard.
    pub fn demo() -> Self {
        Synthetic::new((48, 48), (15, 15), 3, Pattern::Chessboard(4))
    }

    fn material(&self, y: usize, x: usize) -> &'static Material {
        match self.layout {
            Pattern::Uniform => &LIGHT,
            Pattern::Chessboard(n) => {
                let cy = y * n / self.shape.h as usize;
                let cx = x * n / self.shape.w as usize;
                if (cy + cx).is_multiple_of(2) {
                    &LIGHT
                } else {
                    &DARK
                }
            }
            Pattern::Veins(period) => {
                let t = ((x as f64 + 0.6 * y as f64) / period).fract();
                if t < 0.2 { &DARK } else { &LIGHT }
            }
        }
    }

    /// Computes one row.
    pub fn row(&self, row: usize, out: &mut [f32]) {
        let s = &self.shape;
        let (kh, kw, nc) = (s.kh as i64, s.kw as i64, s.channels());
        let (iy, ix) = s.row_coords(row);
        let mi = self.material(iy, ix);
        for dy in 0..kh {
            for dx in 0..kw {
                let oy = iy as i64 + dy - kh / 2;
                let ox = ix as i64 + dx - kw / 2;
                let base = ((dy * kw + dx) as usize) * nc;
                if oy < 0 || ox < 0 || oy >= s.h as i64 || ox >= s.w as i64 {
                    out[base..base + nc].fill(0.0);
                    continue;
                }
                let mo = self.material(oy as usize, ox as usize);
                let r = (((dy - kh / 2).pow(2) + (dx - kw / 2).pow(2)) as f64).sqrt();
                for c in 0..nc {
                    let ch = c % 3;
                    let l = 0.5 * (mi.length[ch] + mo.length[ch]);
                    let a = (mi.albedo[ch] * mo.albedo[ch]).sqrt();
                    out[base + c] =
                        (a * (-r / l).exp() / (2.0 * std::f64::consts::PI * l * l)) as f32;
                }
            }
        }
    }
}

impl RowSource for Synthetic {
    fn shape(&self) -> Shape {
        self.shape
    }
    fn name(&self) -> String {
        format!("<synthetic {:?} {}>", self.layout, self.shape)
    }
    fn read_rows(&self, first: usize, out: &mut [f32]) -> Result<()> {
        let len = self.shape.row_len();
        for (i, r) in out.chunks_exact_mut(len).enumerate() {
            self.row(first + i, r);
        }
        Ok(())
    }
}
