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
    pub quantization: Option<crate::quant::Quantization>,
    /// tucker: S, the exit terms added to the Tucker terms
    /// ([`super::exit`]); absent for none (the paper's model).
    #[serde(default, skip_serializing_if = "is_zero")]
    pub exit_terms: usize,
}

fn is_zero(v: &usize) -> bool {
    *v == 0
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
        }
    }

    pub fn shape(&self) -> Shape {
        let [h, w, kh, kw, c] = self.shape;
        Shape { h, w, kh, kw, c }
    }
}

impl FitStats {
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
