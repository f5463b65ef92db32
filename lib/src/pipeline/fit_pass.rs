//! The fitting pass: the last pass of every compression. Per row, it takes
//! the factorization's coefficients (stored by the solver, or projected here
//! with one GEMM per chunk), reconstructs the normalized mean from exactly
//! the f32 values the file will hold, fits the colour coefficients, and
//! measures the stored model's error against the row.
//!
//! A quantized fit (format version 2) quantizes each row's coefficients
//! and maximum first, fits the colours against the mean *those* values
//! reconstruct, quantizes the colour coefficients, and measures the error
//! of exactly what the file will hold; it fits the unquantized row too, so
//! the cost of quantizing is measured, not estimated (the rows' work:
//! [`super::fit_rows`]). If it exceeds the budget (the steps were chosen
//! on a sample of rows: [`super::quantize`]), the pass is repeated with
//! finer steps; if a code saturated (a row brighter than any the sample
//! saw), with steps that hold it; if no steps keep the budget, the file
//! gets f32 sections (docs/guarantees.md). What the pass has produced so
//! far, its attempts and its checkpoint record: [`super::fit_state`].

use faer::MatRef;

use super::CompressOptions;
use super::exit_fit::{Projection, Projector};
use super::fit_rows::FitPass;
pub use super::fit_state::Round;
use super::fit_state::{Output, load, record};
use super::steps::Quantizer;
use crate::checkpoint::{Checkpointer, Loaded};
use crate::dataset::RowSource;
use crate::error::Result;
use crate::model::reconstruct::Terms;
use crate::model::{Header, Method, Model, Parts};
use crate::quant::Codes;
use crate::solve::{AlignedOperator, Factors, RowCoefficients};
use crate::stream::Step;

/// The factors of a checkpoint taken in the fitting pass, and the rest of
/// its record for [`fit_colours`].
pub fn resume_factors(
    r: Loaded,
    op: &AlignedOperator<'_>,
    opts: &CompressOptions,
    channels: usize,
) -> Result<(Factors, Resumed)> {
    let round: Round = r.meta("round")?;
    let (factors, out) = load(r, op, opts, channels)?;
    Ok((factors, Resumed(out, round)))
}

/// The output of an interrupted fitting pass, and its round.
pub struct Resumed(Output, Round);

impl Resumed {
    /// Which round of fitting the interrupted pass was.
    pub fn round(&self) -> Round {
        self.1
    }
}

/// Runs the fitting pass and assembles the model, checkpointing through
/// `ckpt`, continuing `resumed` if given; adds the seconds spent choosing
/// quantization steps (on a sample of rows, before the pass) to
/// `choose_seconds`. With `exit` (the exit terms' v, as the file will
/// hold it), the pass also projects every row's error onto v, as the exit
/// stage's projection pass would, and returns that projection.
#[allow(clippy::too_many_arguments)]
pub fn fit_colours(
    op: &AlignedOperator<'_>,
    factors: &Factors,
    opts: &CompressOptions,
    round: Round,
    source: &dyn RowSource,
    ckpt: &Checkpointer,
    resumed: Option<Resumed>,
    choose_seconds: &mut f64,
    exit: Option<Projector<'_>>,
) -> Result<(Model, Option<Projection>)> {
    let shape = source.shape();
    let (n, k, c, np, t) = (
        shape.rows(),
        shape.offsets(),
        shape.channels(),
        opts.degree + 1,
        opts.terms,
    );
    let work = RowWork::new(factors, k);
    let pass = FitPass {
        exit,
        ..work.pass(factors, *op.aligner(), (k, c, t), opts)
    };
    let exit_dims = exit.map(|p| (shape.w as usize, p.terms));
    let mut out = match resumed {
        Some(Resumed(out, _)) => {
            // its projection is onto this grid's exit points, or the
            // checkpoint is not this run's
            if out.exit.as_ref().map(|e| (e.w, e.terms)) != exit_dims {
                return Err(crate::error::Error::Checkpoint {
                    path: ckpt.path().map(Into::into).unwrap_or_default(),
                    reason: "its exit terms' projection is for another grid".into(),
                });
            }
            out
        }
        None => {
            let quant = match round.budget {
                Some(budget) => {
                    op.progress().stage("choosing quantization steps");
                    let steps = crate::timing::timed(choose_seconds, || {
                        super::quantize::choose(&pass, source, factors, budget, op.buffer_bytes())
                    })?;
                    Some((steps, 1))
                }
                None => None,
            };
            let out = Output::new(n, c * np, quant, exit_dims);
            // the factorization is a unit of its own
            ckpt.unit(op.counts(), || record(factors, &out, round))?;
            out
        }
    };
    op.progress().stage("colour regression");
    let budget = round.budget;
    let quantizer = loop {
        let quantizer = out
            .quant
            .as_ref()
            .map(|(steps, _)| Quantizer::new(steps.clone(), factors));
        let pass = FitPass {
            quant: quantizer.as_ref(),
            ..pass
        };
        op.pass_from(
            out.next_row,
            |chunk| pass.chunk(&chunk),
            |step| match step {
                Step::Chunk(chunk) => {
                    out.absorb(&chunk);
                    Ok(())
                }
                Step::BlockEnd { next_row } => {
                    out.next_row = next_row;
                    ckpt.unit(op.counts(), || record(factors, &out, round))
                }
            },
        )?;
        let Some(next) = out.next_attempt(budget) else {
            break quantizer;
        };
        out = Output::new(n, c * np, next, exit_dims);
        ckpt.unit(op.counts(), || record(factors, &out, round))?;
    };
    let entries = shape.element_count().unwrap_or(1);
    let fit = out.errors.stats(entries, out.zero_rows);
    let (quantization, codes, f, h) = match (quantizer, out.quant.as_ref()) {
        (Some(q), Some(&(_, attempt))) => {
            let info = out.record_of(&q, budget.expect("quantizing"), attempt, entries);
            let mut codes = Codes {
                h: q.h_codes,
                ..out.codes
            };
            if out.refined == 0 {
                codes.row_exp = Vec::new();
            }
            (Some(info), Some(codes), out.f, q.h)
        }
        _ => (None, None, work.stored.unwrap_or(out.f), work.h32),
    };
    let header = Header {
        terms: t,
        degree: opts.degree,
        shift: opts.shift,
        quantization,
        ..Header::new(
            Method::Tucker,
            shape,
            source.fingerprint(),
            factors.report.clone(),
            op.passes(),
            fit,
        )
    };
    let projection = out.exit.map(|sums| Projection {
        p: sums.p,
        paper: out.errors,
        row_sq: sums.squares,
    });
    let model = Model::from_parts(
        header,
        Parts {
            row_max: out.row_max,
            row_shift: out.row_shift,
            f,
            g: factors.g.clone(),
            h,
            beta: out.beta,
            codes,
            ..Default::default()
        },
    )?;
    Ok((model, projection))
}

/// What the row work of a fitting pass shares, made from the factors
/// once: f as the solver stored it (or None: projected per chunk), h in
/// f32 as the file holds it, the terms the mean is built from, and 1/g.
pub(super) struct RowWork {
    pub stored: Option<Vec<f32>>,
    pub h32: Vec<f32>,
    terms: Terms,
    inv_g: Vec<f64>,
}

impl RowWork {
    pub fn new(factors: &Factors, offsets: usize) -> Self {
        let stored = match &factors.coefficients {
            RowCoefficients::Stored(f) => Some(f.iter().map(|&x| x as f32).collect()),
            RowCoefficients::Project => None,
        };
        let h32: Vec<f32> = factors.h.iter().map(|&x| x as f32).collect();
        let terms = Terms::new(factors.terms, offsets, &h32, &factors.g);
        let inv_g = factors
            .g
            .iter()
            .map(|&g| if g > 0.0 { 1.0 / g } else { 0.0 })
            .collect();
        RowWork {
            stored,
            h32,
            terms,
            inv_g,
        }
    }

    /// The unquantized row work of a fitting pass with `opts` over rows
    /// of `dims` (offsets, channels, terms).
    pub fn pass<'a>(
        &'a self,
        factors: &'a Factors,
        aligner: crate::preprocess::Aligner,
        dims: (usize, usize, usize),
        opts: &CompressOptions,
    ) -> FitPass<'a> {
        FitPass {
            terms: &self.terms,
            inv_g: &self.inv_g,
            h: MatRef::from_row_major_slice(&factors.h, factors.terms, dims.0),
            aligner,
            stored: self.stored.as_deref(),
            dims,
            degree: opts.degree,
            quant: None,
            // each row's bound is the file's budget (with exit terms the
            // Tucker terms' own share is smaller: `round.budget`)
            budget: opts.quantize.unwrap_or(0.0),
            per_row: false,
            keep_recon: false,
            exit: None,
        }
    }
}
