//! A correction layer ruled out before its model is built: the small
//! model [`crate::pipeline::SMALL_BASE`] fitted to the rows of the blocks
//! a layer's estimate samples ([`correct::estimate::sampled_rows`], about
//! an eighth of them or 16 blocks, seen as a dataset of their own:
//! [`crate::dataset::RowRanges`]), and its layer coded on them, judge
//! whether any layer's file can come under the bytes of the file the
//! search found. Where it cannot, neither the small model (a solve and a
//! fitting pass over every row) nor the tiny one is built: on the 720 MB
//! benchmark that was 2.1–3.0 s of every error target's run, for a
//! candidate ruled out by the same judgement afterwards
//! (`corrected.rs`'s `hopeless`); the sample takes 0.37–0.62 s. An estimate
//! stops at the first of its blocks (in a spread order) whose frames
//! alone put the layer over the room.
//!
//! The judgement leans toward building: the model fitted to the sample's
//! rows alone fits them about as well as the whole data's terms would, or
//! better (so its layer is about as large, or smaller), the layer's bytes
//! are allowed the estimate's slack, and of the model's own bytes only
//! those of its terms and header count (its per-row sections, scaled by
//! rows, came out at twice the small model's on the benchmark: their
//! light-grid predictors see strangers across the sample's blocks). Where
//! the layer may fit the room, the small model is built and judged again
//! there.

use std::path::Path;

use crate::dataset::{RowRanges, RowSource};
use crate::error::{Error, Result};
use crate::model::{Model, per_row_section};
use crate::pipeline::correct::estimate::Estimate;
use crate::pipeline::{CompressOptions, SMALL_BASE, compress, correct};
use crate::progress::Progress;

/// A sampled layer's bytes may be this much over the whole one's: as
/// `corrected.rs`'s estimate of a layer's blocks.
const SLACK: f64 = 0.8;

/// What the sample said.
#[derive(Clone, Copy, Debug)]
pub(super) struct Judged {
    /// The rows of the sample, and the bytes read from it.
    pub rows: usize,
    pub bytes_read: u64,
    /// Whether no layer over the small model can meet the goal in the
    /// room.
    pub hopeless: bool,
}

/// Whether every layer over the small model that meets `goal` (an RMSE)
/// takes `room` bytes or more, judged on a sample of the layer's blocks:
/// the layer at the search's first bound (√3 × goal) and, where the
/// sample's RMSE is under the goal, at the looser bound the search would
/// take next. None where the data has too few blocks to sample a part of
/// them, or they are not whole light-grid rows (the caller builds the
/// model and judges it there). The sample's model is solved by krylov
/// whatever the budget, so the judgement is the same for any threads and
/// any budget that holds it; a budget that does not is an
/// [`Error::Budget`] (the caller then builds the small model as before).
pub(super) fn judge(
    data: &dyn RowSource,
    goal: f64,
    room: u64,
    base: &CompressOptions,
    progress: &dyn Progress,
    stop: &dyn Fn() -> Result<()>,
) -> Result<Option<Judged>> {
    let shape = data.shape();
    let Some(ranges) = correct::estimate::sampled_rows(&shape) else {
        return Ok(None);
    };
    if !(goal.is_finite() && goal > 0.0) {
        return Ok(None);
    }
    let sample = RowRanges::new(data, &ranges)?;
    let rows = sample.shape().rows();
    let scale = shape.rows() as f64 / rows as f64;
    // krylov whatever the budget (`auto` picks by it, and by the rows):
    // the judgement, made again on resume, is the same for any budget
    // that holds krylov's state for the sample (its aligned means, 31 MB
    // on the benchmark) and the estimate's blocks; gram's K x K products
    // made the judgement 2.19 s there, against krylov's 1.95 s (both
    // before estimates stopped early)
    let opts = CompressOptions {
        solver: crate::solve::Solver::Krylov,
        ..super::corrected::base_options(SMALL_BASE, base)
    };
    progress.stage(&format!(
        "target: a correction layer, judged on {rows} sampled rows"
    ));
    let (model, stats) = compress(&sample, &opts, progress)?;
    stop()?;
    let read = std::cell::Cell::new(stats.bytes_read);
    let own = own_bytes(&model)?;
    // a layer is over the room where its sample's frames (scaled by rows,
    // allowed the slack) and the model's own bytes reach it: at `limit`
    // frame bytes on the sample, so an estimate may stop there
    let judged = |hopeless| {
        Ok(Some(Judged {
            rows,
            bytes_read: read.get(),
            hopeless,
        }))
    };
    if own >= room as f64 {
        return judged(true);
    }
    let limit = ((room as f64 - own) / (SLACK * scale)).ceil() as u64;
    let over = |e: &Estimate| !e.complete || e.coded >= limit;
    let at = |eps: f64| {
        let until = Some(limit);
        match correct::estimate::estimate_whole(&model, &sample, eps, base.mem_budget, stop, until)
        {
            Ok(e) => {
                read.set(read.get() + e.values * 4);
                Ok(Some(e))
            }
            // a bound float32 cannot hold: the search finds out itself
            Err(Error::Option { .. }) => Ok(None),
            Err(e) => Err(e),
        }
    };
    let eps = goal * 3f64.sqrt();
    let Some(first) = at(eps)? else {
        return judged(false);
    };
    if !over(&first) {
        return judged(false);
    }
    // the looser bound the search would take next, from the sample's RMSE;
    // where the estimate stopped early, from the least RMSE the blocks
    // coded allow (their squared error over every value of the sample:
    // the rest might have none), so the bound is at least as loose as the
    // search's and its layer no larger
    let values = (rows * shape.row_len()) as f64;
    let rmse = match first.complete {
        true => first.rmse(),
        false => (first.sse / values).sqrt(),
    };
    if rmse > 0.0 && rmse < goal {
        let looser = eps * 0.99 * goal / rmse;
        return match at(looser)? {
            Some(e) => judged(over(&e)),
            None => judged(false),
        };
    }
    // (an exact layer ends the search's loosening, but the blocks coded
    // being exact says nothing of the rest: build)
    judged(first.complete || rmse > 0.0)
}

/// `model`'s file bytes but its per-row sections: about those of its terms
/// and header in a file of the same model over more rows.
fn own_bytes(model: &Model) -> Result<f64> {
    let mut bytes = Vec::new();
    model
        .write_to(&mut bytes)
        .map_err(|e| Error::io(Path::new("<a sampled model>"), e))?;
    let (_, sizes) = crate::model::header_from_bytes(Path::new("<a sampled model>"), &bytes)?;
    let per_row: u64 = sizes
        .iter()
        .filter(|s| per_row_section(&model.header, &s.name))
        .map(|s| s.stored_bytes)
        .sum();
    Ok((bytes.len() as u64 - per_row) as f64)
}
