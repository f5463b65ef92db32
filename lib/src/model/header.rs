//! The JSON header of a `.sssf` file (docs/format.md lists every key).

use serde::{Deserialize, Serialize};

use crate::dataset::{Fingerprint, Shape};
use crate::preprocess::ShiftMode;
use crate::solve::SolverReport;

/// Accuracy of the stored model against the data it was fitted to,
/// measured by the fitting pass itself.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct FitStats {
    #[serde(deserialize_with = "f64_or_null")]
    pub rmse: f64,
    #[serde(deserialize_with = "f64_or_null")]
    pub psnr: f64,
    #[serde(deserialize_with = "f64_or_null")]
    pub relative_rmse: f64,
    #[serde(deserialize_with = "f64_or_null")]
    pub max_abs_err: f64,
    /// Largest value in the data (the PSNR peak).
    #[serde(deserialize_with = "f64_or_null")]
    pub data_max: f64,
    /// Root mean square of the data.
    #[serde(deserialize_with = "f64_or_null")]
    pub data_rms: f64,
    /// Rows whose channel mean has no positive value.
    pub zero_rows: u64,
}

/// A statistic as JSON stores it: a number, or `null` for a value JSON
/// cannot hold (NaN or infinite, which serde_json writes as `null`), read
/// back as NaN, so that every header written reads back.
pub fn f64_or_null<'de, D: serde::Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
    Ok(Option::<f64>::deserialize(d)?.unwrap_or(f64::NAN))
}

/// The representation a file holds.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Method {
    /// The paper's model: T Tucker terms of the aligned mean, degree-P
    /// colour polynomials.
    Tucker,
    /// Peers et al. 2006: NMF of the remainder after a homogeneous profile.
    Peers,
    /// Plain NMF of the data, rank K per channel.
    Nmf,
}

impl Method {
    pub fn name(self) -> &'static str {
        match self {
            Method::Tucker => "tucker",
            Method::Peers => "peers",
            Method::Nmf => "nmf",
        }
    }
}

impl std::fmt::Display for Method {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Header {
    /// Always "sssf".
    pub format: String,
    pub method: Method,
    /// [H, W, KH, KW, C].
    pub shape: [u64; 5],
    #[serde(rename = "T")]
    pub terms: usize,
    #[serde(rename = "P")]
    pub degree: usize,
    pub shift: ShiftMode,
    /// "chebyshev01": phi_p(x) = T_p(2x - 1).
    pub basis: String,
    pub solver: SolverReport,
    /// Passes over the data the whole compression made (solver + fit).
    pub passes: usize,
    pub input: Option<Fingerprint>,
    pub fit: FitStats,
    pub created_by: String,
    /// For methods `peers` and `nmf`: how the factorization was made
    /// (absent for `tucker`; `T` is then the rank per channel).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub nmf: Option<NmfInfo>,
    /// How the sections were quantized (format version 2): absent for a
    /// file of f32 sections (version 1).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub quantization: Option<Quantization>,
    /// tucker: S, the exit terms added to the Tucker terms
    /// ([`super::exit`]); absent for none (the paper's model).
    #[serde(default, skip_serializing_if = "is_zero")]
    pub exit_terms: usize,
    /// The correction layer (`compress --max-abs-error`): the residual after
    /// the model, quantized so that every decoded value lies within a
    /// bound of the data ([`super::correction`]); absent for none.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub correction: Option<CorrectionInfo>,
}

/// What a reader needs of a file's correction layer, and what it cost.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CorrectionInfo {
    /// ε: every decoded value lies within it of the data the file was
    /// fitted to (checked value by value by the pass that built the layer).
    pub max_abs_error: f64,
    /// The step of the codes: a decoded value is
    /// f32(model value + code x step), the sum in f64.
    pub step: f64,
    /// Rows of the light grid's row order per block (each block coded
    /// alone: random access decodes one).
    pub block_rows: u64,
    /// Bytes of the `corr_data` section (the blocks' frames, one after
    /// another).
    pub data_bytes: u64,
    /// Informational: values whose code is not 0, the largest code's
    /// magnitude, and the model's own error before the layer.
    pub nonzero: u64,
    pub max_code: u64,
    pub model_fit: FitStats,
}

/// How a non-negative factorization (`peers`, `nmf`) was fitted.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct NmfInfo {
    /// The loss's weight on offset d is profile(d)^weight_exponent:
    /// 0 for Peers et al.'s plain squared error of the remainder, 2 for the
    /// data's squared error (what RMSE measures).
    pub weight_exponent: f64,
    /// The homogeneous profile's radial bins (pixels), `peers` only.
    pub profile_bins: usize,
    /// HALS iterations (one pass over the data each) and whether the
    /// relative decrease of the loss fell below `tolerance` before
    /// `max_iterations`.
    pub iterations: usize,
    pub converged: bool,
    pub tolerance: f64,
    pub max_iterations: usize,
    pub seed: u64,
    /// The weighted loss after each iteration, relative to the first.
    pub loss_history: Vec<f64>,
}

impl Header {
    /// The header of a model of `method` fitted to `shape` from `input`,
    /// with everything a writer does not choose filled in: the format, the
    /// program that wrote it, the polynomial basis (Chebyshev for tucker,
    /// none for the baselines). `terms`, `degree`, `shift` and `nmf` are
    /// the writer's to set (as `Header { terms, ..Header::new(..) }`).
    pub fn new(
        method: Method,
        shape: Shape,
        input: Option<Fingerprint>,
        solver: SolverReport,
        passes: usize,
        fit: FitStats,
    ) -> Header {
        Header {
            format: "sssf".into(),
            method,
            shape: shape.as_array(),
            terms: 0,
            degree: 0,
            shift: ShiftMode::default(),
            basis: match method {
                Method::Tucker => "chebyshev01".into(),
                Method::Peers | Method::Nmf => "none".into(),
            },
            solver,
            passes,
            input,
            fit,
            created_by: format!("sssfactor {}", env!("CARGO_PKG_VERSION")),
            nmf: None,
            quantization: None,
            exit_terms: 0,
            correction: None,
        }
    }

    pub fn shape(&self) -> Shape {
        let [h, w, kh, kw, c] = self.shape;
        Shape { h, w, kh, kw, c }
    }
}

/// How close a model's values are to the data's: the figures every summary
/// reports, whoever measured them (the fitting pass into the header's
/// [`FitStats`], `eval` into its report, a target search of its choice).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct Accuracy {
    /// Over all entries (xi, d, channel).
    pub rmse: f64,
    /// dB, with the data's maximum as peak ([`psnr`]).
    pub psnr: f64,
    /// RMSE / RMS of the data.
    pub relative_rmse: f64,
    pub max_abs_err: f64,
}

/// A model file's size against the data's as float32.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct FileSize {
    /// `original_bytes` / `factored_bytes`.
    pub compression_ratio: f64,
    pub original_bytes: u64,
    pub factored_bytes: u64,
}

impl FileSize {
    pub fn new(original_bytes: u64, factored_bytes: u64) -> Self {
        FileSize {
            compression_ratio: original_bytes as f64 / factored_bytes.max(1) as f64,
            original_bytes,
            factored_bytes,
        }
    }
}

impl FitStats {
    /// The accuracy the header records.
    pub fn accuracy(&self) -> Accuracy {
        Accuracy {
            rmse: self.rmse,
            psnr: self.psnr,
            relative_rmse: self.relative_rmse,
            max_abs_err: self.max_abs_err,
        }
    }

    /// The header's record of a measured `accuracy`, with the data's
    /// maximum and RMS and the zero rows the fit found.
    pub fn measured(accuracy: Accuracy, data_max: f64, data_rms: f64, zero_rows: u64) -> Self {
        let Accuracy {
            rmse,
            psnr,
            relative_rmse,
            max_abs_err,
        } = accuracy;
        FitStats {
            rmse,
            psnr,
            relative_rmse,
            max_abs_err,
            data_max,
            data_rms,
            zero_rows,
        }
    }

    /// Statistics from the sums of one pass: squared error, squared data,
    /// data maximum, largest absolute error, number of entries.
    pub fn from_sums(
        sse: f64,
        sumsq: f64,
        data_max: f64,
        max_abs_err: f64,
        count: f64,
        zero_rows: u64,
    ) -> Self {
        let rmse = (sse / count).sqrt();
        let data_rms = (sumsq / count).sqrt();
        FitStats {
            rmse,
            psnr: psnr(data_max, rmse),
            relative_rmse: if data_rms > 0.0 { rmse / data_rms } else { 0.0 },
            max_abs_err,
            data_max,
            data_rms,
            zero_rows,
        }
    }
}

/// PSNR in dB with `peak` as the signal peak; capped at 999 dB for an exact fit
/// (JSON has no infinity), 0 when there is no positive peak, NaN when the
/// error is NaN (never a perfect score for an unmeasurable fit).
pub fn psnr(peak: f64, rmse: f64) -> f64 {
    if rmse.is_nan() || peak.is_nan() {
        f64::NAN
    } else if peak <= 0.0 {
        0.0
    } else if rmse <= peak * 1e-50 {
        999.0
    } else {
        (20.0 * (peak / rmse).log10()).min(999.0)
    }
}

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
        deserialize_with = "f64_or_null"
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
    #[serde(deserialize_with = "f64_or_null")]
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
    #[serde(deserialize_with = "f64_or_null")]
    pub rmse: f64,
    #[serde(deserialize_with = "f64_or_null")]
    pub psnr: f64,
    #[serde(deserialize_with = "f64_or_null")]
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
