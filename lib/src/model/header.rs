//! The JSON header of a `.sssf` file (docs/format.md lists every key).

use serde::{Deserialize, Serialize};

use crate::dataset::{Fingerprint, Shape};
use crate::preprocess::ShiftMode;
use crate::solve::SolverReport;

/// Accuracy of the stored model against the data it was fitted to,
/// measured by the fitting pass itself.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct FitStats {
    pub rmse: f64,
    pub psnr: f64,
    pub relative_rmse: f64,
    pub max_abs_err: f64,
    /// Largest value in the data (the PSNR peak).
    pub data_max: f64,
    /// Root mean square of the data.
    pub data_rms: f64,
    /// Rows whose channel mean has no positive value.
    pub zero_rows: u64,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Header {
    /// Always "sssf".
    pub format: String,
    /// "tucker": the paper's model.
    pub method: String,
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
/// (JSON has no infinity), 0 when there is no positive peak.
pub fn psnr(peak: f64, rmse: f64) -> f64 {
    if peak <= 0.0 {
        0.0
    } else if rmse <= peak * 1e-50 {
        999.0
    } else {
        (20.0 * (peak / rmse).log10()).min(999.0)
    }
}
