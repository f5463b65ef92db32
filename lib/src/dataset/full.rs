//! The full-matrix layout read as an offset dataset: `rd[iy, ix, yo, xo, c]`
//! of shape (H, W, H, W, C) becomes `rd[iy, ix, dy, dx, c]` with
//! xo = xi + (dx - KW//2, dy - KH//2), zero outside the sample, while
//! streaming (the change of variables d = xo - xi of the paper's §4.1).
//!
//! Only the window is read of each full row: KH segments of KW * C values.

use super::{NpyDataset, RowSource, Shape};
use crate::error::{Error, Result, Setting};

/// A full-matrix dataset seen through a KH x KW window around each light.
pub struct FullWindow {
    full: NpyDataset,
    shape: Shape,
}

impl FullWindow {
    /// Wraps `full` (opened with [`super::Layout::Full`]) with an odd window.
    pub fn new(full: NpyDataset, kernel: (usize, usize)) -> Result<Self> {
        let f = full.shape();
        let shape = Shape::new(f.h as usize, f.w as usize, kernel.0, kernel.1, f.c as usize);
        shape.validate().map_err(|reason| Error::Option {
            option: Setting::Kernel,
            reason,
        })?;
        Ok(FullWindow { full, shape })
    }
}

impl RowSource for FullWindow {
    fn shape(&self) -> Shape {
        self.shape
    }
    fn name(&self) -> String {
        format!(
            "{} (full matrix, {}x{} window)",
            self.full.name(),
            self.shape.kh,
            self.shape.kw
        )
    }
    fn read_rows(&self, first: usize, out: &mut [f32]) -> Result<()> {
        let s = self.shape;
        let (h, w, c) = (s.h as i64, s.w as i64, s.channels());
        let (kh, kw) = (s.kh as i64, s.kw as i64);
        let size = self.full.dtype().size();
        let full_row = (h * w) as usize * c;
        for (i, row) in out.chunks_exact_mut(s.row_len()).enumerate() {
            let r = first + i;
            let (iy, ix) = s.row_coords(r);
            row.fill(0.0);
            // columns of the window that fall inside the sample
            let x0 = (ix as i64 - kw / 2).max(0);
            let x1 = (ix as i64 + kw / 2).min(w - 1);
            for dy in 0..kh {
                let oy = iy as i64 + dy - kh / 2;
                if oy < 0 || oy >= h || x0 > x1 {
                    continue;
                }
                let dx0 = (x0 - (ix as i64 - kw / 2)) as usize;
                let n = (x1 - x0 + 1) as usize * c;
                let dst = &mut row[(dy as usize * kw as usize + dx0) * c..][..n];
                let src =
                    self.full.data_offset() + (r * full_row + (oy * w + x0) as usize * c) * size;
                self.full.convert(src, dst).map_err(|(j, v)| {
                    self.full
                        .out_of_range(v, (iy, ix), (dy as usize, dx0 + j / c), j % c)
                })?;
            }
        }
        Ok(())
    }
    fn done_with(&self, first: usize, count: usize) {
        let full_row = self.shape.rows() * self.shape.channels() * self.full.dtype().size();
        self.full
            .release_bytes(self.full.data_offset() + first * full_row, count * full_row);
    }
    fn fingerprint(&self) -> Option<super::Fingerprint> {
        self.full.fingerprint()
    }
}
