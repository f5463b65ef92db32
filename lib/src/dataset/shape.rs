//! The shape of an Rd dataset and how a `.npy` file lays it out: what every
//! reader, writer and stage of the pipeline agrees on.

use serde::{Deserialize, Serialize};

/// How a `.npy` file lays out Rd (docs/inputs.md).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Layout {
    /// `rd[iy, ix, dy, dx, c]`: offsets in a window around each light.
    #[default]
    Offset,
    /// `rd[iy, ix, yo, xo, c]`: the full matrix, one light per pixel; the
    /// window is cut while streaming (`--kernel`).
    Full,
}

/// Shape of an Rd dataset `rd[iy, ix, dy, dx, c]`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Shape {
    pub h: u64,
    pub w: u64,
    pub kh: u64,
    pub kw: u64,
    pub c: u64,
}

impl Shape {
    pub fn new(h: usize, w: usize, kh: usize, kw: usize, c: usize) -> Self {
        Shape {
            h: h as u64,
            w: w as u64,
            kh: kh as u64,
            kw: kw as u64,
            c: c as u64,
        }
    }
    /// Checks the constraints of docs/inputs.md.
    pub fn validate(&self) -> std::result::Result<(), String> {
        if self.h == 0 || self.w == 0 || self.kh == 0 || self.kw == 0 || self.c == 0 {
            return Err("every dimension must be at least 1".into());
        }
        if self.kh.is_multiple_of(2) || self.kw.is_multiple_of(2) {
            return Err(format!(
                "kernel {}x{} must have odd sides (the centre is xo = xi)",
                self.kh, self.kw
            ));
        }
        let row = self
            .kh
            .checked_mul(self.kw)
            .and_then(|k| k.checked_mul(self.c));
        match row {
            Some(r) if r <= (1u64 << 31) => {}
            _ => return Err("one row (KH*KW*C values) is larger than 2^31 values".into()),
        }
        if self.h.checked_mul(self.w).is_none_or(|n| n > (1u64 << 40)) {
            return Err("more than 2^40 rows".into());
        }
        Ok(())
    }
    /// Checks a full-matrix shape (H, W, H, W, C).
    pub fn validate_full(&self) -> std::result::Result<(), String> {
        if self.h == 0 || self.w == 0 || self.c == 0 {
            return Err("every dimension must be at least 1".into());
        }
        if self.kh != self.h || self.kw != self.w {
            return Err("a full-matrix dataset has shape (H, W, H, W, C)".into());
        }
        match self
            .h
            .checked_mul(self.w)
            .and_then(|n| n.checked_mul(self.c))
        {
            Some(r) if r <= (1u64 << 31) => Ok(()),
            _ => Err("one row (H*W*C values) is larger than 2^31 values".into()),
        }
    }
    /// Number of rows (illuminated points), H * W.
    pub fn rows(&self) -> usize {
        (self.h * self.w) as usize
    }
    /// Offsets per row, KH * KW.
    pub fn offsets(&self) -> usize {
        (self.kh * self.kw) as usize
    }
    pub fn channels(&self) -> usize {
        self.c as usize
    }
    /// Values per row, KH * KW * C.
    pub fn row_len(&self) -> usize {
        self.offsets() * self.channels()
    }
    /// All values, or `None` on overflow.
    pub fn element_count(&self) -> Option<u64> {
        self.h
            .checked_mul(self.w)?
            .checked_mul(self.kh)?
            .checked_mul(self.kw)?
            .checked_mul(self.c)
    }
    /// Bytes of the whole dataset as float32 (the "original size").
    pub fn f32_bytes(&self) -> u64 {
        self.element_count().unwrap_or(u64::MAX).saturating_mul(4)
    }
    pub fn as_array(&self) -> [u64; 5] {
        [self.h, self.w, self.kh, self.kw, self.c]
    }
    /// (iy, ix) of a row index.
    pub fn row_coords(&self, row: usize) -> (usize, usize) {
        (row / self.w as usize, row % self.w as usize)
    }
}

impl std::fmt::Display for Shape {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "({}, {}, {}, {}, {})",
            self.h, self.w, self.kh, self.kw, self.c
        )
    }
}
