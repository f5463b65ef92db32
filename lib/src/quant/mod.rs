//! Quantization of a factored model's sections: integer codes in place of
//! floats, and the lossless coding of those codes (format version 2).
//!
//! A quantized section holds integer *codes* q; the value a reader uses is
//! fixed by a formula of q and the header's steps ([`dequant`]), so every
//! reader computes the same f32 values and the model evaluates exactly as a
//! version-1 file holding those values would. How the steps are chosen
//! (an error budget, measured on the data) is the fitting pass's business
//! (`pipeline::quantize`); this module only maps values to codes and back
//! and codes them compactly ([`predict`]).

pub mod dequant;
pub mod predict;

use serde::{Deserialize, Serialize};

use crate::model::FitStats;
pub use predict::Predictor;

/// How a quantized file was quantized: the steps its readers need, and what
/// quantizing cost, measured by the fitting pass.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Quantization {
    /// The fraction of the unquantized model's mean squared error that
    /// quantization was allowed to add.
    pub budget: f64,
    /// tucker: step of the codes of `f`, in Rd units: the term
    /// coefficient g_j f_j(x_r) times the row's maximum (see
    /// docs/format.md).
    #[serde(default, skip_serializing_if = "is_zero")]
    pub f_step: f64,
    /// tucker: step of the codes of `beta`, in Rd units: beta times the
    /// row's maximum.
    #[serde(default, skip_serializing_if = "is_zero")]
    pub beta_step: f64,
    /// Step of the codes of each term's `h`: T values (tucker), or C x K
    /// (peers, nmf: channel c, term k at c·K + k).
    pub h_steps: Vec<f64>,
    /// tucker: mantissa bits a row maximum keeps (of f32's 23).
    #[serde(default, skip_serializing_if = "is_zero")]
    pub row_max_bits: u32,
    /// peers, nmf: step of the codes of `w`, per channel and term (C x K).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub w_steps: Vec<f64>,
    /// tucker with exit terms: the step of the codes of `exit_u` (one for
    /// every term: the terms' v are orthonormal, so a unit of u costs the
    /// same in each)...
    #[serde(default, skip_serializing_if = "is_zero")]
    pub exit_u_step: f64,
    /// ...and of `exit_v`, per term (S).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub exit_v_steps: Vec<f64>,
    /// (MSE with the exit terms' u quantized) / (MSE with u unquantized) −
    /// 1, from each exit point's least-squares residual (exact in exact
    /// arithmetic: u is the least-squares solution, so rounding it adds
    /// δuᵀ G δu).
    #[serde(
        default,
        skip_serializing_if = "is_zero",
        deserialize_with = "crate::model::f64_or_null"
    )]
    pub exit_added_mse_fraction: f64,
    /// The error the same fit has with unquantized f32 sections, measured
    /// in the same pass: `fit` is after quantization. With exit terms,
    /// of the whole model, estimated from the Tucker terms' and the exit
    /// terms' measured additions (`pipeline::exit_fit`).
    pub unquantized: Unquantized,
    /// With exit terms: what quantizing added to the Tucker terms' own
    /// error (`added_mse_fraction` is then the whole model's).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub tucker_added_mse_fraction: Option<f64>,
    /// (MSE after quantization) / (MSE without) − 1, measured (always
    /// finite in a file this build writes; read as NaN where an older one
    /// wrote null).
    #[serde(deserialize_with = "crate::model::f64_or_null")]
    pub added_mse_fraction: f64,
    /// What set the steps.
    pub limited_by: LimitedBy,
    /// Fitting passes made to meet the budget (1 unless the first choice of
    /// steps, made on a sample of rows, added more than the budget).
    pub attempts: usize,
    /// Rows of the sample the steps were chosen on.
    pub sample_rows: usize,
    /// tucker: rows whose f and beta codes use a finer step than the
    /// file's, s · 2^-e_r (their exponents e_r are the `row_exp` section,
    /// present exactly when this is not 0): rows that would otherwise
    /// have lost more than the budget of their own error.
    #[serde(default, skip_serializing_if = "is_zero")]
    pub refined_rows: u64,
    /// tucker: rows that no finer step of their own brought within their
    /// own bound (docs/guarantees.md), informational.
    #[serde(default, skip_serializing_if = "is_zero")]
    pub unmet_rows: u64,
    /// With exit terms: the fitting rounds made to keep the whole model's
    /// budget (2 when the first round's share for the Tucker terms proved
    /// too large; docs/guarantees.md).
    #[serde(default, skip_serializing_if = "is_zero")]
    pub rounds: usize,
}

/// The accuracy of a quantized model's fit without quantization: the
/// figures the budget is a fraction of. A tucker fit measures it from each
/// row's least-squares residual (the error of the f32 colour coefficients
/// in exact arithmetic, equal to the f32 file's `fit` to rounding:
/// reconstructing every row a second time would cost a fifth of the
/// fitting pass); peers and nmf from the reconstruction.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Unquantized {
    #[serde(deserialize_with = "crate::model::f64_or_null")]
    pub rmse: f64,
    #[serde(deserialize_with = "crate::model::f64_or_null")]
    pub psnr: f64,
    #[serde(deserialize_with = "crate::model::f64_or_null")]
    pub relative_rmse: f64,
}

impl From<FitStats> for Unquantized {
    fn from(s: FitStats) -> Self {
        Unquantized {
            rmse: s.rmse,
            psnr: s.psnr,
            relative_rmse: s.relative_rmse,
        }
    }
}

fn is_zero<T: Default + PartialEq>(v: &T) -> bool {
    *v == T::default()
}

/// What set a quantized file's steps.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum LimitedBy {
    /// The error budget.
    Budget,
    /// f32 precision: no step may be finer (the model was exact to
    /// rounding, so a fraction of its error cannot be met).
    Precision,
}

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
