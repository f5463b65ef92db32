//! Quantization of a factored model's sections: integer codes in place of
//! floats, and the lossless coding of those codes (format version 2).
//!
//! A quantized section holds integer *codes* q; the value a reader uses is
//! fixed by a formula of q and the header's steps ([`dequant`]), so every
//! reader computes the same f32 values and the model evaluates exactly as a
//! version-1 file holding those values would. How the steps are chosen
//! (an error budget, measured on the data) is the fitting pass's business
//! (`pipeline::quantize`), and what a file records of it is its header's
//! (`model::Quantization`); this module only maps values to codes and back
//! and codes them compactly ([`predict`]).

pub mod dequant;
pub mod predict;

pub use predict::Predictor;

/// Codes kept beside a quantized model's values, so that it is written
/// exactly as it was fitted (and a file read is written back to the same
/// bytes).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Codes {
    /// N: the row maxima's codes ([`dequant::row_max_code`]).
    pub row_max: Vec<u32>,
    /// N x T.
    pub f: Vec<i32>,
    /// T x K.
    pub h: Vec<i32>,
    /// N x C x (P+1).
    pub beta: Vec<i32>,
    /// With exit terms: N x S and S x K x C (empty without).
    pub exit_u: Vec<i32>,
    pub exit_v: Vec<i32>,
    /// N: each row's step exponent e_r (its f and beta steps are the
    /// file's times 2^-e_r); empty when every row's is 0.
    pub row_exp: Vec<u32>,
}

/// A quantized `peers` or `nmf` model's codes: w (C x N x K) and h
/// (C x K x D), as the values' layouts.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct NmfCodes {
    pub w: Vec<i32>,
    pub h: Vec<i32>,
}

impl Codes {
    pub fn resident_bytes(&self) -> u64 {
        ((self.row_max.len()
            + self.f.len()
            + self.h.len()
            + self.beta.len()
            + self.exit_u.len()
            + self.exit_v.len()
            + self.row_exp.len())
            * 4) as u64
    }
}

/// The default budget: quantization may add 2% to the model's MSE (1% to
/// its RMSE).
pub const DEFAULT_BUDGET: f64 = 0.02;

/// The mantissa bits a row maximum keeps.
pub const ROW_MAX_BITS: u32 = 8;

/// The largest step exponent of a row (its steps 2^-255 of the file's:
/// finer than any f32 value needs, since rows' maxima span at most 2^277
/// and a row's own steps stop at 2^-24 of its largest value).
pub const ROW_EXP_LIMIT: u32 = 255;

/// The largest code magnitude: steps never go below max|v| / 2^24 (finer
/// codes than f32 holds would only cost bytes), and codes saturate here.
pub const CODE_LIMIT: i64 = 1 << 30;
