//! Fitting exit terms ([`crate::model::exit`]) to a finished Tucker model:
//! the factorization of its remaining error seen from the exit point.
//!
//! 1. **Basis** (no pass): the error vectors r(xo)[d, c] = Rd − model at
//!    entry xo − d, of every exit point whose window lies on the grid when
//!    they fit a quarter of the memory budget, else of square patches of
//!    them spread over the grid (each patch reads the rows around it). v = their S leading right
//!    singular vectors, by randomized subspace iteration (seeded: the same
//!    data gives the same bits).
//! 2. **Projection**: every row's error is scattered onto the exit points
//!    its window reaches, p_s(xo) = sum_{d, c} v_s(d, c) r. Chunks scatter
//!    into bands of their own, added in row order. Where v is known before
//!    the fitting pass (compress chooses it from the solver's factors:
//!    [`early_basis`]) that pass scatters each row as it fits it
//!    ([`Request::projected`]); else a pass of its own.
//! 3. **Solve** (no pass): u(xo) = G(xo)^-1 p(xo), with G the Gram matrix
//!    of v over the offsets whose entry point is on the grid (all of them
//!    away from the border): the least-squares u of each exit point.
//! 4. **Measure** (one pass): the model with its exit terms, against the
//!    data, as `eval` measures it: the header's `fit`.
//!
//! One pass more than the paper's model in a compression (two where the
//! projection makes its own); the model is kept only if the
//! exit terms lower its error.

mod basis;
mod early;
mod measure;
mod project;
mod solve;

use basis::{Sample, basis};
pub use early::{EarlyBasis, early_basis};
pub use measure::{CLEARLY_OVER, Measured, Pending, finish};
use measure::{Decision, Predicted, decided, measure, whole_budget};
use project::project;
pub use project::{Band, Projection, Projector};
use solve::{Grams, quantize_u, quantize_v, solve};

use crate::dataset::RowSource;
use crate::error::{Error, Result};
use crate::model::{Model, Parts};
use crate::progress::Progress;
use crate::stream::BlockPlan;

/// What the exit stage did.
#[derive(Clone, Debug, Default)]
pub struct ExitStats {
    /// Exit points whose error vectors chose the basis.
    pub sample_points: usize,
    pub passes: usize,
    pub bytes_read: u64,
    /// Whether the exit terms were kept (they lowered the error: as
    /// measured, or for a file not measured as predicted).
    pub kept: bool,
    /// Quantized and kept: the final error without quantization (as
    /// estimated: see [`fit`]) over the Tucker terms' error without it.
    pub gain: Option<f64>,
    /// Wall seconds of the stages: the basis (its sample read and its
    /// SVD), the projection pass with the solve for u, the measuring pass.
    pub basis_seconds: f64,
    pub projection_seconds: f64,
    pub measure_seconds: f64,
    /// Whether the measuring pass ran: not where the error the projection
    /// predicts already puts the file over its budget, nor where it
    /// decides a search's candidate (`pending`; see [`Request`]).
    pub measured: bool,
    /// Whether the paper's model's error is concentrated in fewer than
    /// [`MIN_SPREAD_ROWS`] rows' worth, where the whole model's budget is
    /// not measured reliably (a quantized model then gets f32 sections).
    pub concentrated: bool,
    /// Not measured because the prediction decided ([`Request::decided_near`]):
    /// what [`finish`] measures the model with.
    pub pending: Option<Pending>,
}

/// The fewest rows' worth the paper's model's error must spread over,
/// (sum of rows' squared errors)² / sum of their squares, for the whole
/// model's budget to be measured as [`fit`] measures it. That measure
/// assumes that the exit terms fitted to the quantized Tucker terms' error
/// remove what they would from the unquantized terms' error, up to a
/// cross term that averages out over many rows; where one row holds the
/// error (rows spanning 1e-30 to 1e30: 1.2 rows' worth, against 0.4–0.9 of
/// the rows on the presets and on 12² datasets) it does not, and a file
/// measured at +0.07% was +7.5% over the f32 file.
pub const MIN_SPREAD_ROWS: f64 = 16.0;

/// What [`fit_with`] is asked for beyond the model and the data.
#[derive(Clone, Copy, Debug, Default)]
pub struct Request<'a> {
    /// S, the exit terms.
    pub terms: usize,
    /// u's share of the quantization budget (see [`fit`]).
    pub u_budget: Option<f64>,
    /// The file's quantization budget, where the caller refits a model
    /// over it: the error with the exit terms is known exactly from the
    /// projection (the paper's model's error, less what each exit point's
    /// least squares removes, plus what rounding u adds), so a model that
    /// it puts clearly over the budget (by more than [`CLEARLY_OVER`]) is
    /// returned without the measuring pass, its header's figures the
    /// projection's (`ExitStats::measured` false).
    pub file_budget: Option<f64>,
    /// v chosen before the fit ([`early_basis`]), used instead of
    /// choosing it from this model's errors.
    pub basis: Option<&'a [f64]>,
    /// The projection the fitting pass made onto `basis` (which is then v
    /// as the file holds it, its codes `v_codes` where the model is
    /// quantized: [`file_basis`]), so the stage makes no pass of its own
    /// for it.
    pub projected: Option<&'a Projection>,
    pub v_codes: Option<&'a VCodes>,
    pub mem_budget: u64,
    /// A search's target RMSE: where the projection's prediction puts the
    /// model (its exit terms lowering the paper's error, and within
    /// `file_budget`) clearly (by more than [`CLEARLY_OVER`]) on one side
    /// of it, the measuring pass is left to [`finish`] (the search makes
    /// it for the file it chooses: `ExitStats::pending`), the header's
    /// figures the prediction's.
    pub decided_near: Option<f64>,
}

/// v's steps and codes in a quantized file.
pub type VCodes = (Vec<f64>, Vec<i32>);

/// v as a file holds it: `v` (kc x S) itself, or for a quantized model
/// rounded to its codes, with its steps and codes.
pub fn file_basis(
    v: &[f64],
    kc: usize,
    terms: usize,
    quantized: bool,
) -> (Vec<f64>, Option<VCodes>) {
    let mut v = v.to_vec();
    let codes = quantized.then(|| quantize_v(&mut v, kc, terms));
    (v, codes)
}

/// `model` with `terms` exit terms fitted to `source` (the data it was
/// fitted to), measured; or `model` itself if they do not lower its error.
/// `stop` is asked between chunks and stages whether to give up (an
/// interrupted compression: its error is returned). A quantized model's
/// u is rounded within `u_budget` of the final error (its share of the
/// file's budget, `pipeline::EXIT_U_SHARE`; the model's own budget if
/// None), and its header then states the budget of the whole model.
pub fn fit(
    model: Model,
    source: &dyn RowSource,
    terms: usize,
    u_budget: Option<f64>,
    mem_budget: u64,
    progress: &dyn Progress,
    stop: &dyn Fn() -> Result<()>,
) -> Result<(Model, ExitStats)> {
    let request = Request {
        terms,
        u_budget,
        mem_budget,
        ..Default::default()
    };
    fit_with(model, source, &request, progress, stop)
}

/// [`fit`] as `request` asks.
pub fn fit_with(
    model: Model,
    source: &dyn RowSource,
    request: &Request<'_>,
    progress: &dyn Progress,
    stop: &dyn Fn() -> Result<()>,
) -> Result<(Model, ExitStats)> {
    let (terms, u_budget, mem_budget) = (request.terms, request.u_budget, request.mem_budget);
    let shape = source.shape();
    let (n, kc) = (shape.rows(), shape.offsets() * shape.channels());
    let terms = terms.min(kc);
    let mut stats = ExitStats::default();
    if terms == 0 {
        return Ok((model, stats));
    }
    progress.stage("exit terms: basis");
    let clock = std::time::Instant::now();
    // the sample is the same for any budget (so is the file); a budget
    // that cannot hold it beside the model is refused
    let patches = Sample::patches(&shape);
    let points: usize = patches.iter().map(|p| p.2 * p.3).sum();
    let sample_bytes = (points * kc * 8) as u64;
    let needed = model.resident_bytes() + sample_bytes + crate::budget::BASELINE;
    if mem_budget < needed {
        return Err(Error::Budget {
            budget: mem_budget,
            needed,
            what: format!(
                "the model and the exit terms' basis sample ({points} exit points of {kc} \
                 values)"
            ),
        });
    }
    let mut v = match request.basis {
        Some(v) => {
            if v.len() != kc * terms {
                return Err(Error::Numeric {
                    stage: "exit terms",
                    detail: format!("a basis of {} values for {kc} x {terms}", v.len()),
                });
            }
            stats.sample_points = points;
            v.to_vec()
        }
        None => {
            let sample = Sample::of(&model, source, &patches)?;
            stats.sample_points = sample.vectors.nrows();
            basis(&sample.vectors, terms)?
        }
    };
    stop()?;
    stats.basis_seconds = clock.elapsed().as_secs_f64();
    let clock = std::time::Instant::now();
    progress.stage("exit terms: projection");
    // a quantized model's exit terms are quantized too: within `u_budget`,
    // or (a caller that gives none) the model's own budget
    let budget = model
        .header
        .quantization
        .as_ref()
        .map(|q| u_budget.unwrap_or(q.budget));
    // the fitting pass's projection, onto v as the file holds it (a pass
    // that fell back to f32 sections keeps v rounded, and holds it in f32)
    let fused = request
        .projected
        .filter(|_| budget.is_none() || request.v_codes.is_some());
    // (borrowed, not copied: p is N x S)
    let own;
    let (v_codes, projection) = match fused {
        Some(projected) => (
            request.v_codes.filter(|_| budget.is_some()).cloned(),
            projected,
        ),
        None => {
            let resident = model.resident_bytes() + (n * terms * 8 + kc * terms * 8) as u64;
            let plan = BlockPlan::within(
                &shape,
                mem_budget,
                resident,
                "the model and its exit terms' projections",
                shape.row_len() as u64 * 8 + 64,
            )?;
            // quantizing: v is rounded first (fine steps: its values are
            // few), so that u is fitted against the v the file holds
            let v_codes = budget.map(|_| quantize_v(&mut v, kc, terms));
            own = project(&model, source, &plan, &v, terms, progress, stop)?;
            stats.passes += 1;
            stats.bytes_read += shape.f32_bytes();
            (v_codes, &own)
        }
    };
    let Projection { p, paper, row_sq } = projection;
    let (paper, row_sq) = (*paper, *row_sq);
    stats.concentrated = row_sq > 0.0 && paper.sse * paper.sse < MIN_SPREAD_ROWS * row_sq;
    let entries = shape.element_count().unwrap_or(1);
    let paper_rmse = paper.stats(entries, 0).rmse;
    let grams = Grams::new(&shape, &v, terms);
    let mut u = solve(&grams, p);
    // the error with u unquantized: what the paper's model leaves, less
    // what each exit point's least squares removes (p^T G^-1 p)
    let removed: f64 = p.iter().zip(&u).map(|(a, b)| a * b).sum();
    let before_u = (paper.sse - removed).max(0.0);
    let u_codes = budget.map(|b| quantize_u(&mut u, &grams, before_u, b));
    // the final error, predicted: before_u plus what rounding u added
    let predicted_sse = before_u * (1.0 + u_codes.as_ref().map_or(0.0, |((_, added), _)| *added));
    let mut v32 = vec![0.0f32; terms * kc];
    for (i, row) in v.chunks_exact(terms).enumerate() {
        for (s, &x) in row.iter().enumerate() {
            v32[s * kc + i] = x as f32;
        }
    }
    let mut header = model.header.clone();
    header.exit_terms = terms;
    let mut parts = model.parts();
    if let (Some((v_steps, v_codes)), Some(((u_step, added), u_codes))) = (v_codes, u_codes) {
        let q = header.quantization.as_mut().expect("quantizing");
        q.exit_u_step = u_step;
        q.exit_v_steps = v_steps;
        q.exit_added_mse_fraction = added;
        let codes = parts.codes.as_mut().expect("a quantized model has codes");
        codes.exit_u = u_codes;
        codes.exit_v = v_codes;
    }
    let extended = Model::from_parts(
        header,
        Parts {
            exit_u: u.iter().map(|&x| x as f32).collect(),
            exit_v: v32,
            ..parts
        },
    )?;
    stop()?;
    stats.projection_seconds = clock.elapsed().as_secs_f64();
    if let Some(over) = clearly_over(&extended, request, predicted_sse, paper.sse, before_u) {
        let mut extended = extended;
        let h = &mut extended.header;
        h.passes += stats.passes;
        let q = h
            .quantization
            .as_mut()
            .expect("a file budget is a quantized file's");
        *q = over.quantization;
        stats.kept = true;
        stats.gain = Some(over.gain);
        return Ok((extended, stats));
    }
    let pending = Pending {
        header: model.header.clone(),
        quantization: extended.header.quantization.clone(),
        paper_rmse,
        before_u,
        u_budget,
    };
    let asked = (request.decided_near, request.file_budget, request.u_budget);
    let extended = match decided(extended, asked, predicted_sse, paper.sse, before_u) {
        Decision::Decided(Predicted { mut model, gain }) => {
            model.header.passes += stats.passes;
            stats.kept = true;
            stats.gain = Some(gain);
            stats.pending = Some(pending);
            return Ok((model, stats));
        }
        Decision::Measure(extended) => extended,
    };
    let passes = model.header.passes + stats.passes + 1;
    let (model, measured) = measure(
        extended,
        pending,
        passes,
        source,
        progress,
        mem_budget,
        |_| Ok(model),
    )?;
    stop()?;
    stats.measured = true;
    stats.measure_seconds = measured.seconds;
    stats.passes += 1;
    stats.bytes_read += shape.f32_bytes();
    stats.kept = measured.kept;
    stats.gain = measured.gain;
    Ok((model, stats))
}

/// A model that the predicted error puts clearly over the file's budget:
/// its quantization record as the prediction restates it, and the gain.
struct Over {
    quantization: crate::model::Quantization,
    gain: f64,
}

/// Whether `model` (with its exit terms, unmeasured) is clearly over
/// `request.file_budget` by its predicted error `predicted_sse` (the
/// exit terms lowering the paper's `paper_sse`: otherwise they are not
/// kept, and the measuring pass decides as always).
fn clearly_over(
    model: &Model,
    request: &Request<'_>,
    predicted_sse: f64,
    paper_sse: f64,
    before_u: f64,
) -> Option<Over> {
    let budget = request.file_budget?;
    let mut q = model.header.quantization.clone()?;
    // (NaN compares false: not lowered)
    if predicted_sse.partial_cmp(&paper_sse) != Some(std::cmp::Ordering::Less) {
        return None;
    }
    let entries = model.header.shape().element_count().unwrap_or(1);
    let gain = whole_budget(
        &mut q,
        &model.header.fit,
        predicted_sse,
        before_u,
        entries,
        request.u_budget,
    );
    (q.added_mse_fraction > budget * (1.0 + CLEARLY_OVER)).then_some(Over {
        quantization: q,
        gain,
    })
}
