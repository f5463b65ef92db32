//! What a target search is asked for and reports: the target, the methods
//! and candidates it chooses among, and what it cost.

use std::path::Path;

use serde::Serialize;

use crate::error::{Error, Result, Setting};
use crate::model::{Method, Representation};
use crate::pipeline::CompressOptions;
use crate::pipeline::nmf_fit::{Baseline, NmfOptions};
use crate::pipeline::sweep::SampleRows;
use crate::render::RenderScene;

/// What a target search asks for.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Target {
    /// RMSE at most this.
    Rmse(f64),
    /// PSNR (dB) at least this.
    Psnr(f64),
    /// The PSNR (dB) of the file's render under the search's scene (see
    /// [`TargetOptions::scene`]) against the data's render, at least this.
    RenderPsnr(f64),
    /// File at most this many bytes.
    MaxBytes(u64),
}

impl Target {
    /// The setting it is, as errors name it.
    pub fn setting(self) -> Setting {
        match self {
            Target::Rmse(_) => Setting::TargetRmse,
            Target::Psnr(_) => Setting::TargetPsnr,
            Target::RenderPsnr(_) => Setting::TargetRenderPsnr,
            Target::MaxBytes(_) => Setting::MaxBytes,
        }
    }

    /// An error target (RMSE, PSNR or a render's PSNR), not a size.
    pub fn is_error(self) -> bool {
        !matches!(self, Target::MaxBytes(_))
    }

    /// The RMSE it allows: an RMSE target's own, a PSNR target's on data
    /// whose largest value is `peak` (where that is known); None for a
    /// render or size target.
    pub fn allowed_rmse(self, peak: Option<f64>) -> Option<f64> {
        match self {
            Target::Rmse(x) => Some(x),
            Target::Psnr(db) => peak.map(|p| p * 10f64.powf(-db / 20.0)),
            Target::RenderPsnr(_) | Target::MaxBytes(_) => None,
        }
    }
}

/// The tucker terms a search tries unless told otherwise: a superset of
/// `sweep`'s default grid (so a target that a default sweep shows
/// reachable is reached, at no more bytes), dense where a term matters
/// most.
pub const TARGET_TERMS: [usize; 16] = [1, 2, 3, 4, 5, 6, 7, 8, 10, 12, 15, 20, 25, 30, 35, 40];
/// The largest T a search tries unless told otherwise.
pub const TARGET_MAX_TERMS: usize = 40;
/// The largest P a search tries unless told otherwise (every P up to it).
pub const TARGET_MAX_DEGREE: usize = 7;

/// Plain NMF's ranks a search tries: where its few codes per light point
/// can make the smallest file (docs/results.md: ranks 1-4 beat the
/// quantized tucker file on the presets at their RMSE, from rank 8 up
/// tucker is as small or smaller), or, for a baseline alone, up to the
/// largest rank asked for.
pub const BASELINE_RANKS: [usize; 5] = [1, 2, 4, 8, 16];
/// The largest of [`BASELINE_RANKS`] tried beside tucker.
pub const RANKS_BESIDE_TUCKER: usize = 4;

/// What a search chooses among: the tucker model (with its exit terms),
/// and a baseline's ranks up to a largest.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Methods {
    pub tucker: bool,
    pub baseline: Option<(Baseline, usize)>,
}

impl Methods {
    /// No method named: tucker and nmf's low ranks; a method named: that
    /// method alone (a baseline's ranks up to `most`, default the largest
    /// of [`BASELINE_RANKS`]).
    pub fn of(method: Option<Method>, most: Option<usize>) -> Self {
        let most = most.unwrap_or(BASELINE_RANKS[BASELINE_RANKS.len() - 1]);
        let alone = |b| Some((b, most));
        match method {
            None => Methods {
                tucker: true,
                baseline: Some((Baseline::Nmf, most.min(RANKS_BESIDE_TUCKER))),
            },
            Some(Method::Tucker) => Methods {
                tucker: true,
                baseline: None,
            },
            Some(Method::Nmf) => Methods {
                tucker: false,
                baseline: alone(Baseline::Nmf),
            },
            Some(Method::Peers) => Methods {
                tucker: false,
                baseline: alone(Baseline::Peers),
            },
        }
    }

    /// The methods' names, as `methods_tried` lists them.
    pub fn names(&self) -> Vec<&'static str> {
        let mut names = Vec::new();
        if self.tucker {
            names.push("tucker");
        }
        if let Some((b, _)) = self.baseline {
            names.push(b.name());
        }
        names
    }
}

/// A search's options.
#[derive(Clone, Debug)]
pub struct TargetOptions {
    pub target: Target,
    /// The tucker model's options: `terms` and `degree` are the largest T
    /// and P tried, `quantize` the files' budget (None: f32 files);
    /// `exit_terms` is not read (see `exit_terms`).
    pub compress: CompressOptions,
    /// The T the sweep tries (every one at most `compress.terms`).
    pub terms: Vec<usize>,
    pub methods: Methods,
    /// A baseline fit's options (its method and rank are the search's).
    pub nmf: NmfOptions,
    /// Whether the search may add exit terms to the tucker model.
    pub exit_terms: bool,
    /// Whether an RMSE or PSNR target may be met by a correction layer over
    /// a small model (where that file is smaller, or no other meets it).
    pub correction: bool,
    /// The scene a render target renders (its name and the scene):
    /// [`TargetOptions::new`] takes the built-in `spot`.
    pub scene: (String, RenderScene),
    /// The rows the sweep measures its candidates on, where the choice is
    /// fitted again (quantized files, an RMSE, PSNR or size target): every
    /// row otherwise. [`TargetOptions::new`] takes [`SampleRows::Auto`].
    pub sweep_rows: SampleRows,
}

impl TargetOptions {
    /// The search a command line asks for: `terms` and `degree` the largest
    /// T and P tried (default [`TARGET_MAX_TERMS`], every T of
    /// [`TARGET_TERMS`], and [`TARGET_MAX_DEGREE`]; with `terms`, every T
    /// up to it), among the methods [`Methods::of`] names.
    pub fn new(
        target: Target,
        method: Option<Method>,
        (terms, degree): (Option<usize>, Option<usize>),
        compress: CompressOptions,
        nmf: NmfOptions,
    ) -> Self {
        TargetOptions {
            target,
            compress: CompressOptions {
                terms: terms.unwrap_or(TARGET_MAX_TERMS),
                degree: degree.unwrap_or(TARGET_MAX_DEGREE),
                ..compress
            },
            terms: match terms {
                Some(t) => (1..=t).collect(),
                None => TARGET_TERMS.to_vec(),
            },
            methods: Methods::of(method, terms),
            nmf,
            exit_terms: true,
            correction: true,
            scene: (
                "spot".into(),
                crate::render::measure::builtin("spot").expect("a built-in scene"),
            ),
            sweep_rows: SampleRows::Auto,
        }
    }
}

impl TargetOptions {
    /// What besides the tucker options decides a search's result, as a
    /// checkpoint's identity records it (`search`): the target, the T
    /// tried, the methods, exit terms, the scene and the baseline fit's
    /// options.
    pub fn identity(&self) -> serde_json::Value {
        let (name, value) = match self.target {
            Target::Rmse(x) => ("rmse", serde_json::json!(x)),
            Target::Psnr(x) => ("psnr", serde_json::json!(x)),
            Target::RenderPsnr(x) => ("render_psnr", serde_json::json!(x)),
            Target::MaxBytes(b) => ("max_bytes", serde_json::json!(b)),
        };
        let n = &self.nmf;
        serde_json::json!({
            "target": { name: value },
            "T": self.terms,
            "tucker": self.methods.tucker,
            "baseline": self.methods.baseline.map(|(b, most)| (b.name(), most)),
            "exit_terms": self.exit_terms,
            "correction": self.correction,
            "scene": self.scene.0,
            "scene_definition": format!("{:?}", self.scene.1),
            "sweep_rows": format!("{:?}", self.sweep_rows),
            "nmf": {
                "weight_exponent": n.weight_exponent,
                "tolerance": n.tolerance,
                "max_iterations": n.max_iterations,
                "inner": n.inner,
                "seed": n.seed,
            },
        })
    }
}

/// What a search cost and tried.
#[derive(Clone, Debug, Default)]
pub struct SearchStats {
    /// Passes over the data and bytes read, in all.
    pub passes: usize,
    pub bytes_read: u64,
    /// The tucker sweep's solver and pass seconds.
    pub solver_seconds: f64,
    pub sweep_seconds: f64,
    /// Rows the sweep measured its candidates on (every row, or a sample's:
    /// [`crate::pipeline::sweep::RowSample`]).
    pub sweep_rows: usize,
    /// Seconds of the tucker choice's fits without exit terms (quantizing
    /// or measuring the choice), of the fits with exit terms, and of the
    /// baseline's ranks and floors.
    pub choice_seconds: f64,
    pub exit_seconds: f64,
    pub baseline_seconds: f64,
    /// Seconds of the correction layer's candidate (its small model and
    /// layers), and its passes (the small model's, and one per layer
    /// built), whether or not its file was chosen.
    pub correction_seconds: f64,
    pub correction_passes: usize,
    /// The rows a correction layer was judged on before its model was
    /// built (target/layer_sample.rs), where it was.
    pub correction_sample_rows: Option<usize>,
    /// Tucker candidates swept, encoded for their size, measured exactly.
    pub candidates: usize,
    pub encoded: usize,
    pub measured: usize,
    /// Files with exit terms fitted, and those of them measured (a
    /// measuring pass each).
    pub exit_fits: usize,
    pub exit_measured: usize,
    /// The baseline's ranks fitted, with their RMSE and bytes.
    pub ranks_tried: Vec<RankTried>,
    /// The baseline's ranks not fitted: the data's spectrum says no file
    /// of that rank meets the target.
    pub ranks_ruled_out: Vec<RankRuledOut>,
    /// The baseline's ranks fitted to a sample of rows, with the RMSE of
    /// their sample files (target/sampled.rs).
    pub ranks_sampled: Vec<RankSampled>,
}

impl SearchStats {
    pub(super) fn add_tucker(&mut self, t: &SearchStats) {
        self.passes += t.passes;
        self.bytes_read += t.bytes_read;
        self.solver_seconds = t.solver_seconds;
        self.sweep_seconds = t.sweep_seconds;
        self.sweep_rows = t.sweep_rows;
        self.choice_seconds = t.choice_seconds;
        self.exit_seconds = t.exit_seconds;
        self.candidates = t.candidates;
        self.encoded = t.encoded;
        self.measured = t.measured;
        self.exit_fits = t.exit_fits;
        self.exit_measured = t.exit_measured;
    }

    pub(super) fn add_baseline(
        &mut self,
        seconds: f64,
        passes: usize,
        bytes_read: u64,
        (tried, ruled_out, sampled): (Vec<RankTried>, Vec<RankRuledOut>, Vec<RankSampled>),
    ) {
        self.baseline_seconds = seconds;
        self.passes += passes;
        self.bytes_read += bytes_read;
        self.ranks_tried = tried;
        self.ranks_ruled_out = ruled_out;
        self.ranks_sampled = sampled;
    }
}

/// The bytes `model`'s file takes (errors name the spill folder: the
/// search writes nothing else).
pub(super) fn size_of<M: Representation>(spill: &Path, model: &M) -> Result<u64> {
    model.encoded_len().map_err(|e| Error::io(spill, e))
}

/// A rank a search did not fit: the least RMSE (and the most PSNR) any
/// file of that rank can have, from the data's spectrum, misses the target.
#[derive(Clone, Debug, Serialize)]
pub struct RankRuledOut {
    #[serde(rename = "K")]
    pub rank: usize,
    pub rmse_at_least: f64,
    pub psnr_at_most: f64,
}

/// One rank a search judged on a sample of rows: the floor the sample's
/// spectrum puts under its RMSE (where the sample's floors were taken:
/// past the first rank), its sample file's RMSE (an estimate of the whole
/// file's; None where the floor alone ruled it out), and the sample's
/// rows.
#[derive(Clone, Debug, Serialize)]
pub struct RankSampled {
    #[serde(rename = "K")]
    pub rank: usize,
    pub rmse_floor: Option<f64>,
    pub rmse_estimate: Option<f64>,
    pub rows: usize,
}

/// One rank a search fitted: its RMSE and its file's bytes.
#[derive(Clone, Debug, Serialize)]
pub struct RankTried {
    #[serde(rename = "K")]
    pub rank: usize,
    pub rmse: f64,
    pub bytes: u64,
    /// Its render's PSNR, for a render target.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub render_psnr: Option<f64>,
}
