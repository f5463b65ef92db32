//! A model's arrays by name, and their sizes as stored: the plain records
//! the file codec, the quantized sections and every model type share.

use crate::quant::Codes;

/// The arrays of a [`Model`](super::Model), by name (their meaning is
/// [`Model`](super::Model)'s).
#[derive(Clone, Debug, Default)]
pub struct Parts {
    pub row_max: Vec<f32>,
    pub row_shift: Vec<[u32; 2]>,
    pub f: Vec<f32>,
    pub g: Vec<f64>,
    pub h: Vec<f32>,
    pub beta: Vec<f32>,
    /// A quantized model's codes (None for f32 sections).
    pub codes: Option<Codes>,
    /// The exit terms' u (N x S) and v (S x K x C), stored as f32 in both
    /// versions; empty for none.
    pub exit_u: Vec<f32>,
    pub exit_v: Vec<f32>,
}

#[derive(Clone, Debug, serde::Serialize)]
pub struct SectionSize {
    pub name: String,
    pub stored_bytes: u64,
    pub raw_bytes: u64,
    /// The stored element type: f32, f64, u32, or, for the codes of a
    /// quantized file, the residuals' u8, u16, u32 or u64.
    pub element: &'static str,
    /// A quantized section's predictor (docs/format.md).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub predictor: Option<crate::quant::Predictor>,
}
