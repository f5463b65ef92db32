//! Measuring a model with exit terms, or leaving that to the search that
//! asked for it: the measuring pass (stage 4 of the parent module), and
//! the prediction that decides a search's candidate without it
//! ([`super::Request::decided_near`]).

use crate::dataset::RowSource;
use crate::error::Result;
use crate::model::{FitStats, Model};
use crate::pipeline::evaluate;
use crate::progress::Progress;

/// A model with exit terms whose figures are the projection's prediction
/// (its `max_abs_err` NaN), left unmeasured because the prediction put it
/// clearly on one side of a search's target ([`super::Request::decided_near`]):
/// what [`finish`] needs to measure it as [`super::fit_with`] would have, so
/// that the file it makes is the one `compress` writes.
#[derive(Clone, Debug, serde::Serialize, serde::Deserialize)]
pub struct Pending {
    /// The paper's model's header (its file, were the exit terms not to
    /// lower its error after all).
    pub(super) header: crate::model::Header,
    /// The model's quantization record with its exit terms' steps, before
    /// the figures for the whole model restate it.
    pub(super) quantization: Option<crate::model::Quantization>,
    pub(super) paper_rmse: f64,
    pub(super) before_u: f64,
    pub(super) u_budget: Option<f64>,
}

/// A pending model ([`Pending`]) measured: the file [`super::fit_with`] would
/// have made (the paper's model, should the exit terms not lower its
/// error), its header's passes one more, and what measuring it did: one
/// pass over `source`.
pub fn finish(
    model: Model,
    pending: Pending,
    source: &dyn RowSource,
    mem_budget: u64,
    progress: &dyn Progress,
) -> Result<(Model, Measured)> {
    let header = pending.header.clone();
    let passes = model.header.passes + 1;
    // what the caller set on the record after the fit (a compression's
    // budget and rounds) stays
    let set = model.header.quantization.clone();
    let (mut model, measured) = measure(
        model,
        pending,
        passes,
        source,
        progress,
        mem_budget,
        |extended| without_exit_terms(extended, header),
    )?;
    let exit_terms = model.header.exit_terms > 0;
    if let (Some(q), Some(set)) = (model.header.quantization.as_mut(), set) {
        q.budget = set.budget;
        if exit_terms {
            q.rounds = set.rounds;
        }
    }
    Ok((model, measured))
}

/// `model` without its exit terms, under the paper's model's `header`.
fn without_exit_terms(model: Model, header: crate::model::Header) -> Result<Model> {
    let mut parts = model.parts();
    drop(model);
    parts.exit_u = Vec::new();
    parts.exit_v = Vec::new();
    if let Some(codes) = parts.codes.as_mut() {
        codes.exit_u = Vec::new();
        codes.exit_v = Vec::new();
    }
    Model::from_parts(header, parts)
}

/// What [`finish`] did.
#[derive(Clone, Debug)]
pub struct Measured {
    pub seconds: f64,
    /// Whether the exit terms were kept (they lowered the error).
    pub kept: bool,
    /// See [`super::ExitStats::gain`].
    pub gain: Option<f64>,
}

/// The measuring pass of `extended` (with exit terms, figures as predicted
/// or not set), and its header's figures and quantization record from it,
/// its passes `passes`; `paper` makes the paper's model from `extended`
/// where the exit terms do not lower its error.
pub(super) fn measure(
    extended: Model,
    pending: Pending,
    passes: usize,
    source: &dyn RowSource,
    progress: &dyn Progress,
    mem_budget: u64,
    paper: impl FnOnce(Model) -> Result<Model>,
) -> Result<(Model, Measured)> {
    let clock = std::time::Instant::now();
    progress.stage("exit terms: measure");
    let report = evaluate::evaluate(&extended, source, 0, mem_budget, &[], progress)?;
    let mut done = Measured {
        seconds: clock.elapsed().as_secs_f64(),
        kept: false,
        gain: None,
    };
    if report.accuracy.rmse >= pending.paper_rmse {
        // the paper's model, as it was, with the passes this stage made
        let mut model = paper(extended)?;
        model.header.passes = passes;
        return Ok((model, done));
    }
    let mut extended = extended;
    let entries = extended.header.shape().element_count().unwrap_or(1);
    let h = &mut extended.header;
    let base = &pending.header.fit;
    // the data's figures are the fitting pass's (the same data)
    h.fit = FitStats::measured(
        report.accuracy,
        base.data_max,
        base.data_rms,
        base.zero_rows,
    );
    h.passes = passes;
    done.kept = true;
    if let Some(mut q) = pending.quantization {
        let final_sse = report.accuracy.rmse * report.accuracy.rmse * entries as f64;
        done.gain = Some(whole_budget(
            &mut q,
            &h.fit,
            final_sse,
            pending.before_u,
            entries,
            pending.u_budget,
        ));
        h.quantization = Some(q);
    }
    Ok((extended, done))
}

/// A model the prediction decides for a search ([`decided`]), its
/// figures the prediction's, and the gain.
pub(super) struct Predicted {
    pub model: Model,
    pub gain: f64,
}

/// `extended` (with exit terms, unmeasured) under its predicted figures,
/// where a search's target RMSE (`decided_near`, with the request's
/// `file_budget` and `u_budget`) asks and the prediction `predicted_sse`
/// lowers the paper's `paper_sse`, keeps the file's budget and puts the
/// RMSE on one side of that target, each by more
/// than [`CLEARLY_OVER`]; else to measure.
pub(super) fn decided(
    extended: Model,
    (decided_near, file_budget, u_budget): (Option<f64>, Option<f64>, Option<f64>),
    predicted_sse: f64,
    paper_sse: f64,
    before_u: f64,
) -> Decision {
    let Some(target) = decided_near else {
        return Decision::Measure(extended);
    };
    let entries = extended.header.shape().element_count().unwrap_or(1);
    let rmse = (predicted_sse / entries.max(1) as f64).sqrt();
    // (NaN compares false: not decided)
    let lowers = predicted_sse < paper_sse * (1.0 - CLEARLY_OVER);
    if !(lowers && (rmse - target).abs() > CLEARLY_OVER * target) {
        return Decision::Measure(extended);
    }
    let fit = extended.header.fit.clone();
    let fit = FitStats {
        rmse,
        psnr: crate::model::psnr(fit.data_max, rmse),
        relative_rmse: if fit.data_rms > 0.0 {
            rmse / fit.data_rms
        } else {
            0.0
        },
        // not measured: a number only a measuring pass gives
        max_abs_err: f64::NAN,
        ..fit
    };
    let mut gain = 1.0;
    let mut quantization = extended.header.quantization.clone();
    if let Some(q) = quantization.as_mut() {
        gain = whole_budget(q, &fit, predicted_sse, before_u, entries, u_budget);
        let within = file_budget.is_none_or(|b| q.added_mse_fraction <= b * (1.0 - CLEARLY_OVER));
        if !within {
            return Decision::Measure(extended);
        }
    }
    let mut model = extended;
    model.header.fit = fit;
    model.header.quantization = quantization;
    Decision::Decided(Predicted { model, gain })
}

/// What [`decided`] found: the model under its prediction, or to measure.
pub(super) enum Decision {
    Decided(Predicted),
    Measure(Model),
}

/// How far (relatively) a predicted error must put a file over its budget,
/// or on one side of a search's target (and under the paper's model's
/// error, and its budget), for the measuring pass to be skipped: far
/// above the prediction's own error (f32 rounding of the decoded values,
/// about 1e-7).
pub const CLEARLY_OVER: f64 = 1e-3;

/// Restates a quantized file's budget for the whole model, exit terms
/// included, and returns the gain (final error without quantization over
/// the Tucker terms' error without it).
///
/// Quantizing added A = (the Tucker terms' quantized error − their
/// unquantized error) and U (rounding u, exact from each exit point's
/// least squares: `exit_added_mse_fraction` × the error before it). The
/// same model unquantized would end near final − A − U: the exit terms,
/// fitted to the quantized terms' error, can only have removed some of A,
/// so this estimate is low, and the fraction (A + U) / (final − A − U)
/// that becomes `added_mse_fraction` is, if anything, high. `unquantized`
/// becomes that estimate; `tucker_added_mse_fraction` keeps the Tucker
/// terms' own figure, and `budget` becomes the file's (`u_budget` was its
/// share for u).
pub(super) fn whole_budget(
    q: &mut crate::model::Quantization,
    fit: &crate::model::FitStats,
    final_sse: f64,
    before_u: f64,
    entries: u64,
    u_budget: Option<f64>,
) -> f64 {
    let n = entries.max(1) as f64;
    let base_q = fit_sse(q.unquantized.rmse, n) * (1.0 + q.added_mse_fraction);
    let base_u = fit_sse(q.unquantized.rmse, n);
    let added_tucker = base_q - base_u;
    let added_u = q.exit_added_mse_fraction * before_u;
    let unquantized = (final_sse - added_tucker - added_u).max(f64::MIN_POSITIVE);
    q.tucker_added_mse_fraction = Some(q.added_mse_fraction);
    q.added_mse_fraction = (final_sse - unquantized) / unquantized;
    let rmse = (unquantized / n).sqrt();
    q.unquantized = crate::model::Unquantized {
        rmse,
        psnr: 20.0 * (fit.data_max / rmse).log10(),
        relative_rmse: rmse / fit.data_rms,
    };
    if let Some(b) = u_budget {
        q.budget = b / crate::pipeline::options::EXIT_U_SHARE;
    }
    if base_u > 0.0 {
        unquantized / base_u
    } else {
        1.0
    }
}

fn fit_sse(rmse: f64, entries: f64) -> f64 {
    rmse * rmse * entries
}
