//! The fitting pass's state ([`super::fit_pass`]): what it has produced
//! so far (each chunk absorbed in row order; the next attempt when a
//! quantized pass missed its budget), which round of fitting it is, and
//! its checkpoint record, written at each block's end and read back on
//! `--resume`.

use std::borrow::Cow;

use serde_json::json;

use super::CompressOptions;
use super::fit_rows::FitChunk;
use super::steps::{Quantizer, Steps};
use crate::checkpoint::{Array, Loaded, Record};
use crate::error::Result;
use crate::metrics::{ErrorSums, added_fraction};
use crate::model::{LimitedBy, Quantization};
use crate::quant::Codes;
use crate::solve::{AlignedOperator, Factors, RowCoefficients};

/// What the fitting pass has produced for rows `..next_row`.
pub(super) struct Output {
    pub(super) next_row: usize,
    /// Projected f (empty when the solver stored f).
    pub(super) f: Vec<f32>,
    pub(super) beta: Vec<f32>,
    pub(super) row_max: Vec<f32>,
    pub(super) row_shift: Vec<[u32; 2]>,
    pub(super) errors: ErrorSums,
    pub(super) errors0: ErrorSums,
    pub(super) zero_rows: u64,
    pub(super) codes: Codes,
    pub(super) extremes: [f64; 2],
    pub(super) refined: u64,
    pub(super) unmet: u64,
    /// Quantizing: the steps of this attempt, and the attempt (1, 2, ...).
    pub(super) quant: Option<(Steps, usize)>,
    /// With exit terms: p (N x S), the rows' errors projected onto v so
    /// far, and the sum of their squared errors squared.
    pub(super) exit: Option<ExitSums>,
}

/// The exit terms' projection made by the fitting pass.
#[derive(Clone, Debug)]
pub(super) struct ExitSums {
    /// The grid's width and S.
    pub(super) w: usize,
    pub(super) terms: usize,
    pub(super) p: Vec<f64>,
    pub(super) squares: f64,
}

impl Output {
    /// One chunk of the pass added, in row order.
    pub(super) fn absorb(&mut self, chunk: &FitChunk) {
        self.f.extend_from_slice(&chunk.f);
        self.beta.extend_from_slice(&chunk.beta);
        for a in &chunk.align {
            self.row_max.push(a.max);
            self.row_shift.push(a.shift);
        }
        self.errors.merge(&chunk.errors);
        self.errors0.merge(&chunk.errors0);
        self.codes.row_max.extend_from_slice(&chunk.codes.row_max);
        self.codes.f.extend_from_slice(&chunk.codes.f);
        self.codes.beta.extend_from_slice(&chunk.codes.beta);
        self.codes.row_exp.extend_from_slice(&chunk.codes.row_exp);
        for (e, c) in self.extremes.iter_mut().zip(chunk.extremes) {
            *e = e.max(c);
        }
        self.zero_rows += chunk.zero_rows;
        self.refined += chunk.refined;
        self.unmet += chunk.unmet;
        if let (Some(sums), Some(band)) = (self.exit.as_mut(), chunk.exit.as_ref()) {
            band.add_to(&mut sums.p, sums.w, sums.terms);
            sums.squares += band.squares;
        }
    }

    /// After a quantized pass over every row: None if it kept `budget` (or
    /// was not quantized), else the next attempt's steps, or Some(None)
    /// for f32 sections once [`MAX_ATTEMPTS`] passes have missed it (a
    /// file is never written over its budget).
    #[allow(clippy::option_option)]
    pub(super) fn next_attempt(&self, budget: Option<f64>) -> Option<Option<(Steps, usize)>> {
        let (steps, attempt) = self.quant.as_ref()?;
        let budget = budget.expect("quantizing");
        let added = added_fraction(&self.errors, &self.errors0);
        let saturated = steps.saturated(self.extremes);
        if !saturated && added <= budget {
            return None;
        }
        Some(if *attempt >= MAX_ATTEMPTS {
            None
        } else if saturated {
            // a code saturated (a row brighter than the sample's): steps
            // that hold it
            Some((steps.floored(self.extremes), attempt + 1))
        } else {
            // rows no step of their own could bring within the budget
            // (the shared h costs them): finer steps everywhere
            Some((steps.finer(), attempt + 1))
        })
    }

    /// The header's record of a quantized pass that kept `budget` with
    /// `q`'s steps at `attempt` (the exit stage adds its own figures).
    pub(super) fn record_of(
        &self,
        q: &Quantizer,
        budget: f64,
        attempt: usize,
        entries: u64,
    ) -> Quantization {
        Quantization {
            budget,
            f_step: q.steps.f,
            beta_step: q.steps.beta,
            h_steps: q.steps.h.clone(),
            row_max_bits: crate::quant::ROW_MAX_BITS,
            added_mse_fraction: added_fraction(&self.errors, &self.errors0),
            unquantized: self.errors0.stats(entries, self.zero_rows).into(),
            limited_by: if q.steps.precision_limited {
                LimitedBy::Precision
            } else {
                LimitedBy::Budget
            },
            attempts: attempt,
            sample_rows: q.steps.sample_rows,
            w_steps: Vec::new(),
            exit_u_step: 0.0,
            exit_v_steps: Vec::new(),
            exit_added_mse_fraction: 0.0,
            tucker_added_mse_fraction: None,
            rounds: 0,
            refined_rows: self.refined,
            unmet_rows: self.unmet,
        }
    }

    /// An empty output for `n` rows of `width` colour coefficients; with
    /// `exit` = (grid width, S), room for the exit terms' projection.
    pub(super) fn new(
        n: usize,
        width: usize,
        quant: Option<(Steps, usize)>,
        exit: Option<(usize, usize)>,
    ) -> Self {
        Output {
            exit: exit.map(|(w, terms)| ExitSums {
                w,
                terms,
                p: vec![0.0; n * terms],
                squares: 0.0,
            }),
            next_row: 0,
            f: Vec::new(),
            beta: Vec::with_capacity(n * width),
            row_max: Vec::with_capacity(n),
            row_shift: Vec::with_capacity(n),
            errors: ErrorSums::default(),
            errors0: ErrorSums::default(),
            zero_rows: 0,
            codes: Codes::default(),
            extremes: [0.0; 2],
            refined: 0,
            unmet: 0,
            quant,
        }
    }
}

/// Which fitting pass of a compression this is and the budget it fits
/// the Tucker terms' quantization to: with exit terms, a share of the
/// file's budget that the exit terms' gain decides, and a second round
/// where the first one's share proved too large (`pipeline::compress`);
/// None where the sections are f32.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Round {
    pub number: usize,
    pub budget: Option<f64>,
}

/// Fitting passes a quantized fit makes at most to meet its budget.
const MAX_ATTEMPTS: usize = 3;

fn sums(e: &ErrorSums) -> Vec<f64> {
    vec![e.sse, e.sumsq, e.data_max, e.max_abs_err]
}

fn sums_from(e: &[f64]) -> ErrorSums {
    ErrorSums {
        sse: e[0],
        sumsq: e[1],
        data_max: e[2],
        max_abs_err: e[3],
    }
}

/// i32 codes as the u32 bit patterns a checkpoint array holds, and back.
fn as_u32(v: &[i32]) -> Vec<u32> {
    v.iter().map(|&q| q as u32).collect()
}

fn as_i32(v: Vec<u32>) -> Vec<i32> {
    v.into_iter().map(|q| q as i32).collect()
}

fn f64_array(v: &[f64]) -> Array<'_> {
    Array::F64(Cow::Borrowed(v))
}

/// The fitting pass's record: the factors it works from and its output.
pub(super) fn record<'a>(factors: &'a Factors, out: &'a Output, round: Round) -> Record<'a> {
    let e = &out.errors;
    let mut arrays = vec![
        ("g", f64_array(&factors.g)),
        ("h", f64_array(&factors.h)),
        ("f", Array::F32(Cow::Borrowed(&out.f))),
        ("beta", Array::F32(Cow::Borrowed(&out.beta))),
        ("row_max", Array::F32(Cow::Borrowed(&out.row_max))),
        (
            "row_shift",
            Array::U32(Cow::Owned(
                out.row_shift.iter().flatten().copied().collect(),
            )),
        ),
        ("errors", Array::F64(Cow::Owned(sums(e)))),
    ];
    if let RowCoefficients::Stored(f) = &factors.coefficients {
        arrays.push(("f_stored", f64_array(f)));
    }
    if let Some(exit) = &out.exit {
        arrays.push(("exit_p", f64_array(&exit.p)));
        arrays.push(("exit_squares", Array::F64(Cow::Owned(vec![exit.squares]))));
    }
    let mut meta = json!({
        "next_row": out.next_row,
        "zero_rows": out.zero_rows,
        "stored": matches!(factors.coefficients, RowCoefficients::Stored(_)),
        "report": factors.report,
    });
    // null: f32 sections (not quantizing, or quantizing could not meet
    // its budget)
    meta["steps"] = serde_json::Value::Null;
    meta["round"] = json!(round);
    if let Some(exit) = &out.exit {
        meta["exit_w"] = json!(exit.w);
    }
    if let Some((steps, attempt)) = &out.quant {
        meta["refined"] = json!(out.refined);
        meta["unmet"] = json!(out.unmet);
        meta["steps"] = json!(steps);
        meta["attempt"] = json!(attempt);
        meta["extremes"] = json!(out.extremes);
        arrays.extend([
            ("errors0", Array::F64(Cow::Owned(sums(&out.errors0)))),
            (
                "codes_row_max",
                Array::U32(Cow::Borrowed(&out.codes.row_max)),
            ),
            ("codes_f", Array::U32(Cow::Owned(as_u32(&out.codes.f)))),
            (
                "codes_beta",
                Array::U32(Cow::Owned(as_u32(&out.codes.beta))),
            ),
            (
                "codes_row_exp",
                Array::U32(Cow::Borrowed(&out.codes.row_exp)),
            ),
        ]);
    }
    Record {
        stage: crate::checkpoint::Stage::Fit,
        meta,
        arrays,
    }
}

/// Reads a record of stage `fit`: the factors, and the output so far.
pub(super) fn load(
    mut r: Loaded,
    op: &AlignedOperator<'_>,
    opts: &CompressOptions,
    channels: usize,
) -> Result<(Factors, Output)> {
    let (n, k, t) = (op.rows(), op.cols(), opts.terms);
    let width = channels * (opts.degree + 1);
    let next_row = r.row("next_row", n, op.chunk_rows())?;
    let stored: bool = r.meta("stored")?;
    let factors = Factors {
        terms: t,
        rows: n,
        offsets: k,
        coefficients: if stored {
            RowCoefficients::Stored(r.f64s("f_stored", n * t)?)
        } else {
            RowCoefficients::Project
        },
        g: r.f64s("g", t)?,
        h: r.f64s("h", t * k)?,
        report: r.meta("report")?,
    };
    let e = r.f64s_or_infinite("errors", 4)?;
    let shifts = r.u32s("row_shift", next_row * 2)?;
    // a quantized fit's record has its steps, or null where quantizing
    // gave way to f32 sections
    let quant = match opts.quantize {
        None => None,
        Some(_) => match r.meta::<Option<Steps>>("steps")? {
            None => None,
            Some(steps) => {
                if steps.h.len() != t {
                    return Err(r.invalid(format!("{} h steps for T = {t}", steps.h.len())));
                }
                Some((steps, r.meta("attempt")?))
            }
        },
    };
    let quantized = quant.is_some();
    // with exit terms, the fitting pass projected onto v: p's shape
    let terms = opts.exit_terms.min(k * channels);
    let exit = match terms {
        0 => None,
        _ => {
            let w: usize = r.meta("exit_w")?;
            if w == 0 || n % w != 0 {
                return Err(r.invalid(format!("a grid {w} wide for {n} rows")));
            }
            Some((w, terms))
        }
    };
    let mut out = Output::new(n, width, quant, exit);
    if let Some(sums) = out.exit.as_mut() {
        sums.p = r.f64s("exit_p", n * sums.terms)?;
        sums.squares = r.f64s_or_infinite("exit_squares", 1)?[0];
    }
    out.next_row = next_row;
    out.f = r.f32s(
        "f",
        if stored && !quantized {
            0
        } else {
            next_row * t
        },
    )?;
    out.beta = r.f32s("beta", next_row * width)?;
    out.row_max = r.f32s("row_max", next_row)?;
    out.row_shift = shifts.chunks_exact(2).map(|s| [s[0], s[1]]).collect();
    out.errors = sums_from(&e);
    if quantized {
        out.extremes = r.meta("extremes")?;
        out.errors0 = sums_from(&r.f64s_or_infinite("errors0", 4)?);
        out.codes = Codes {
            row_max: r.u32s("codes_row_max", next_row)?,
            f: as_i32(r.u32s("codes_f", next_row * t)?),
            h: Vec::new(),
            beta: as_i32(r.u32s("codes_beta", next_row * width)?),
            row_exp: r.u32s("codes_row_exp", next_row)?,
            ..Default::default()
        };
        if let Some(i) = out
            .codes
            .row_exp
            .iter()
            .position(|&e| e > crate::quant::ROW_EXP_LIMIT)
        {
            return Err(r.invalid(format!("row {i}'s step exponent is out of range")));
        }
        out.refined = r.meta("refined")?;
        out.unmet = r.meta("unmet")?;
    }
    out.zero_rows = r.meta("zero_rows")?;
    Ok((factors, out))
}
