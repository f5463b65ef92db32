//! What a baseline fit is asked for: the method, its rank, the loss's
//! weights, when to stop, and the quantization budget; and the sizes a fit
//! works with.

use serde::Serialize;

use crate::budget;
use crate::error::{Error, Result, Setting};
use crate::model::Method;

/// Which baseline.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Baseline {
    /// Peers et al. 2006: the remainder after a homogeneous profile.
    Peers,
    /// Plain NMF of the data.
    Nmf,
}

impl Baseline {
    pub fn name(self) -> &'static str {
        Method::from(self).name()
    }
}

impl From<Baseline> for Method {
    fn from(b: Baseline) -> Method {
        match b {
            Baseline::Peers => Method::Peers,
            Baseline::Nmf => Method::Nmf,
        }
    }
}

/// Options of a baseline fit.
#[derive(Clone, Debug)]
pub struct NmfOptions {
    pub method: Baseline,
    /// K, the rank per channel.
    pub rank: usize,
    /// `peers`: the loss weights offsets by profile^weight_exponent.
    pub weight_exponent: f64,
    pub tolerance: f64,
    pub max_iterations: usize,
    /// HALS sweeps per row (W) and per pass (H).
    pub inner: usize,
    pub seed: u64,
    pub mem_budget: u64,
    /// The setting K is, for errors ([`Setting::Rank`] unless the caller
    /// names its own).
    pub rank_setting: Setting,
    /// The quantization budget (a fraction of the MSE) of a quantized file,
    /// or None: f32 sections.
    pub quantize: Option<f64>,
    /// Ranks 2 and more: start the streamed iterations from HALS on a
    /// sketch of the data (module `sketch`; the budget must hold it beside
    /// the factors); false starts them from the mean row, as before
    /// 2026-12-24.
    pub sketch: bool,
}

impl Default for NmfOptions {
    fn default() -> Self {
        NmfOptions {
            method: Baseline::Peers,
            rank: 8,
            weight_exponent: 0.0,
            tolerance: 1e-4,
            max_iterations: 200,
            inner: 2,
            seed: 0,
            mem_budget: budget::DEFAULT_BUDGET,
            rank_setting: Setting::Rank,
            quantize: None,
            sketch: true,
        }
    }
}

/// How a baseline fit ran.
/// The sizes a fit works with: rows, offsets, channels, rank.
#[derive(Clone, Copy, Debug)]
pub(super) struct Dims {
    pub n: usize,
    pub kd: usize,
    pub c: usize,
    pub k: usize,
}

/// Refuses options no fit can run with, naming the option.
pub(super) fn check(opts: &NmfOptions) -> Result<()> {
    let bad = |option, reason: &str| {
        Err(Error::Option {
            option,
            reason: reason.into(),
        })
    };
    if opts.rank == 0 || opts.rank > 1000 {
        return bad(
            opts.rank_setting,
            "the rank per channel must be between 1 and 1000",
        );
    }
    if !(opts.tolerance > 0.0 && opts.tolerance < 1.0) {
        return bad(Setting::NmfTolerance, "must be in (0, 1)");
    }
    if opts.max_iterations == 0 {
        return bad(Setting::NmfIterations, "must be at least 1");
    }
    Ok(())
}
