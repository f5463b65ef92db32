//! A run's identity: everything its result depends on. A checkpoint carries
//! the identity of the run that wrote it (as JSON: the checkpoint layer
//! stores it without knowing its type), and only a run with the same
//! identity may resume it; a refused resume names each field that differs
//! (`checkpoint::differences` of the two JSON values).
//! docs/checkpoints.md lists the keys. What it leaves out does not change
//! the result: the memory budget and the thread count.

use serde::Serialize;
use serde_json::Value;

use crate::capture::OnBadImage;
use crate::dataset::{Fingerprint, Layout, RowSource};
use crate::model::{Header, Method};
use crate::preprocess::ShiftMode;

/// What a run's result depends on.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Identity {
    /// The program version: results may change between versions.
    pub version: String,
    pub input: Input,
    /// [H, W, KH, KW, C] of the rows the run reads.
    pub shape: [u64; 5],
    /// The model and how it is fitted.
    #[serde(flatten)]
    pub model: ModelParams,
    /// How the input was read into rows.
    pub reading: Reading,
}

/// The input: a file's fingerprint, or the name of a source without a file
/// (synthetic data).
#[derive(Clone, Debug, PartialEq, Serialize)]
#[serde(untagged)]
pub enum Input {
    File(Fingerprint),
    Named { name: String },
}

/// The model a run builds, by method.
#[derive(Clone, Debug, PartialEq, Serialize)]
#[serde(tag = "method", rename_all = "lowercase")]
pub enum ModelParams {
    /// The paper's model: T terms, degree-P colour polynomials.
    Tucker {
        #[serde(rename = "T")]
        terms: usize,
        #[serde(rename = "P")]
        degree: usize,
        shift: ShiftMode,
        /// The quantization budget (a fraction of the MSE), or null: f32
        /// sections.
        quantize: Option<f64>,
        /// S, the exit terms fitted after the Tucker terms (0: none).
        #[serde(default, skip_serializing_if = "is_zero")]
        exit_terms: usize,
        /// ε of the correction layer, or none.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        max_abs_error: Option<f64>,
        /// A correction layer also tried over a small model.
        #[serde(default, skip_serializing_if = "is_false")]
        shrink_model: bool,
        #[serde(flatten)]
        solver: SolverParams,
    },
    /// Peers et al. 2006 and plain NMF: rank K per channel, fitted by HALS.
    Peers(NmfParams),
    Nmf(NmfParams),
}

/// The solver of a tucker run and the options it reads (resolved: never
/// `auto`, which depends on the budget).
#[derive(Clone, Debug, PartialEq, Serialize)]
#[serde(tag = "solver", rename_all = "lowercase")]
pub enum SolverParams {
    Gram,
    Rank1 {
        tolerance: f64,
        max_iterations: usize,
        seed: u64,
    },
    Krylov(BlockParams),
    Subspace(BlockParams),
}

/// What the block solvers (krylov, subspace) read.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct BlockParams {
    pub oversampling: usize,
    pub seed: u64,
    pub tolerance: f64,
    pub max_passes: usize,
}

/// What a HALS fit reads.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct NmfParams {
    #[serde(rename = "K")]
    pub rank: usize,
    pub weight_exponent: f64,
    pub tolerance: f64,
    pub max_iterations: usize,
    pub inner_sweeps: usize,
    pub seed: u64,
    /// The quantization budget, or null: f32 sections.
    pub quantize: Option<f64>,
    /// Whether ranks of 2 and more start on a sketch of the data.
    pub sketch: bool,
}

/// How the input was read into rows: filled in by whoever opened it.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct Reading {
    pub layout: Layout,
    /// The window cut from a full matrix or cropped from a capture.
    pub kernel: Option<(usize, usize)>,
    /// NaN and infinite values read as 0 rather than refused.
    pub nonfinite_as_zero: bool,
    /// Set when the rows come from a capture folder (converted into a
    /// working dataset, whose fingerprint is `input`).
    pub capture: Option<CaptureReading>,
    /// The input's modification time (ns since the epoch; for a capture
    /// folder, its manifest's): a rewritten input is another input.
    pub mtime_ns: u64,
}

/// A capture folder as read.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct CaptureReading {
    pub fingerprint: Fingerprint,
    pub on_bad_image: OnBadImage,
}

impl Input {
    /// The input of `source`.
    pub fn of(source: &dyn RowSource) -> Input {
        match source.fingerprint() {
            Some(f) => Input::File(f),
            None => Input::Named {
                name: source.name().to_string(),
            },
        }
    }
}

fn is_zero(v: &usize) -> bool {
    *v == 0
}

impl ModelParams {
    /// The method, as `.sssf` headers record it.
    pub fn method(&self) -> Method {
        match self {
            ModelParams::Tucker { .. } => Method::Tucker,
            ModelParams::Peers(_) => Method::Peers,
            ModelParams::Nmf(_) => Method::Nmf,
        }
    }
}

impl SolverParams {
    pub fn name(&self) -> &'static str {
        match self {
            SolverParams::Gram => "gram",
            SolverParams::Rank1 { .. } => "rank1",
            SolverParams::Krylov(_) => "krylov",
            SolverParams::Subspace(_) => "subspace",
        }
    }
}

impl Identity {
    /// As stored in a checkpoint's header.
    pub fn to_json(&self) -> Value {
        serde_json::to_value(self).expect("identities serialize")
    }

    /// Whether `saved` is this run's identity but for the input's
    /// modification time (a file's header records no time; its content
    /// fingerprint matched).
    pub fn same_run_but_mtime(&self, saved: &Value) -> bool {
        let mut now = self.to_json();
        now["reading"]["mtime_ns"] = saved["reading"]["mtime_ns"].clone();
        now == *saved
    }

    /// Whether a model file's header says this run made it: the same
    /// program version, input, shape, method and parameters. (Results are
    /// deterministic, so such a file is the one this run would write.)
    pub fn made(&self, h: &Header) -> bool {
        let version = h.created_by.strip_prefix("sssfactor ").unwrap_or("");
        let input = match (&self.input, &h.input) {
            (Input::File(a), Some(b)) => a == b,
            _ => false,
        };
        let params = match (&self.model, &h.nmf) {
            (
                ModelParams::Tucker {
                    terms,
                    degree,
                    shift,
                    quantize,
                    exit_terms,
                    max_abs_error,
                    solver,
                    ..
                },
                None,
            ) => {
                h.exit_terms == *exit_terms
                    && h.correction.as_ref().map(|c| c.max_abs_error) == *max_abs_error
                    && h.terms == *terms
                    && h.degree == *degree
                    && h.shift == *shift
                    && h.quantization.as_ref().map(|q| q.budget) == *quantize
                    && h.solver.name == solver.name()
            }
            (ModelParams::Peers(p) | ModelParams::Nmf(p), Some(n)) => {
                h.terms == p.rank
                    && n.weight_exponent == p.weight_exponent
                    && n.tolerance == p.tolerance
                    && n.max_iterations == p.max_iterations
                    && n.seed == p.seed
                    && h.quantization.as_ref().map(|q| q.budget) == p.quantize
            }
            _ => false,
        };
        version == self.version
            && input
            && h.shape == self.shape
            && h.method == self.model.method()
            && params
    }
}

fn is_false(v: &bool) -> bool {
    !*v
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    fn tucker(solver: SolverParams) -> Identity {
        Identity {
            version: "0.1.0".into(),
            input: Input::Named { name: "x".into() },
            shape: [4, 4, 3, 3, 3],
            model: ModelParams::Tucker {
                terms: 6,
                degree: 2,
                shift: ShiftMode::TwoD,
                quantize: Some(0.02),
                exit_terms: 0,
                max_abs_error: None,
                shrink_model: false,
                solver,
            },
            reading: Reading::default(),
        }
    }

    #[test]
    fn identities_are_flat_json_keyed_by_the_summary_names() {
        let id = tucker(SolverParams::Krylov(BlockParams {
            oversampling: 10,
            seed: 3,
            tolerance: 1e-9,
            max_passes: 30,
        }));
        let v = id.to_json();
        assert_eq!(v["method"], "tucker");
        assert_eq!(v["T"], 6);
        assert_eq!(v["P"], 2);
        assert_eq!(v["shift"], "2d");
        assert_eq!(v["quantize"], 0.02);
        assert_eq!(v["solver"], "krylov");
        assert_eq!(v["oversampling"], 10);
        assert_eq!(v["input"], json!({"name": "x"}));
        assert_eq!(v["reading"]["layout"], "offset");
        let gram = tucker(SolverParams::Gram);
        assert_eq!(
            crate::checkpoint::differences(&v, &gram.to_json()),
            vec![
                "max_passes: was 30, now \"(absent)\"",
                "oversampling: was 10, now \"(absent)\"",
                "seed: was 3, now \"(absent)\"",
                "solver: was \"krylov\", now \"gram\"",
                "tolerance: was 1e-9, now \"(absent)\"",
            ]
        );
        let mut later = v.clone();
        later["reading"]["mtime_ns"] = json!(99);
        assert!(id.same_run_but_mtime(&later));
        assert!(!gram.same_run_but_mtime(&later));
    }
}
