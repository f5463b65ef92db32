//! What a compression is asked for: the model's size (T, P, exit terms),
//! the solver, the memory budget and the quantization budget, and how that
//! budget is shared between the Tucker terms and the exit terms.

use crate::budget;
use crate::dataset::Shape;
use crate::error::{Error, Result, Setting};
use crate::preprocess::ShiftMode;
use crate::solve::{BlockOptions, Solver, rank1};

/// Options of `compress`, with the defaults of the CLI but one: the
/// library writes f32 sections unless `quantize` asks (the CLI's default is
/// [`crate::quant::DEFAULT_BUDGET`]).
#[derive(Clone, Debug)]
pub struct CompressOptions {
    /// T, the number of Tucker terms.
    pub terms: usize,
    /// P, the degree of the colour polynomials.
    pub degree: usize,
    /// Bytes the whole computation may keep resident.
    pub mem_budget: u64,
    pub shift: ShiftMode,
    pub solver: Solver,
    pub rank1: rank1::Rank1Options,
    pub subspace: BlockOptions,
    /// The quantization budget: the fraction of the unquantized model's
    /// MSE that quantizing its sections may add (format version 2), or
    /// None for f32 sections (version 1).
    pub quantize: Option<f64>,
    /// S, exit terms fitted after the Tucker terms ([`super::exit_fit`]):
    /// 0 for the paper's model.
    pub exit_terms: usize,
    /// ε of a correction layer ([`super::correct`]): every decoded value
    /// within it of the data; None for the model alone.
    pub max_abs_error: Option<f64>,
    /// With `max_abs_error`: also build the layer over models of
    /// [`SMALL_BASE`] and [`TINY_BASE`] without exit terms, and keep the
    /// smallest file.
    pub shrink_model: bool,
}

/// (T, P) of the small model a correction layer is also tried over (exit
/// terms none): where blocks are predicted from their own rows, the model
/// serves only the rows with no neighbour in their block.
pub const SMALL_BASE: (usize, usize) = (2, 1);

/// The smallest model `--max-abs-error` also tries beneath its layer
/// (exit terms none): one term, one colour coefficient a channel. On the
/// path-traced chessboard at 1% to 0.1% of the peak its file was 3-15%
/// smaller than over [`SMALL_BASE`], on chessboard4 and marble at 0.1% and
/// 0.01% 8-10% (and 10-15% larger at 1% on marble and veined-marble, where
/// the choice keeps the other).
pub const TINY_BASE: (usize, usize) = (1, 0);

impl Default for CompressOptions {
    fn default() -> Self {
        CompressOptions {
            terms: 15,
            degree: 4,
            mem_budget: budget::DEFAULT_BUDGET,
            shift: ShiftMode::TwoD,
            solver: Solver::Auto,
            rank1: rank1::Rank1Options::default(),
            subspace: BlockOptions::default(),
            quantize: None,
            exit_terms: 0,
            max_abs_error: None,
            shrink_model: false,
        }
    }
}

impl CompressOptions {
    /// Bytes of the model being built for `shape`: f, the colour
    /// coefficients, maxima and shifts per row, and h (and, quantizing,
    /// the codes of all but the shifts beside them).
    pub fn model_bytes(&self, shape: &Shape) -> u64 {
        let (n, k, c) = (shape.rows() as u64, shape.offsets() as u64, shape.c);
        let (t, np) = (self.terms as u64, self.degree as u64 + 1);
        let values = n * (t * 4 + c * np * 4 + 12) + k * t * 16;
        match self.quantize {
            Some(_) => values + n * (t + c * np + 1) * 4 + k * t * 4,
            None => values,
        }
    }

    /// The solver this run uses (`auto` resolved) for data of `shape`.
    pub fn resolved_solver(&self, shape: &Shape) -> Solver {
        self.solver.resolve(
            shape.rows(),
            shape.offsets(),
            self.terms,
            self.model_bytes(shape),
            self.mem_budget,
            &self.subspace,
        )
    }

    pub(super) fn check(&self) -> Result<()> {
        let bad = |option, reason: &str| {
            Err(Error::Option {
                option,
                reason: reason.into(),
            })
        };
        if self.terms == 0 || self.terms > 10_000 {
            return bad(
                Setting::Terms,
                "the number of terms must be between 1 and 10000",
            );
        }
        if self.degree > 32 {
            return bad(Setting::Degree, "the polynomial degree must be at most 32");
        }
        if !(self.rank1.tolerance > 0.0 && self.rank1.tolerance < 1.0) {
            return bad(Setting::Tolerance, "must be in (0, 1)");
        }
        if self.subspace.oversampling > 1000 {
            return bad(Setting::Oversampling, "must be at most 1000");
        }
        if self.rank1.max_iterations == 0 {
            return bad(Setting::MaxIterations, "must be at least 1");
        }
        if let Some(b) = self.quantize
            && !(b > 0.0 && b <= 10.0)
        {
            return bad(
                Setting::Quantize,
                "the budget must be a fraction in (0, 10]",
            );
        }
        Ok(())
    }
}

/// The share of the file's budget that rounding the exit terms' u may
/// take; the Tucker terms' quantization takes the rest.
pub const EXIT_U_SHARE: f64 = 0.5;

/// The budget a file's Tucker terms are first quantized to when exit
/// terms will follow, for a file budget of `budget` (the first fitting
/// round of a compression with exit terms: docs/guarantees.md).
pub fn tucker_share(budget: f64) -> f64 {
    budget * (1.0 - EXIT_U_SHARE) * FIRST_EXIT_GAIN
}

/// The ratio of the final error (with exit terms) to the Tucker terms'
/// error that the first round assumes (the presets measure 0.3–0.6).
const FIRST_EXIT_GAIN: f64 = 0.5;
